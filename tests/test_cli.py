"""Command line (issue 6): files written, numbers consistent, bad input reported in one line."""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from pinocchio_oracle import pin_manipulability

import ocp_slosh as osl
from ocp_slosh.cli import main
from ocp_slosh.metrics import Metrics, evaluate
from ocp_slosh.trajectory import Trajectory

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _pin_fk(problem: osl.Problem, q: np.ndarray) -> np.ndarray:
    model = problem.robot.model
    data = model.createData()
    fid = model.getFrameId("glass")
    out = []
    for qk in q:
        pin.framesForwardKinematics(model, data, qk)
        out.append(data.oMf[fid].translation.copy())
    return np.array(out)


def _pin_mean_manipulability(problem: osl.Problem, q: np.ndarray) -> float:
    return float(np.mean(pin_manipulability(problem, q))) / problem.m_max


def _same(a: float | None, b: float) -> bool:
    if a is None:
        return not math.isfinite(b)
    return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)


def _png(path: Path) -> bool:
    return path.is_file() and path.stat().st_size > 10_000 and path.read_bytes()[:8] == PNG_MAGIC


def test_problems_lists_a_and_b(capsys) -> None:
    assert main(["problems"]) == 0
    out = capsys.readouterr().out
    names = [line.split()[0] for line in out.splitlines() if line and not line[0].isspace()]
    assert names == ["A", "B"]
    assert "Scenario A" in out and "Scenario B" in out


@pytest.mark.parametrize(
    "command",
    [[], ["problems"], ["receding"], ["plan"], ["mpc"], ["track"], ["compare"], ["bench"]],
)
def test_every_command_has_help(command, capsys) -> None:
    assert main([*command, "--help"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: ocp-slosh")
    if command in (["receding"], ["plan"], ["compare"]):
        for flag in (
            "--problem",
            "--solver",
            "--out",
            "--tilt",
            "--gradient",
            "--no-manipulability",
            "--free-yaw",
        ):
            assert flag in out


def test_one_plan_tracked_on_two_problems_writes_two_runs(tmp_path, capsys) -> None:
    """``track`` named its files after the plan alone: the same plan replayed on A and on a
    modified copy of A (or compare's ``runs/offline-zeta0.3`` of two problems) overwrote one
    run with the other. The stem now adds the problem's tag where the plan's stem lacks it."""
    out = ["--out", str(tmp_path)]
    assert main(["receding", "--steps", "20", *out]) == 0
    plan = str(tmp_path / "receding_A_zeta0.3_N20.npz")
    copy = tmp_path / "a_copy.toml"
    copy.write_text((Path(osl.problems.__file__).parent / "scenario_a.toml").read_text())
    assert main(["track", plan, "--steps", "20", *out]) == 0
    assert main(["track", plan, "--steps", "20", "--problem", str(copy), *out]) == 0
    capsys.readouterr()
    tracked = sorted(p.name for p in tmp_path.glob("track_*.npz"))
    assert tracked == [
        "track_receding_A_zeta0.3_N20.npz",
        "track_receding_A_zeta0.3_N20_A-a_copy.npz",
    ]


def test_receding_writes_trajectory_metrics_and_figure(tmp_path, capfd) -> None:
    out_dir = tmp_path / "out"
    assert main(["receding", "--problem", "A", "--zeta", "0.3", "--out", str(out_dir)]) == 0
    out, err = capfd.readouterr()
    assert "qpOASES" not in out  # the licence banner is kept out of the output
    files = {ext: out_dir / f"receding_A_zeta0.3.{ext}" for ext in ("npz", "csv", "json", "png")}
    for ext, path in files.items():
        assert path.is_file(), ext
    assert _png(files["png"])

    problem = osl.problems.load("A")
    traj = Trajectory.load(files["npz"])
    assert traj.q.shape == (201, 7)
    assert np.allclose(traj.t, np.linspace(0.0, 2.0, 201))
    assert np.allclose(traj.q[0], problem.q0)
    # positions are forward kinematics of the joints; the glass arrives 0.5 m along +y
    x = _pin_fk(problem, traj.q)
    assert np.allclose(traj.x, x, atol=1e-9)
    assert np.linalg.norm(x[-1] - (x[0] + [0.0, 0.5, 0.0])) < 5e-3

    # the CSV holds the same joints and container positions
    csv = np.genfromtxt(files["csv"], delimiter=",", names=True)
    assert list(csv.dtype.names[:8]) == ["t", *[f"q{i}" for i in range(1, 8)]]
    assert np.allclose(np.column_stack([csv[f"q{i}"] for i in range(1, 8)]), traj.q, atol=1e-8)
    assert np.allclose(np.column_stack([csv["x"], csv["y"], csv["z"]]), x, atol=1e-8)

    # the metrics file matches evaluate() recomputed from the saved trajectory
    record = json.loads(files["json"].read_text())
    assert record["zeta"] == 0.3 and record["problem"] == "A"
    again = evaluate(traj, problem)
    for attr, _, _ in Metrics.FIELDS:
        assert _same(record["metrics"][attr], getattr(again, attr)), attr
    assert record["metrics"]["mean_manipulability"] == pytest.approx(
        _pin_mean_manipulability(problem, traj.q), rel=1e-6
    )
    # the printed summary quotes the same numbers
    assert f"mean m/m_max {again.mean_manipulability:.3f}" in out
    assert f"arrival error {again.arrival_error_mm:.2f} mm" in out


def test_plan_runs_the_offline_nlp(coarse_toml, tmp_path, capsys) -> None:
    rc = main(["plan", "--problem", str(coarse_toml), "--zeta", "0", "--out", str(tmp_path)])
    out, err = capsys.readouterr()
    record = json.loads((tmp_path / "plan_A20_zeta0.json").read_text())
    assert record["info"]["method"] == "horizon_nlp"
    assert record["info"]["solver"] == "ipopt"  # auto at zeta = 0: equality rows, Ipopt
    assert record["info"]["fallback"] is None
    assert record["info"]["backend"] == "stagewise"  # auto: the quasi-static NLP
    assert rc == (0 if record["info"]["success"] else 1)
    assert record["status"] in out
    traj = Trajectory.load(tmp_path / "plan_A20_zeta0.npz")
    assert traj.q.shape == (101, 7) and np.allclose(
        traj.q[0],
        np.radians(
            [
                float(v)
                for v in re.search(r"q0_deg = \[(.*)\]", coarse_toml.read_text())[1].split(",")
            ]
        ),
    )
    assert _png(tmp_path / "plan_A20_zeta0.png")
    assert "warm start: online" in err


def test_plan_and_receding_with_the_joint_acceleration_family(tmp_path, capsys) -> None:
    """docs/scenario_a_smooth.toml sets joint_acceleration_limit: ``plan`` imposes it (its own
    finite differences from and to rest stay within 10 rad/s^2), ``receding`` refuses it in
    one line."""
    toml = Path(__file__).resolve().parents[1] / "docs" / "scenario_a_smooth.toml"
    rc = main(["plan", "--problem", str(toml), "--zeta", "0.3", "--out", str(tmp_path)])
    out, err = capsys.readouterr()
    assert rc == 0, err
    traj = Trajectory.load(tmp_path / "plan_A-smooth-scenario_a_smooth_zeta0.3.npz")
    du = np.diff(np.vstack([np.zeros(7), np.diff(traj.q, axis=0) / 0.01, np.zeros(7)]), axis=0)
    assert np.max(np.abs(du)) / 0.01 <= 10.0 + 1e-4
    rc = main(["receding", "--problem", str(toml), "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc != 0 and "joint_acceleration_limit" in err and len(err.strip().splitlines()) == 1


def test_plan_on_other_steps_with_family_6_and_track_it(tmp_path, capsys) -> None:
    """``--steps 100`` plans A on 100 steps of 20 ms and ``--joint-acceleration-limit 10``
    imposes family 6 there (the saved plan's own velocity changes, from and to rest, within
    10 rad/s^2); the files say both; ``track`` names the plan's grid when it is not the
    problem's, and replays it with ``--steps``; a grid too short is one line naming --steps."""
    out = ["--out", str(tmp_path)]
    rc = main(["plan", "--steps", "100", "--joint-acceleration-limit", "10", *out])
    printed, err = capsys.readouterr()
    assert rc == 0, err
    plan = tmp_path / "plan_A_zeta0.3_N100_amax10.npz"
    traj = Trajectory.load(plan)
    assert traj.q.shape == (101, 7) and traj.t[-1] == pytest.approx(2.0)
    dt = traj.t[1] - traj.t[0]
    du = np.diff(np.vstack([np.zeros(7), np.diff(traj.q, axis=0) / dt, np.zeros(7)]), axis=0)
    assert dt == pytest.approx(0.02) and np.max(np.abs(du)) / dt <= 10.0 + 1e-4
    assert "status: success" in printed
    rc = main(["track", str(plan), *out])
    err = capsys.readouterr().err
    assert rc != 0 and "(a plan on 100 steps: --steps 100)" in err
    assert len(err.strip().splitlines()) == 1
    rc = main(["track", str(plan), "--steps", "100", *out])
    capsys.readouterr()
    assert rc == 0 and (tmp_path / "track_plan_A_zeta0.3_N100_amax10.npz").exists()
    rc = main(["receding", "--steps", "2", *out])
    err = capsys.readouterr().err
    assert rc != 0 and err.strip().endswith("--steps 2: N must be a whole number >= 3, got 2")


def test_plan_without_manipulability(tmp_path, capsys) -> None:
    """The paper's reference offline: ``--no-manipulability`` reaches HorizonNLP."""
    rc = main(
        ["plan", "--problem", "A", "--zeta", "0.1", "--no-manipulability", "--out", str(tmp_path)]
    )
    out, err = capsys.readouterr()
    assert rc == 0, err
    record = json.loads((tmp_path / "plan_A_zeta0.1_nomanip.json").read_text())
    assert record["options"]["no_manipulability"] is True and record["status"] == "success"
    problem = osl.problems.load("A")
    traj = Trajectory.load(tmp_path / "plan_A_zeta0.1_nomanip.npz")
    x = _pin_fk(problem, traj.q)
    assert np.linalg.norm(x[-1] - problem.xf) < 1e-3  # arrived, by Pinocchio's kinematics


def test_compare_without_manipulability(coarse_toml, tmp_path, capsys) -> None:
    """Minimum-norm online and offline: the horizon optimum needs no more joint speed than
    the greedy online run it was warm-started from (both meet the same constraint set)."""
    out_dir = tmp_path / "ref"
    argv = ["compare", "--problem", str(coarse_toml), "--zetas", "0.1", "--no-manipulability"]
    rc = main([*argv, "--out", str(out_dir)])
    _, err = capsys.readouterr()
    assert rc == 0, err
    on = Trajectory.load(out_dir / "runs" / "online-zeta0.1.npz")
    off = Trajectory.load(out_dir / "runs" / "offline-zeta0.1.npz")
    assert np.sum(off.u**2) <= 1.02 * np.sum(on.u**2)


def _table_rows(text: str, header_start: str) -> list[list[str]]:
    lines = text.splitlines()
    i = next(k for k, line in enumerate(lines) if line.startswith(header_start))
    rows = []
    for line in lines[i + 2 :]:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip("|").split("|")])
    return rows


def test_compare_writes_report_figures_and_prints_the_table(coarse_toml, tmp_path, capsys) -> None:
    out_dir = tmp_path / "cmp"
    rc = main(["compare", "--problem", str(coarse_toml), "--zetas", "0.1,0", "--out", str(out_dir)])
    out, err = capsys.readouterr()
    assert rc == 0
    for name in ("paths.png", "manipulability.png", "tilt_slosh.png"):
        assert _png(out_dir / name), name
    report = (out_dir / "report.md").read_text()
    # one progress line per run: 2 zetas x (online, offline) + online without tilt
    progress = [line for line in err.splitlines() if re.match(r"\[\d/5\] ", line)]
    assert len(progress) == 5

    # Table 1: per-step compute time, one row per zeta, from the online runs' step times
    rows = _table_rows(report, "| ζ [m] | online step mean [ms]")
    assert [r[0] for r in rows] == ["0", "0.1"]
    for row in rows:
        saved = Trajectory.load(out_dir / "runs" / f"online-zeta{row[0]}.npz")
        st = 1e3 * np.asarray(saved.info["step_times"])
        assert len(st) == 100 and row[3] == "100"
        assert float(row[1]) == pytest.approx(st.mean(), abs=1e-3)
        assert float(row[2]) == pytest.approx(st.max(), abs=1e-3)
    assert "| ζ [m] | online step mean [ms]" in out  # printed too

    # every metric of evaluate, for every run
    problem = osl.problems.load(coarse_toml)
    all_rows = _table_rows(report, "| metric |")
    labels = [label for _, label, _ in Metrics.FIELDS]
    assert [r[0] for r in all_rows][: len(labels)] == labels
    assert len(all_rows[0]) == 1 + 5

    # the gap: offline minus online mean manipulability, recomputed with Pinocchio
    gaps = {r[0]: r[1:] for r in _table_rows(report, "| offline − online |")}
    for i, z in enumerate(("0", "0.1")):
        on = Trajectory.load(out_dir / "runs" / f"online-zeta{z}.npz")
        off = Trajectory.load(out_dir / "runs" / f"offline-zeta{z}.npz")
        expected = _pin_mean_manipulability(problem, off.q) - _pin_mean_manipulability(
            problem, on.q
        )
        assert float(gaps["mean m/m_max"][i]) == pytest.approx(expected, abs=1.5e-3)
    assert "offline − online" in out
    metrics = json.loads((out_dir / "metrics.json").read_text())
    assert len(metrics) == 5 and "online ζ=0.1 no tilt" in metrics
    # a second comparison into the folder names the runs/ files that are not its own
    argv = ["compare", "--problem", str(coarse_toml), "--zetas", "0", "--online-only"]
    assert main([*argv, "--out", str(out_dir)]) == 0
    note = [line for line in capsys.readouterr().out.splitlines() if line.startswith("note:")]
    assert len(note) == 1 and "runs of an earlier comparison" in note[0], note
    assert "offline-zeta0.1.npz" in note[0] and "online-zeta0.npz" not in note[0]


def test_bench_prints_step_timing(coarse_toml, capsys) -> None:
    assert (
        main(
            [
                "bench",
                "--problem",
                str(coarse_toml),
                "--zetas",
                "0",
                "--repeat",
                "1",
                "--no-offline",
            ]
        )
        == 0
    )
    rows = _table_rows(capsys.readouterr().out, "| ζ [m] | build [s]")
    assert len(rows) == 1 and rows[0][0] == "0" and rows[0][-1] == "100"
    median, p99, worst = (float(v) for v in rows[0][2:5])
    assert 0 < median <= p99 <= worst


BAD_TOML = """options = [1, 2]
[motion]
q0_deg = [-7.7, 87.8, -107.2, -35.2, 103.0, -78.4, 0.0]
displacement = [0.0, 0.5, 0.0]
"""


def _bad_inputs(tmp_path: Path, coarse_toml: Path) -> list[list[str]]:
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    bad_toml = tmp_path / "bad.toml"
    bad_toml.write_text(BAD_TOML)
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(b"PK\x03\x04 truncated")
    short_toml = tmp_path / "short.toml"  # coarse_toml on a 40 ms grid: 50 steps
    short_toml.write_text(coarse_toml.read_text().replace("dt = 0.02", "dt = 0.04"))
    other = tmp_path / "other.npz"  # 1 s on 10 steps
    coarser = tmp_path / "coarser.npz"  # A's 2 s on 10 steps
    n = 11
    for path, dt in ((other, 0.1), (coarser, 0.2)):
        Trajectory(
            dt * np.arange(n),
            np.zeros((n, 7)),
            np.zeros((n - 1, 7)),
            np.zeros((n, 3)),
            np.tile(np.eye(3), (n, 1, 1)),
        ).save(path)
    nan_u = tmp_path / "nan_u.npz"  # A's start held still, one velocity lost
    problem_a = osl.problems.load("A")
    still = Trajectory.from_joints(
        problem_a.robot, problem_a.grid.t, np.tile(problem_a.q0, (201, 1))
    )
    still.u[3, 2] = np.nan
    still.save(nan_u)
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe")
    out = ["--out", str(tmp_path / "o")]
    return [
        ["receding", "--problem", "C", *out],
        ["receding", "--problem", str(tmp_path / "missing.toml"), *out],
        ["receding", "--zeta", "abc", *out],
        ["receding", "--zeta", "-0.1", *out],
        ["compare", "--zetas", "0,x", *out],
        ["compare", "--zetas", ",", *out],
        ["receding", "--solver", "nosuchqp", *out],
        ["receding", "--out", str(blocker / "sub")],
        ["compare", "--out", str(blocker)],
        ["receding", "--tilt", "sideways"],
        ["nosuchcommand"],
        ["receding", "--problem", str(bad_toml), *out],
        ["compare", "--problem", str(bad_toml), *out],
        ["plan", "--warm-start", str(corrupt), *out],
        ["plan", "--warm-start", str(tmp_path / "missing.npz"), *out],
        ["plan", "--warm-start", str(other), *out],
        ["receding", "--csv-rate", "0", *out],
        # 50 steps are no longer than the coarse grid (60)
        ["plan", "--problem", str(short_toml), "--warm-start", "coarse", *out],
        # each of these ran (or built) for seconds to minutes before its error
        ["compare", "--problem", "A,C", "--zetas", "0.3", "--online-only", *out],
        ["plan", "--tilt", "dynamic", *out],
        ["mpc", "--horizon", "1000", *out],
        ["plan", "--warm-start", "bogus", *out],
        ["receding", "--problem", str(binary), *out],
        ["compare", "--zetas", "0.1,,0.3", *out],  # a typo, not two zetas (it was dropped)
        ["receding", "--csv-rate", "1e-6", *out],  # one CSV row for the motion, after the run
        ["receding", "--out", ""],  # it wrote into the current folder
        ["receding", "--seed", "3", *out],  # without --noise the seed seeds nothing
        ["plan", "--warm-start", str(coarser), *out],  # the fix is --steps 10
        ["compare", "--problem", "A,B,A", *out],  # A ran twice into one sub-folder
        ["receding", "--slosh-model", *out],  # a flag of another command: named by this one
        ["receding", "--problem", "", *out],  # read as the current folder
        ["sweep", "--length", "-1,0.2", "--store", str(tmp_path / "s.sqlite")],
        ["plan", "--warm-start", str(nan_u), *out],  # q alone is used, but the file is broken
    ]


@pytest.mark.parametrize("case", range(33))
def test_bad_input_exits_nonzero_with_one_line(case, tmp_path, coarse_toml, capsys) -> None:
    argv = _bad_inputs(tmp_path, coarse_toml)[case]
    rc = main(argv)
    out, err = capsys.readouterr()
    assert rc != 0
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err and lines[0].startswith("ocp-slosh")
    assert out == ""


def test_bad_inputs_name_the_field(tmp_path, coarse_toml, capsys) -> None:
    cases = _bad_inputs(tmp_path, coarse_toml)
    expected = {
        11: r"bad.toml: \[options\] must be a table",
        13: r"corrupt.npz' is not a readable trajectory file",
        15: r"--warm-start .*other.npz.*11 samples",
        17: r"warm_start='coarse' needs a horizon longer .*N = 50 steps, coarse_steps = 60",
        18: r"unknown problem 'C'",
        19: r"--tilt dynamic is an online law \(receding, mpc\); .* with --slosh-model instead",
        20: r"horizon must be at most the problem's N = 200 control steps",
        21: r"--warm-start must be auto, online, none, coarse or a saved trajectory .*'bogus'",
        22: r"binary.toml' is not UTF-8 text \(a TOML file is expected\): byte 0xff",
        23: r"zetas \[m\] without empty items, got '0.1,,0.3'",
        25: r"--out '': expected a folder name",
        26: r"--seed 3 seeds the measurement noise, but --noise is 0",
        27: r"--warm-start .*coarser.npz.*11 samples.*\(a plan on 10 steps: --steps 10\)",
        28: r"--problem A,B,A names A twice",
        29: r"^ocp-slosh receding: error: unrecognized arguments: --slosh-model",
        30: r"problem '': expected a built-in problem name .* or a problem TOML file",
        # a negative list was taken for an unknown option ("expected one argument")
        31: r"--length: expected a positive number, got '-1'",
        32: r"warm_start.u must be finite, got nan at sample 3, joint 3 \(1 such entries\)",
    }
    usage_errors = {23, 29, 31}  # argparse's: exit 2, the project's own input errors exit 1
    for case, pattern in expected.items():
        assert main(cases[case]) == (2 if case in usage_errors else 1), case
        assert re.search(pattern, capsys.readouterr().err), case


def test_bad_input_is_found_before_any_run(tmp_path, monkeypatch, capsys) -> None:
    """These inputs failed only after a greedy rollout (or a whole problem) had run: now no
    run starts before the error."""
    from ocp_slosh.cli import compare, plan, receding  # noqa: PLC0415

    def must_not_run(*args, **kwargs):
        raise AssertionError("a run started before the bad input was found")

    for module in (compare, plan, receding):
        for name in ("run_online", "run_offline", "run_mpc"):
            if hasattr(module, name):
                monkeypatch.setattr(module, name, must_not_run)
    out = ["--out", str(tmp_path / "o")]
    cases = {
        ("compare", "--problem", "A,C", "--zetas", "0.3", "--online-only"): "unknown problem 'C'",
        ("compare", "--methods", "greedy,mpc", "--horizon", "1000"): "--horizon must be at most",
        (
            "compare",
            "--methods",
            "greedy,mpc",
            "--iterations",
            "3",
        ): "--iterations 3 is the QP count per step of --mode iterations",
        ("compare", "--methods", "greedy,mpc", "--terminal"): "--terminal needs a reference",
        ("compare", "--problem", "A,B", "--tilt", "dynamic"): "--tilt dynamic is an online law",
        ("plan", "--tilt", "dynamic"): "--tilt dynamic is an online law",
        ("plan", "--backend", "stagewise", "--no-manipulability"): (
            "--backend stagewise does not take --no-manipulability; use --backend horizon"
        ),
        ("receding", "--problem", str(Path(__file__).parents[1] / "docs/scenario_a_smooth.toml")): (
            "problem A-smooth sets (constraint family 6): plan it with ocp-slosh plan or"
        ),
        ("compare", "--problem", str(Path(__file__).parents[1] / "docs/scenario_a_smooth.toml")): (
            "the greedy receding QP does not impose options.joint_acceleration_limit"
        ),
    }
    for argv, message in cases.items():
        assert main([*argv, *out]) == 1, argv
        assert message in capsys.readouterr().err, argv


def test_an_unexpected_error_is_one_line_without_traceback(tmp_path, capsys, monkeypatch) -> None:
    def broken(*args, **kwargs):
        raise RuntimeError("CasADi says:\n  something deep\n  failed")

    monkeypatch.setattr(osl, "plan_offline", broken)
    rc = main(["plan", "--warm-start", "none", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 1 and "Traceback" not in err
    assert err.splitlines() == [
        "ocp-slosh: error: RuntimeError: CasADi says: something deep failed"
    ]


def test_interrupt_exits_130(tmp_path, capsys, monkeypatch) -> None:
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(osl, "run_receding", interrupted)
    assert main(["receding", "--out", str(tmp_path)]) == 130
    assert "Traceback" not in capsys.readouterr().err


def test_plan_passes_every_option_to_the_planner(tmp_path, capsys, monkeypatch) -> None:
    calls = []

    class Stop(Exception):
        pass

    def planner(problem, zeta, warm_start=None, **options):
        calls.append((zeta, warm_start, options))
        raise Stop("recorded")

    monkeypatch.setattr(osl, "plan_offline", planner)
    argv = ["plan", "--zeta", "0.2", "--warm-start", "none", "--out", str(tmp_path)]
    main([*argv, "--no-manipulability", "--free-yaw", "--slosh-model", "--tilt", "none"])
    assert calls == [
        (
            0.2,
            None,
            {
                "on_failure": "return",
                "tilt": False,
                "manipulability": False,
                "free_yaw": True,
                "slosh_model": True,
            },
        )
    ]
    main(argv)
    assert calls[-1] == (0.2, None, {"on_failure": "return"})
    main([*argv[:4], "coarse", *argv[5:]])
    assert calls[-1] == (0.2, "coarse", {"on_failure": "return"})


def _console_script() -> str:
    script = Path(sys.executable).parent / "ocp-slosh"
    found = str(script) if script.is_file() else shutil.which("ocp-slosh")
    if not found:
        pytest.skip("the ocp-slosh console script is not installed")
    return found


def test_console_script_help_and_exit_code() -> None:
    script = _console_script()
    res = subprocess.run([script, "--help"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0
    for command in ("problems", "receding", "plan", "compare", "bench"):
        assert command in res.stdout
    bad = subprocess.run(
        [script, "receding", "--problem", "nosuch"], capture_output=True, text=True, timeout=120
    )
    assert bad.returncode == 1
    assert len(bad.stderr.strip().splitlines()) == 1 and "Traceback" not in bad.stderr


def test_compare_several_problems_in_one_command(coarse_toml, tmp_path, capsys) -> None:
    second = tmp_path / "coarse_b.toml"
    second.write_text(coarse_toml.read_text().replace('name = "A20"', 'name = "B20"'))
    out_dir = tmp_path / "both"
    rc = main(
        [
            "compare",
            "--problem",
            f"{coarse_toml},{second}",
            "--zetas",
            "0.1",
            "--online-only",
            "--out",
            str(out_dir),
        ]
    )
    out, _ = capsys.readouterr()
    assert rc == 0
    folders = sorted(p.name for p in out_dir.iterdir())
    assert len(folders) == 2
    for folder in folders:
        assert (out_dir / folder / "report.md").is_file()
    assert out.count("Per-step compute time") == 2  # both tables printed
    heads = [line for line in out.splitlines() if line.startswith("Problem ")]
    assert len(heads) == 2 and all(": online receding QP (" in line for line in heads), heads


def test_receding_on_the_mujoco_plant_and_bad_closed_loop_options(tmp_path) -> None:
    import json

    from ocp_slosh.cli import main

    assert main(["receding", "--problem", "A", "--plant", "mujoco", "--out", str(tmp_path)]) == 0
    record = json.loads(next(tmp_path.glob("*.json")).read_text())
    assert record["info"]["plant"] == "mujoco"
    assert main(["receding", "--problem", "A", "--latency", "-1", "--out", str(tmp_path)]) == 2


def test_plan_default_start_is_coarse_beyond_the_stagewise_threshold(problem_a) -> None:
    """``plan``'s default ``--warm-start auto`` asks for the coarse start on a horizon longer
    than the stage-wise planner's DEFAULT_COARSE_N (without running the online QP first), and
    an explicit ``online`` still runs it first."""
    from ocp_slosh.cli.parser import build_parser
    from ocp_slosh.cli.plan import _warm_start
    from ocp_slosh.solvers.stagewise import DEFAULT_COARSE_N

    args = build_parser().parse_args(["plan"])
    assert args.warm_start == "auto"
    long = problem_a.with_steps(DEFAULT_COARSE_N + 1)
    assert _warm_start(args, long) == "coarse"
    args.warm_start = "online"
    assert isinstance(_warm_start(args, problem_a.with_steps(40)), Trajectory)


def test_file_stems_tell_configurations_apart(tmp_path: Path) -> None:
    """Two runs whose results differ never share a file stem: zetas that {:g} would round to
    one name, the offline backend and start, a problem file that calls itself A, and the
    tracker's gain and the CSV rate; the same run (-0 and 0) keeps one name."""
    from ocp_slosh.cli.parser import build_parser  # noqa: PLC0415
    from ocp_slosh.cli.runs import problem_from_args, run_stem  # noqa: PLC0415

    parser = build_parser()

    def stem(*argv: str) -> str:
        args = parser.parse_args(list(argv))
        return run_stem(args.command, problem_from_args(args), args.zeta, args)

    copy = tmp_path / "slow_a.toml"
    text = (Path(osl.problems.__file__).parent / "scenario_a.toml").read_text()
    copy.write_text(text.replace("t_f = 2.0", "t_f = 1.0"))
    stems = [
        stem("plan", "--zeta", "0.1"),
        stem("plan", "--zeta", "0.1000001"),
        stem("plan", "--zeta", "0.1", "--backend", "horizon"),
        stem("plan", "--zeta", "0.1", "--warm-start", "none"),
        stem("plan", "--zeta", "0.1", "--problem", str(copy)),
        stem("plan", "--zeta", "0.1", "--csv-rate", "100"),
        stem("receding", "--zeta", "0.1", "--solver", "osqp"),
        stem("mpc", "--zeta", "0.1", "--rho", "1e20"),
        stem("mpc", "--zeta", "0.1", "--rho", "1e-20"),
    ]
    assert len(set(stems)) == len(stems), stems
    assert stem("plan", "--zeta", "-0") == stem("plan", "--zeta", "0")
    assert "A-slow_a" in stems[4] and "zeta0.1000001" in stems[1]
    # the yaw flags against the problem's own option: on a file that frees the yaw,
    # --no-free-yaw is another run (it overwrote the default's files) and --free-yaw the same
    free = tmp_path / "free.toml"
    free.write_text(text + "\n[options]\nfree_yaw = true\n")
    on_file = [stem("receding", "--problem", str(free), *flag) for flag in ([], ["--free-yaw"])]
    assert on_file[0] == on_file[1]
    assert stem("receding", "--problem", str(free), "--no-free-yaw") != on_file[0]
    assert stem("receding", "--free-yaw") != stem("receding")
    # the drive's default given is the same run (it was named "_mujoco_ramp"), hold another
    mujoco = stem("receding", "--plant", "mujoco")
    assert stem("receding", "--plant", "mujoco", "--drive", "ramp") == mujoco
    assert stem("receding", "--plant", "mujoco", "--drive", "hold") == f"{mujoco}_hold"
    # track adds a file problem's tag once, also where the tag holds "_" (it came twice)
    from ocp_slosh.cli.track import track_name  # noqa: PLC0415

    args = parser.parse_args(["track", "x.npz", "--problem", str(copy)])
    problem = problem_from_args(args)
    assert track_name("receding_A-slow_a_zeta0.3", problem, args) == ["receding_A-slow_a_zeta0.3"]
    under = tmp_path / "slow_b_c.toml"
    under.write_text(text)
    args = parser.parse_args(["track", "x.npz", "--problem", str(under)])
    plan_stem = "receding_A-slow_b_c_zeta0.3"
    assert track_name(plan_stem, problem_from_args(args), args) == [plan_stem]
    assert track_name("receding_A_zeta0.3", problem_from_args(args), args)[-1] == "A-slow_b_c"


def test_options_of_a_method_not_run_are_refused(tmp_path: Path, capsys) -> None:
    """An MPC option without the MPC in --methods, an offline option with --online-only, or the
    receding QP's plugin where no receding QP runs, was ignored without a word: the run went on
    without it. Now one line names the option and what runs, before any run (no run files)."""
    out = tmp_path / "o"
    cases = {
        ("--online-only", "--horizon", "12"): "--horizon 12 is an option of the MPC",
        ("--methods", "greedy,offline", "--terminal"): "--terminal is an option of the MPC",
        ("--online-only", "--slosh-model"): "--slosh-model is an option of the offline plan",
        ("--methods", "greedy", "--backend", "horizon"): "--backend horizon is an option",
        ("--methods", "offline", "--solver", "osqp"): "--solver osqp is an option of the greedy",
        ("--methods", "mpc,offline", "--gradient", "fd"): "--gradient fd is an option of the",
    }
    for flags, expected in cases.items():
        assert main(["compare", "--zetas", "0.3", "--steps", "20", "--out", str(out), *flags]) != 0
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and expected in err, (flags, err)
        assert not (out / "runs").exists()
    # plan: the receding QP's options only shape the online start
    plans = {
        ("--warm-start", "none", "--solver", "osqp"): "which --warm-start none does not run",
        ("--steps", "400", "--gradient", "fd"): "which --warm-start auto (coarse here) does not",
    }
    for flags, expected in plans.items():
        assert main(["plan", "--out", str(out), *flags]) == 1
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and expected in err, (flags, err)
    assert not any(out.glob("plan_*"))


def test_runs_that_cannot_be_done_say_why_in_one_line(tmp_path: Path, capsys) -> None:
    """``--online-only`` with only the offline method left nothing to run and failed later
    with "no trajectories to plot", and with ``--methods greedy,offline`` it dropped the offline
    plan without a word; a run on 3 steps of 0.67 s turns the glass by more than the liquid
    model can follow between two samples, and the error now says so and what helps."""
    out = ["--out", str(tmp_path)]
    for methods in ("offline", "greedy,offline"):
        argv = ["compare", "--methods", methods, "--online-only", "--steps", "20", *out]
        assert main(argv) != 0
        err = capsys.readouterr().err.strip()
        expected = f"--online-only skips the offline plan, which --methods {methods} asks for"
        assert len(err.splitlines()) == 1 and expected in err, err
    assert main(["receding", "--steps", "3", *out]) != 0
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "rad between samples" in err and "plan it on more steps" in err


def test_a_file_under_a_built_in_name_is_named_by_its_file(tmp_path, capsys) -> None:
    """A modified copy of A (name = "A", twice the duration) is not the built-in A: the run's
    summary and a plan that does not fit it say which file it came from."""
    copy = tmp_path / "slow_a.toml"
    text = (Path(osl.problems.__file__).parent / "scenario_a.toml").read_text()
    copy.write_text(text.replace("t_f = 2.0", "t_f = 4.0").replace("dt = 0.01", "dt = 0.1"))
    assert main(["receding", "--problem", str(copy), "--out", str(tmp_path)]) == 0
    head = capsys.readouterr().out.splitlines()[0]
    assert head.startswith(f"receding: problem A (from {copy}), ") and "40 steps" in head
    plan = tmp_path / "receding_A-slow_a_zeta0.3.npz"
    assert main(["track", str(plan), "--out", str(tmp_path)]) == 1  # not A's: it needs the file
    assert "was saved on problem 'A-slow_a', which is not built in" in capsys.readouterr().err
    assert main(["track", str(plan), "--problem", "A", "--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert "does not fit problem A:" in err and "(from" not in err  # the built-in A
    assert main(["track", str(plan), "--problem", str(copy), "--out", str(tmp_path)]) == 0


def test_compare_of_two_problems_of_one_name_is_refused(tmp_path, capsys) -> None:
    """Each problem of ``compare --problem P,Q`` writes into the sub-folder of its file tag;
    two files that give the same tag would write into one, so they are refused up front."""
    text = (Path(osl.problems.__file__).parent / "scenario_a.toml").read_text()
    for folder in ("x", "y"):
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "fy.toml").write_text(text.replace('name = "A"', 'name = "fy"'))
    specs = f"{tmp_path / 'x' / 'fy.toml'},{tmp_path / 'y' / 'fy.toml'}"
    assert main(["compare", "--problem", specs, "--out", str(tmp_path / "o")]) == 1
    assert "or two problems of one name" in capsys.readouterr().err
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


def test_a_folder_where_a_run_file_goes_is_refused_before_the_run(tmp_path, capsys) -> None:
    """A folder under the name of one of a run's files failed with "[Errno 21] Is a directory"
    after the run, with the files before it written: now one line names it and nothing runs."""
    blocked = tmp_path / "receding_A_zeta0.3_N20.json"
    blocked.mkdir()
    assert main(["receding", "--steps", "20", "--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "receding_A_zeta0.3_N20.json': it is a folder" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == [blocked.name]


def test_two_files_of_one_name_write_runs_of_two_names(tmp_path, capsys) -> None:
    """Two problem files that call themselves by one name (not a built-in one) are two
    problems: their runs' files carry the file's name too, so one does not overwrite the other."""
    text = (Path(osl.problems.__file__).parent / "scenario_a.toml").read_text()
    text = text.replace('name = "A"', 'name = "odd"').replace("dt = 0.01", "dt = 0.1")
    for stem, t_f in (("odd_n", "2.0"), ("odd_b_n", "3.0")):
        (tmp_path / f"{stem}.toml").write_text(text.replace("t_f = 2.0", f"t_f = {t_f}"))
        assert (
            main(["receding", "--problem", str(tmp_path / f"{stem}.toml"), "--out", str(tmp_path)])
            == 0
        )
    capsys.readouterr()
    runs = {p.name: Trajectory.load(p) for p in tmp_path.glob("receding_*.npz")}
    assert sorted(runs) == ["receding_odd-odd_b_n_zeta0.3.npz", "receding_odd-odd_n_zeta0.3.npz"]
    assert runs["receding_odd-odd_n_zeta0.3.npz"].t[-1] == pytest.approx(2.0)
    assert runs["receding_odd-odd_b_n_zeta0.3.npz"].t[-1] == pytest.approx(3.0)
