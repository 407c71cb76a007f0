"""Named errors for bad problem inputs (issue 11): every bad value of a problem file or of a
Problem is a ValueError that names the field and the expected form, never a raw TypeError and
never silently accepted."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import ocp_slosh as osl
from ocp_slosh.problems import from_toml

Q0_DEG = "[-7.7, 87.8, -107.2, -35.2, 103.0, -78.4, 0.0]"
GOOD = f"""
name = "mine"
[robot]
model = "iiwa7"
container_offset = 0.10
[motion]
q0_deg = {Q0_DEG}
displacement = [0.0, 0.5, 0.0]
t_f = 2.0
dt = 0.01
[options]
tilt_tolerance_deg = 0.4
"""


def _toml(old: str, new: str) -> str:
    text = GOOD.replace(old, new)
    assert text != GOOD
    return text


# ------------------------------------------------------------------------- TOML files
@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            _toml(f"q0_deg = {Q0_DEG}", 'q0_deg = "1, 2, 3"'),
            r"\[motion\] q0_deg must be a vector of 7 finite numbers, got '1, 2, 3'",
        ),
        (
            _toml(f"q0_deg = {Q0_DEG}", 'q0 = "0.1"'),
            r"\[motion\] q0 must be a vector of 7 finite numbers",
        ),
        (
            _toml(f"q0_deg = {Q0_DEG}", "q0_deg = [true, 87.8, -107.2, -35.2, 103.0, -78.4, 0.0]"),
            r"\[motion\] q0_deg must be a vector of 7 finite numbers",
        ),
        (
            _toml(f"q0_deg = {Q0_DEG}", "q0_deg = { a = 1 }"),
            r"\[motion\] q0_deg must be a vector of 7 finite numbers",
        ),
        (
            _toml("container_offset = 0.10", 'container_offset = "0.1"'),
            r"\[robot\] container_offset must be a finite number >= 0, got '0.1'",
        ),
        (
            _toml("container_offset = 0.10", "container_offset = -0.1"),
            r"\[robot\] container_offset must be a finite number >= 0, got -0.1",
        ),
        (
            _toml("container_offset = 0.10", "container_offset = nan"),
            r"\[robot\] container_offset must be a finite number >= 0",
        ),
        (
            _toml("displacement = [0.0, 0.5, 0.0]", "displacement = [[0.0, 0.5, 0.0]]"),
            r"\[motion\] displacement must be a flat array of 3 finite numbers",
        ),
        (_toml("t_f = 2.0", "t_f = true"), r"\[motion\] t_f must be a finite number > 0, got True"),
        (_toml("dt = 0.01", "dt = nan"), r"\[motion\] dt must be a finite number > 0, got nan"),
        (
            _toml("tilt_tolerance_deg = 0.4", "regularization = true"),
            r"options.regularization must be a finite number >= 0, got True",
        ),
        (
            _toml("tilt_tolerance_deg = 0.4", "tilt_tolerance_deg = nan"),
            r"options.tilt_tolerance_deg must be a finite number >= 0, got nan",
        ),
        (
            _toml("tilt_tolerance_deg = 0.4", "free_yaw = 1"),
            "options.free_yaw must be true or false",
        ),
        (_toml('model = "iiwa7"', "model = 7"), r"\[robot\] model must be a string"),
        (_toml('name = "mine"', "name = 3"), r"name must be a string"),
        (
            "robot = 3\n" + GOOD.replace('[robot]\nmodel = "iiwa7"\ncontainer_offset = 0.10\n', ""),
            r"\[robot\] must be a table",
        ),
    ],
)
def test_bad_toml_values_name_the_field(text: str, message: str) -> None:
    with pytest.raises(ValueError, match=message) as err:
        from_toml(text, source="p.toml")
    assert str(err.value).startswith("p.toml: ")


def test_toml_options_as_a_list_fails_as_a_value_error_today() -> None:
    text = "options = [1, 2]\n" + GOOD.split("[options]")[0]
    with pytest.raises(ValueError, match=r"\[options\] must be a table"):
        from_toml(text)


def test_zero_container_offset_is_allowed() -> None:
    p = from_toml(_toml("container_offset = 0.10", "container_offset = 0"))
    assert p.robot.container_offset == 0.0


def test_the_robot_checks_its_container_offset_as_the_problem_file_does() -> None:
    for bad in (-0.1, "0.1", float("nan")):  # -1 was accepted by the API, refused by the TOML
        with pytest.raises(ValueError, match="container_offset must be a finite number >= 0"):
            osl.Robot.iiwa7(container_offset=bad)


# ------------------------------------------------------------------------- Problem
@pytest.fixture(scope="module")
def q0_a() -> np.ndarray:
    return osl.problems.load("A").q0


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"t_f": True}, "t_f must be a finite number > 0, got True"),
        ({"dt": "0.01"}, "dt must be a finite number > 0, got '0.01'"),
        ({"options": {"regularization": True}}, "options.regularization must be a finite number"),
        ({"options": {"yaw_tolerance_deg": float("nan")}}, "options.yaw_tolerance_deg must be"),
        ({"options": {"acceleration_bounds": float("nan")}}, "options.acceleration_bounds must"),
        ({"options": {"max_start_tilt_deg": 0.0}}, "options.max_start_tilt_deg must be"),
        ({"options": [1, 2]}, r"options must be a table \(dict\)"),
        ({"displacement": [0.0, True, 0.0]}, "displacement must be a vector of 3 finite numbers"),
    ],
)
def test_bad_problem_arguments(iiwa: osl.Robot, q0_a, kwargs, message) -> None:
    args = {"robot": iiwa, "q0": q0_a, "displacement": [0.0, 0.5, 0.0], **kwargs}
    with pytest.raises(ValueError, match=message):
        osl.Problem(**args)


def _tilt_deg(robot: osl.Robot, q: np.ndarray) -> float:
    """Angle of the glass axis from world +z, by Pinocchio directly."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    axis = data.oMf[robot.model.getFrameId("glass")].rotation[:, 2]
    return float(np.degrees(np.arccos(np.clip(axis[2], -1.0, 1.0))))


def test_a_tilted_start_is_an_error_naming_the_angle(iiwa: osl.Robot, q0_a) -> None:
    q0 = q0_a.copy()
    q0[5] += np.radians(5.0)  # the wrist joint before the flange tilts the glass
    angle = _tilt_deg(iiwa, q0)
    assert 4.0 < angle < 6.0
    with pytest.raises(ValueError, match="max_start_tilt_deg") as err:
        osl.Problem(iiwa, q0, [0.0, 0.5, 0.0])
    assert f"tilted {angle:.2f} deg from upright" in str(err.value)
    # the problem may say otherwise
    p = osl.Problem(iiwa, q0, [0.0, 0.5, 0.0], options={"max_start_tilt_deg": 10.0})
    assert p.start_tilt_deg == pytest.approx(angle, abs=1e-9)
    # by default a start must lie within the tilt family's tolerance at rest (0.5 deg): one
    # tilted 0.8 deg could meet it at t_0 only by a lurch of g tan(0.8 deg) = 0.14 m/s^2
    q0 = q0_a.copy()
    q0[5] += np.radians(0.8)
    assert 0.5 < _tilt_deg(iiwa, q0) < 1.0
    with pytest.raises(ValueError, match="within options.max_start_tilt_deg = 0.5 deg"):
        osl.Problem(iiwa, q0, [0.0, 0.5, 0.0])
    assert osl.Problem(iiwa, q0, [0.0, 0.5, 0.0], options={"tilt_tolerance_deg": 1.0,
                       "max_start_tilt_deg": 1.0}).start_tilt_deg < 1.0  # fmt: skip


def test_panda_ready_pose_carries_the_glass_upside_down() -> None:
    panda = osl.Robot.from_example_robot_data("panda")
    ready = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
    assert _tilt_deg(panda, ready) > 179.0
    with pytest.raises(ValueError, match=r"tilted 1[78]\d\.\d\d deg from upright"):
        osl.Problem(panda, ready, [0.0, 0.3, 0.0])


def test_builtin_starts_are_upright() -> None:
    for name in ("A", "B"):
        p = osl.problems.load(name)
        assert _tilt_deg(p.robot, p.q0) < 1e-3


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        ({"noise": -1e-3}, "noise must be a finite number >= 0, got -0.001"),
        ({"latency": 1.5}, "latency must be a whole number of steps >= 0, got 1.5"),
        ({"latency": 300}, "latency must be at most the problem's N = 20 steps, got 300"),
        ({"seed": -1}, "seed must be an integer >= 0, got -1"),  # numpy's words named no seed
        ({"seed": 1.5}, "seed must be an integer >= 0, got 1.5"),  # was a TypeError
        ({"plant_options": "ramp"}, "plant_options must be a mapping"),
    ],
)
def test_closed_loop_options_are_checked(problem_a, bad, message) -> None:
    problem = problem_a.with_steps(20)
    with pytest.raises(ValueError, match=message):
        osl.simulate(problem, osl.solvers.RecedingQP(problem, 0.0), warn=False, **bad)
