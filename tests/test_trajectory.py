"""Trajectory files: .npz round trip, CSV export and resampling (issue 3); named errors for bad
trajectories and files, exact CSV quaternions (issue 11)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from quaternion_oracle import quaternion_to_matrix

import ocp_slosh as osl


@pytest.fixture(scope="module")
def traj(problem_a: osl.Problem) -> osl.Trajectory:
    return osl.run_receding(problem_a, 0.3)


def test_npz_round_trip(traj: osl.Trajectory, tmp_path: Path) -> None:
    path = traj.save(tmp_path / "run.npz")
    back = osl.Trajectory.load(path)
    for name in ("t", "q", "u", "x", "R"):
        assert np.array_equal(getattr(back, name), getattr(traj, name))
    assert back.info["status"] == traj.info["status"]
    assert np.allclose(back.info["step_times"], traj.info["step_times"])
    # NaN and inf in the info come back as such (they came back as None)
    odd = osl.Trajectory(traj.t, traj.q, traj.u, traj.x, traj.R, {"a": np.nan, "b": [1.0, -np.inf]})
    again = osl.Trajectory.load(odd.save(tmp_path / "odd.npz")).info
    assert np.isnan(again["a"]) and again["b"] == [1.0, -np.inf]
    with pytest.raises(ValueError, match="trajectory file not found"):
        osl.Trajectory.load(tmp_path / "missing.npz")


def test_csv_on_the_grid(traj: osl.Trajectory, problem_a: osl.Problem, tmp_path: Path) -> None:
    path = traj.to_csv(tmp_path / "run.csv")
    header = path.read_text().splitlines()[0].split(",")
    assert header[:2] == ["t", "q1"] and header[-7:] == ["x", "y", "z", "qw", "qx", "qy", "qz"]
    table = np.loadtxt(path, delimiter=",", skiprows=1)
    n = problem_a.robot.nq
    assert table.shape == (problem_a.N + 1, 1 + 2 * n + 7)
    assert np.allclose(table[:, 1 : 1 + n], traj.q, atol=1e-8)
    assert np.allclose(table[:-1, 1 + n : 1 + 2 * n], traj.u, atol=1e-8)
    assert np.all(table[-1, 1 + n : 1 + 2 * n] == 0)  # at rest after the last sample
    for row in table[::25]:  # pose columns are Pinocchio's forward kinematics of q
        p, R = problem_a.robot.fk(row[1 : 1 + n])
        assert np.allclose(row[-7:-4], p, atol=1e-8)
        assert np.allclose(quaternion_to_matrix(row[-4:]), R, atol=1e-7)


def test_resampling_to_1khz(traj: osl.Trajectory, problem_a: osl.Problem) -> None:
    data = traj.resample(1000.0)
    assert data["t"][0] == 0.0 and data["t"][-1] == pytest.approx(problem_a.t_f)
    assert len(data["t"]) == round(problem_a.t_f * 1000) + 1
    on_grid = np.arange(0, len(data["t"]), 10)
    assert np.allclose(data["q"][on_grid], traj.q, atol=1e-12)
    # held velocities integrate the joint positions exactly between samples
    mid = 5 + 10 * 37
    assert np.allclose(data["q"][mid], traj.q[37] + 0.005 * traj.u[37], atol=1e-12)
    Rs = data["R"]
    assert np.allclose(np.einsum("nij,nkj->nik", Rs, Rs), np.eye(3), atol=1e-12)
    with pytest.raises(ValueError, match="rate must be a positive number"):
        traj.resample(0.0)


@pytest.mark.parametrize("rate", [33.3, 0.7])
def test_a_rate_off_the_duration_still_ends_on_the_arrival(traj, problem_a, tmp_path, rate):
    """33.3 Hz over 2 s ended at 1.982 s with u = 0 written while the arm still moved; now the
    arrival at t_f is the last sample (Pinocchio's pose of q_N), the one at rest."""
    table = np.loadtxt(traj.to_csv(tmp_path / "r.csv", rate=rate), delimiter=",", skiprows=1)
    n = problem_a.robot.nq
    steps = np.diff(table[:, 0])
    assert table[-1, 0] == pytest.approx(problem_a.t_f) and np.all(steps > 0)
    assert np.allclose(steps[:-1], 1.0 / rate) and steps[-1] <= 1.0 / rate + 1e-12
    assert np.allclose(table[-1, 1 : 1 + n], traj.q[-1], atol=1e-8)
    assert np.allclose(table[-1, -7:-4], problem_a.robot.fk(traj.q[-1])[0], atol=1e-8)
    assert np.all(table[-1, 1 + n : 1 + 2 * n] == 0)
    assert np.any(table[-2, 1 + n : 1 + 2 * n] != 0)  # still moving before t_f


@pytest.mark.parametrize("steps", [40, 300])
def test_resampled_velocities_are_those_that_integrate_the_positions(problem_a, steps) -> None:
    """The held-velocity model: between two resampled times in one step, (q' - q) / h is that
    step's u. On dt = 0.05 s and 2/300 s, k dt rounds above some resampled boundaries, whose
    sample then took the previous step's velocity (3.15 rad/s off for 1 ms at 1 kHz)."""
    problem = problem_a.with_steps(steps)
    traj = osl.run_receding(problem, 0.3, warn=False)
    data = traj.resample(1000.0)
    t, dt = data["t"], problem.dt
    first = np.floor(t[:-1] / dt + 1e-9)  # the step each interval starts in ...
    last = np.ceil(t[1:] / dt - 1e-9) - 1  # ... and the one it ends in
    inside = first == last
    assert inside.sum() > 0.6 * len(inside)
    rates = np.diff(data["q"], axis=0) / 1e-3
    assert np.allclose(rates[inside], data["u"][:-1][inside], rtol=0, atol=1e-8)
    assert np.array_equal(data["u"][:-1][inside], traj.u[first[inside].astype(int)])


def test_shapes_are_checked() -> None:
    t = np.arange(4) * 0.1
    with pytest.raises(ValueError, match=r"Trajectory.x must have shape"):
        osl.Trajectory(
            t, np.zeros((4, 7)), np.zeros((3, 7)), np.zeros((4, 2)), np.tile(np.eye(3), (4, 1, 1))
        )


def _rot(axis: tuple[float, float, float], deg: float) -> np.ndarray:
    """Rodrigues' formula (independent of Pinocchio and of the code under test)."""
    k = np.asarray(axis, dtype=float)
    k /= np.linalg.norm(k)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    a = np.radians(deg)
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K


YAW_180 = np.diag([-1.0, -1.0, 1.0])  # exactly 180 degrees about z
HALF_TURNS = [
    YAW_180 @ _rot((1, 0, 0), 3.0),
    YAW_180 @ _rot((1, 0, 0), -3.0),
    YAW_180 @ _rot((0, 1, 0), -3.0),
    _rot((1, 0, 0), -3.0) @ YAW_180,
    np.diag([1.0, -1.0, -1.0]) @ _rot((0, 0, 1), -3.0),  # 180 about x, then -3 deg yaw
    np.diag([-1.0, 1.0, -1.0]) @ _rot((1, 0, 0), -3.0),  # 180 about y, then -3 deg about x
    _rot((1, 1, 0), 180.0) @ _rot((0, 0, 1), -3.0),
    YAW_180,
    np.eye(3),
]


def test_csv_quaternions_are_exact_at_half_turns(tmp_path: Path) -> None:
    n = len(HALF_TURNS)
    R = np.array(HALF_TURNS)
    assert np.allclose(np.einsum("nij,nkj->nik", R, R), np.eye(3), atol=1e-15)
    traj = osl.Trajectory(
        0.01 * np.arange(n), np.zeros((n, 2)), np.zeros((n - 1, 2)), np.zeros((n, 3)), R
    )
    table = np.loadtxt(traj.to_csv(tmp_path / "half.csv"), delimiter=",", skiprows=1)
    quat = table[:, -4:]
    assert np.allclose(np.linalg.norm(quat, axis=1), 1.0, atol=1e-12)
    assert np.all(quat[:, 0] >= 0)
    for q, Rk in zip(quat, R, strict=True):
        assert np.abs(quaternion_to_matrix(q) - Rk).max() < 1e-9
    # a glass yawed 180 degrees and tilted 3 degrees about its x-axis: the axis leans to +y
    axis = quaternion_to_matrix(quat[0])[:, 2]
    assert axis[1] == pytest.approx(np.sin(np.radians(3.0)), abs=1e-12)


# ----------------------------------------------------------- named errors (issue 11)
def _traj(n: int = 5, nq: int = 3) -> osl.Trajectory:
    rng = np.random.default_rng(0)
    t = 0.1 * np.arange(n)
    return osl.Trajectory(
        t,
        rng.normal(size=(n, nq)),
        rng.normal(size=(n - 1, nq)),
        rng.normal(size=(n, 3)),
        np.tile(np.eye(3), (n, 1, 1)),
        {"status": "success", "zeta": 0.3},
    )


def _arrays(traj: osl.Trajectory) -> dict[str, np.ndarray]:
    return {k: getattr(traj, k) for k in ("t", "q", "u", "x", "R")}


def test_load_of_a_file_without_info(tmp_path: Path) -> None:
    path = tmp_path / "noinfo.npz"
    np.savez(path, **_arrays(_traj()))
    with pytest.raises(ValueError, match=r"noinfo.npz.*missing.*'info'"):
        osl.Trajectory.load(path)


@pytest.mark.parametrize("name", ["t", "q", "u", "x", "R"])
def test_load_of_a_file_missing_an_array(tmp_path: Path, name: str) -> None:
    traj = _traj()
    arrays = {k: v for k, v in _arrays(traj).items() if k != name}
    path = tmp_path / "part.npz"
    np.savez(path, info=np.array(json.dumps(traj.info)), **arrays)
    with pytest.raises(ValueError, match=rf"missing.*'{name}'"):
        osl.Trajectory.load(path)


def test_load_of_a_truncated_file(tmp_path: Path) -> None:
    path = _traj().save(tmp_path / "run.npz")
    data = path.read_bytes()
    for cut in (0, 10, len(data) // 2, len(data) - 1):
        path.write_bytes(data[:cut])
        with pytest.raises(ValueError, match="not a readable trajectory file"):
            osl.Trajectory.load(path)


def test_load_of_a_file_that_is_not_a_trajectory(tmp_path: Path) -> None:
    path = tmp_path / "text.npz"
    path.write_text("hello")
    with pytest.raises(ValueError, match="not a readable trajectory file"):
        osl.Trajectory.load(path)
    path = tmp_path / "badinfo.npz"
    np.savez(path, info=np.array("{not json"), **_arrays(_traj()))
    with pytest.raises(ValueError, match="info"):
        osl.Trajectory.load(path)
    np.savez(path, info=np.array("[1, 2]"), **_arrays(_traj()))
    with pytest.raises(ValueError, match="info"):
        osl.Trajectory.load(path)


def test_save_into_a_missing_folder_names_the_folder(tmp_path: Path) -> None:
    folder = tmp_path / "no" / "such"
    with pytest.raises(ValueError, match=f"folder {str(folder)!r} does not exist"):
        _traj().save(folder / "run.npz")
    with pytest.raises(ValueError, match=f"folder {str(folder)!r} does not exist"):
        _traj().to_csv(folder / "run.csv")


def test_one_sample_trajectory_is_an_error() -> None:
    with pytest.raises(ValueError, match=r"at least 2 samples"):
        osl.Trajectory(
            np.zeros(1), np.zeros((1, 3)), np.zeros((0, 3)), np.zeros((1, 3)), np.eye(3)[None]
        )


@pytest.mark.parametrize(
    ("t", "message"),
    [
        ([0.0, 0.1, np.nan, 0.3], "Trajectory.t must be finite"),
        ([0.0, 0.1, np.inf, 0.3], "Trajectory.t must be finite"),
        ([0.0, 0.1, 0.1, 0.3], "Trajectory.t must be strictly increasing"),
        ([0.0, 0.2, 0.1, 0.3], "Trajectory.t must be strictly increasing"),
        ([[0.0, 0.1, 0.2, 0.3]], r"Trajectory.t must have shape \(n,\)"),
        (["0", "0.1", "0.2", "0.3"], "Trajectory.t must be an array of numbers"),
    ],
)
def test_bad_time_grid(t, message) -> None:
    n = 4
    with pytest.raises(ValueError, match=message):
        osl.Trajectory(
            t,
            np.zeros((n, 2)),
            np.zeros((n - 1, 2)),
            np.zeros((n, 3)),
            np.tile(np.eye(3), (n, 1, 1)),
        )


@pytest.mark.parametrize("rate", ["100", 0, 0.0, -5.0, float("nan"), float("inf"), True])
def test_bad_csv_rate(tmp_path: Path, rate) -> None:
    with pytest.raises(ValueError, match="rate must be a positive number of Hz"):
        _traj().to_csv(tmp_path / "run.csv", rate=rate)
    assert not (tmp_path / "run.csv").exists()


# ------------------------------------------------------------------------- check_matches
@pytest.fixture(scope="module")
def grid_traj() -> tuple[osl.Problem, osl.Trajectory]:
    """A trajectory of problem A on its grid: the start held (no solver needed)."""
    p = osl.problems.load("A")
    q = np.tile(p.q0, (p.N + 1, 1))
    return p, osl.Trajectory.from_joints(p.robot, p.dt * np.arange(p.N + 1), q)


def test_check_matches_accepts_its_own_problem(grid_traj) -> None:
    p, traj = grid_traj
    traj.check_matches(p)  # no error


def test_check_matches_names_the_mismatch(grid_traj) -> None:
    p, traj = grid_traj
    coarse = osl.Problem(p.robot, p.q0, p.displacement, t_f=2.0, dt=0.02)
    with pytest.raises(ValueError, match=r"201 samples.*N\+1 = 101"):
        traj.check_matches(coarse)
    shifted = osl.Problem(p.robot, p.q0, p.displacement, t_f=4.0, dt=0.02)  # same N, other dt
    with pytest.raises(ValueError, match=r"time grid.*dt = 0.02 s"):
        traj.check_matches(shifted)
    other = osl.problems.load("B")
    with pytest.raises(ValueError, match="trajectory of another problem"):
        traj.check_matches(other)
    narrow = osl.Trajectory(traj.t, traj.q[:, :6], traj.u[:, :6], traj.x, traj.R)
    with pytest.raises(ValueError, match=r"q has 6 columns.*nq = 7"):
        narrow.check_matches(p)
    with pytest.raises(ValueError, match="must be an ocp_slosh.Problem"):
        traj.check_matches("A")
    # a start that differs by less than 1e-6 rad is the same problem
    q = traj.q.copy()
    q[0, 3] += 5e-7
    osl.Trajectory(traj.t, q, traj.u, traj.x, traj.R).check_matches(p)
    # the same start and grid, another goal: told apart by the goal the solvers record
    away = osl.Problem(p.robot, p.q0, [0.0, -0.3, 0.0], t_f=p.t_f, dt=p.dt)
    planned = osl.run_receding(away.with_steps(20), 0.0, warn=False)
    assert planned.info["goal"] == pytest.approx(away.xf.tolist())
    with pytest.raises(ValueError, match=r"made for the goal .* mm from the goal of problem"):
        planned.check_matches(p.with_steps(20))
    planned.check_matches(away.with_steps(20))


def test_rest_to_rest_spline_reproduces_a_cubic_motion() -> None:
    """The clamped cubic spline is exact for any cubic with zero end slopes (here the
    smoothstep 3 s^2 - 2 s^3, two joints): a coarse plan resampled for a finer grid keeps
    its positions and its continuous accelerations."""
    from ocp_slosh.discretization import rest_to_rest_spline

    def motion(t):
        s = t / 2.0
        return np.column_stack([3 * s**2 - 2 * s**3, -0.5 * (3 * s**2 - 2 * s**3) + 0.2])

    coarse, fine = np.linspace(0.0, 2.0, 11), np.linspace(0.0, 2.0, 201)
    assert np.allclose(rest_to_rest_spline(coarse, motion(coarse), fine), motion(fine), atol=1e-14)
    one = rest_to_rest_spline(coarse, motion(coarse)[:, 0], fine)
    assert one.shape == (201,) and np.allclose(one, motion(fine)[:, 0], atol=1e-14)
    with pytest.raises(ValueError, match="strictly increasing"):
        rest_to_rest_spline(coarse[::-1], motion(coarse), fine)
    with pytest.raises(ValueError, match=r"t_new must lie within \[0.0, 2.0\] s"):
        rest_to_rest_spline(coarse, motion(coarse), np.array([2.5]))


def test_a_csv_rate_below_one_sample_per_motion_is_refused(tmp_path: Path) -> None:
    """1e-6 Hz wrote the start alone, one row, for the whole motion."""
    traj = _traj()
    duration = float(traj.t[-1] - traj.t[0])
    with pytest.raises(ValueError, match=r"at least two samples over the .* motion"):
        traj.to_csv(tmp_path / "run.csv", rate=1e-6)
    assert len(traj.resample(1.0 / duration)["t"]) == 2  # the start and the end
    with pytest.raises(ValueError, match=r"at most 1e\+07 samples"):  # 1e9 Hz filled the memory
        traj.resample(2e7 / duration)


def test_arrays_edited_apart_are_refused_by_evaluate(traj: osl.Trajectory, problem_a) -> None:
    """A trajectory whose joints, velocities or poses were edited apart from each other was
    judged by its poses alone (a joint shifted by 0.3 rad read success): now evaluate names the
    first sample where they disagree; the untouched one (Pinocchio's poses) is judged."""
    osl.evaluate(traj, problem_a)
    q = traj.q.copy()
    q[10:, 0] += 0.3  # the joints moved, the poses kept
    x = traj.x.copy()
    x[-1, 1] += 0.01  # the arrival moved, the joints kept
    R = traj.R.copy()
    R[5] = R[5] @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])  # the glass turned on its own
    cases = {
        "u[9] of joint 1 is 30 rad/s": {"q": q},
        "rad/s from (q[": {"u": np.zeros_like(traj.u)},
        f"x[{len(x) - 1}] is 0.01 m from the forward kinematics": {"x": x},
        "R[5] is 1.01 from the forward kinematics of q[5]": {"R": R},
    }
    for message, edit in cases.items():
        arrays = {"t": traj.t, "q": traj.q, "u": traj.u, "x": traj.x, "R": traj.R, **edit}
        edited = osl.Trajectory(**arrays, info=dict(traj.info))
        with pytest.raises(ValueError, match=re.escape(message)):
            osl.evaluate(edited, problem_a)


def test_bad_arguments_of_building_saving_and_judging(traj, problem_a, tmp_path) -> None:
    """Each was an IndexError, an AttributeError, a silent sibling file or 7 TiB of memory."""
    with pytest.raises(ValueError, match=r"K >= 2 and q \(K, 7\).* got t \(1,\) and q \(1, 7\)"):
        osl.Trajectory.from_joints(problem_a.robot, traj.t[:1], traj.q[:1])
    with pytest.raises(ValueError, match="robot must be an ocp_slosh.Robot, got NoneType"):
        osl.Trajectory.from_joints(None, traj.t, traj.q)
    (tmp_path / "rt").mkdir()
    with pytest.raises(ValueError, match="it is a folder; expected a file path"):
        traj.save(tmp_path / "rt")
    assert not (tmp_path / "rt.npz").exists()
    with pytest.raises(ValueError, match="hold must be at most 3600 s, got 1e"):
        osl.evaluate(traj, problem_a, hold=1e9)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        ({"goal": [1.0, 2.0]}, r"info\['goal'\] must be the goal's 3 coordinates \[m\], got \[1"),
        ({"goal": "x"}, r"info\['goal'\] must be the goal's 3 coordinates \[m\], got 'x'"),
        # NaN vanished in the torque family's max() and the run read success
        ({"plant_torque_excess": float("nan")}, r"plant_torque_excess'\] must be a number >= 0"),
    ],
)
def test_bad_info_of_an_edited_file_is_named(traj, problem_a, edit, message) -> None:
    arrays = {"t": traj.t, "q": traj.q, "u": traj.u, "x": traj.x, "R": traj.R}
    with pytest.raises(ValueError, match=message):
        osl.evaluate(osl.Trajectory(**arrays, info={**traj.info, **edit}), problem_a)


@pytest.mark.parametrize("rate", [50.0, 33.3, 70.0])
def test_velocities_below_or_off_the_control_rate_move_the_csv_positions(traj, rate) -> None:
    """At 50 Hz from a 100 Hz plan the velocity column was the command held at t, not the
    motion over the interval to the next row that the docstring promises (6 mrad per row
    off its own positions); each row's u times its interval is now the next row's q minus
    its own."""
    data = traj.resample(rate)
    moved = data["u"][:-1] * np.diff(data["t"])[:, None]
    assert np.allclose(moved, np.diff(data["q"], axis=0), rtol=0, atol=1e-12)
    assert np.allclose(moved.sum(axis=0), traj.q[-1] - traj.q[0], rtol=0, atol=1e-10)


def test_from_joints_divides_each_step_by_its_own_interval(iiwa) -> None:
    """On t = 0, 0.01, 0.03 s a joint moving at 1 rad/s read [1, 2] rad/s (every step divided
    by the first interval); times that do not increase are refused by index."""
    q = np.zeros((3, 7))
    q[:, 0] = [0.0, 0.01, 0.03]
    traj = osl.Trajectory.from_joints(iiwa, [0.0, 0.01, 0.03], q)
    assert np.allclose(traj.u[:, 0], [1.0, 1.0], rtol=1e-12)
    for t in ([0.0, 0.01, 0.01], [0.0, np.nan, 0.02], [0.0, 0.02, 0.01]):
        with pytest.raises(ValueError, match=r"strictly increasing times \[s\]; got t\[[01]\] = "):
            osl.Trajectory.from_joints(iiwa, t, q)
