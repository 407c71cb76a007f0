"""Problem validation and the TOML loader (issue 3)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import ocp_slosh as osl
from ocp_slosh.problems import from_toml

GOOD = """
name = "mine"
[robot]
model = "iiwa7"
[motion]
q0_deg = [-7.7, 87.8, -107.2, -35.2, 103.0, -78.4, 0.0]
displacement = [0.0, 0.5, 0.0]
t_f = 2.0
dt = 0.01
[options]
tilt_tolerance_deg = 0.4
"""


def test_builtin_problems_load(problem_a: osl.Problem, problem_b: osl.Problem) -> None:
    for p in (problem_a, problem_b):
        assert p.N == 200 and p.dt == 0.01 and p.t_f == 2.0
        assert np.allclose(p.displacement, [0, 0.5, 0])
        assert np.allclose(p.R0[:, 2], [0, 0, 1], atol=1e-6)  # glass upright at rest


def test_toml_file_roundtrip(tmp_path: Path) -> None:
    path = tmp_path / "p.toml"
    path.write_text(GOOD)
    p = osl.problems.load(path)
    assert p.name == "mine" and p.options["tilt_tolerance_deg"] == 0.4
    assert np.allclose(p.q0, np.radians([-7.7, 87.8, -107.2, -35.2, 103.0, -78.4, 0.0]))


def test_a_problem_file_sets_every_container_field() -> None:
    """The rim height (spill margin) and the payload (glass mass, liquid density) were refused
    as unknown keys, though the format promises Container's fields: the payload a file sets
    is the one the torques carry (mass = glass + rho pi R^2 h)."""
    fields = "[container]\nradius = 0.04\nfill_height = 0.06\nheight = 0.12\n"
    p = from_toml(
        GOOD.replace("[options]", fields + "glass_mass = 0.3\nliquid_density = 800\n[options]")
    )
    c = p.container
    assert (c.height, c.glass_mass, c.liquid_density) == (0.12, 0.3, 800.0)
    assert c.freeboard == pytest.approx(0.06)
    assert c.payload_mass == pytest.approx(0.3 + 800 * np.pi * 0.04**2 * 0.06, rel=1e-12)
    with pytest.raises(ValueError, match=r"Container.height must exceed fill_height"):
        from_toml(GOOD.replace("[options]", "[container]\nheight = 0.01\n[options]"))


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (("t_f = 2.0", "t_f = -1.0"), "t_f must be a finite number > 0"),
        (("dt = 0.01", "dt = 0.03"), "dt=0.03 s does not divide t_f=2.0 s into whole intervals"),
        (("dt = 0.01", "dt = 1.0"), r"into 2 interval\(s\); at least 3 are needed"),
        (("q0_deg = [-7.7,", "q0_deg = [-179.0,"), r"q0\[0\]=.* outside the joint limits"),
        (
            ("displacement = [0.0, 0.5, 0.0]", "displacement = [0.0, nan, 0.0]"),
            "displacement must be finite",
        ),
        (
            ("tilt_tolerance_deg = 0.4", "tilt_tolerance = 0.4"),
            r"unknown option\(s\) \['tilt_tolerance'\]",
        ),
        # a cone of 200 deg holds every axis, a yaw of 1e9 deg every yaw: both were accepted
        (
            ("tilt_tolerance_deg = 0.4", "tilt_tolerance_deg = 200"),
            r"options.tilt_tolerance_deg must be an angle below 90 deg, got 200",
        ),
        (
            ("tilt_tolerance_deg = 0.4", "yaw_tolerance_deg = 1e9"),
            r"options.yaw_tolerance_deg must be an angle at most 180 deg, got 1000000000.0",
        ),
        (("t_f = 2.0", "t_f = 2.0\nspeed = 3"), r"unknown key\(s\) \['speed'\] in \[motion\]"),
        (("[options]", "[option]"), r"unknown key\(s\) \['option'\]"),
        (
            ("displacement = [0.0, 0.5, 0.0]", "displacement = [0.0, 0.5]"),
            r"displacement must have shape \(3,\)",
        ),
        (('model = "iiwa7"', 'model = "kuka9"'), "unknown example-robot-data arm 'kuka9'"),
        (  # it loaded and planned: torque_violated with a 3.7 m arrival error
            ("displacement = [0.0, 0.5, 0.0]", "displacement = [0.0, 5.0, 0.0]"),
            r"from the arm's first joint, beyond the farthest the container can be, 1.208 m",
        ),
        (("[motion]", "[motion"), "malformed TOML"),
    ],
)
def test_bad_problems_name_the_field(change: tuple[str, str], message: str) -> None:
    text = GOOD.replace(*change)
    assert text != GOOD
    with pytest.raises(ValueError, match=message):
        from_toml(text)


def test_problem_validation_in_code(iiwa: osl.Robot) -> None:
    q0 = np.radians([-7.7, 87.8, -107.2, -35.2, 103.0, -78.4, 0.0])
    with pytest.raises(ValueError, match=r"q0 must have shape \(7,\)"):
        osl.Problem(iiwa, q0[:5], [0, 0.5, 0])
    with pytest.raises(ValueError, match="q0 must be finite"):
        osl.Problem(iiwa, np.full(7, np.nan), [0, 0.5, 0])
    with pytest.raises(ValueError, match="options.free_yaw must be true or false"):
        osl.Problem(iiwa, q0, [0, 0.5, 0], options={"free_yaw": "yes"})
    with pytest.raises(ValueError, match="unknown problem 'C'"):
        osl.problems.load("C")
    with pytest.raises(ValueError, match="problem file 'no/such.toml' not found"):
        osl.problems.load("no/such.toml")


def test_sizes_beyond_what_a_run_can_hold_are_refused_up_front(
    iiwa: osl.Robot, problem_a: osl.Problem
) -> None:
    """10 million steps filled the memory before any solver failed; 1e9 s never finished."""
    with pytest.raises(ValueError, match=r"into 10000000 intervals; at most 100000"):
        problem_a.with_steps(10_000_000)
    assert problem_a.with_steps(100_000).N == 100_000  # 1 kHz over 100 s: the largest
    longest = r"t_f=1000000000.0 s is beyond the longest transport this library plans, 3600 s"
    with pytest.raises(ValueError, match=longest):
        osl.Problem(iiwa, problem_a.q0, problem_a.displacement, t_f=1e9, dt=5e7)


def test_a_builtin_name_means_the_builtin_problem(tmp_path: Path, monkeypatch) -> None:
    """A stray file named like a built-in problem in the working folder does not shadow it;
    given as a path it is read."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "A").write_text("not TOML at all\n")
    assert osl.problems.load("A").name == "A"
    with pytest.raises(ValueError, match="malformed TOML"):
        osl.problems.load("./A")


def test_start_and_displacement_are_read_only(problem_a) -> None:
    """Writing into problem.q0 changed the problem but left its start pose stale (fk(q0) - x0
    = 0.22 m): the arrays are read-only, and a changed start is a new problem."""
    import dataclasses  # noqa: PLC0415

    for name in ("q0", "displacement"):
        with pytest.raises(ValueError, match="read-only"):
            getattr(problem_a, name)[0] += 0.3
    turned = problem_a.q0 + np.r_[0.1, np.zeros(6)]  # about the vertical axis: still upright
    moved = dataclasses.replace(problem_a, q0=turned)
    assert np.allclose(moved.x0, moved.robot.fk(moved.q0)[0], atol=1e-12)
    assert np.allclose(problem_a.x0, problem_a.robot.fk(problem_a.q0)[0], atol=1e-12)
