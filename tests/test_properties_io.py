"""Property-based tests of the inputs and files (issue 11): the TOML problem loader, the
trajectory .npz round trip and its corruption, and the CSV quaternions.

Every check is against the inputs themselves (round trips), an invariant (unit quaternions,
qw >= 0) or an independent formula (quaternion -> matrix written out below)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st
from quaternion_oracle import quaternion_to_matrix

import ocp_slosh as osl
from ocp_slosh.problems import from_toml

FAST = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# iiwa7 joint limits [deg] (the datasheet's, as in the shipped URDF)
IIWA_LIMITS_DEG = [170, 120, 170, 120, 170, 120, 175]


# ----------------------------------------------------------------- a minimal TOML writer
def toml_value(v: Any) -> str:
    """TOML text of a value: inline tables and arrays, floats by repr (exact round trip)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # printable ASCII only (see the strategies): a TOML basic string
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(type(v))


def toml_text(doc: dict[str, Any]) -> str:
    return "\n".join(f"{k} = {toml_value(v)}" for k, v in doc.items()) + "\n"


# ----------------------------------------------------------------- valid problems
def finite(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


@st.composite
def valid_problem(draw: st.DrawFn) -> dict[str, Any]:
    in_degrees = draw(st.booleans())
    q0_deg = [draw(finite(-0.99 * lim, 0.99 * lim)) for lim in IIWA_LIMITS_DEG]
    n = draw(st.integers(3, 400))
    dt = draw(st.sampled_from([0.001, 0.002, 0.005, 0.01, 0.02, 0.05]))
    motion: dict[str, Any] = {
        "displacement": [draw(finite(-0.6, 0.6)) for _ in range(3)],
        "t_f": n * dt,
        "dt": dt,
    }
    if in_degrees:
        motion["q0_deg"] = q0_deg
    else:
        motion["q0"] = [math.radians(v) for v in q0_deg]
    options = {
        "max_start_tilt_deg": 180.0,  # any start: the problem says so
        "tilt_tolerance_deg": draw(finite(0.0, 5.0)),
        "yaw_tolerance_deg": draw(finite(0.0, 5.0)),
        "regularization": draw(finite(0.0, 1.0)),
        "free_yaw": draw(st.booleans()),
        "acceleration_bounds": draw(st.booleans()),
    }
    return {
        "name": draw(st.text(st.characters(min_codepoint=32, max_codepoint=126), max_size=12)),
        "robot": {"model": "iiwa7", "container_offset": draw(finite(0.0, 0.3))},
        "motion": motion,
        "container": {
            "radius": draw(finite(0.01, 0.2)),
            "fill_height": draw(finite(0.005, 0.3)),
        },
        "options": options,
    }


#: the iiwa 7's joint 1 origin [m] and its reach from there to the flange (KUKA's datasheet:
#: 0.34 m base to shoulder, 0.4 + 0.4 m upper arm and forearm, 0.126 m wrist to flange)
IIWA_JOINT1, IIWA_REACH = np.array([0.0, 0.0, 0.1575]), 0.34 - 0.1575 + 0.4 + 0.4 + 0.126


@FAST
@given(valid_problem())
def test_valid_problem_files_give_the_problem_they_describe(doc: dict[str, Any]) -> None:
    """The problem a file describes, or for a goal beyond the arm's reach (the container's
    start by Pinocchio plus the displacement, farther from joint 1 than the datasheet's
    straight arm) one error saying so."""
    motion = doc["motion"]
    q0 = np.radians(motion["q0_deg"]) if "q0_deg" in motion else np.array(motion["q0"])
    offset = doc["robot"]["container_offset"]
    x0, _ = osl.Robot.iiwa7(container_offset=offset).fk(q0)
    distance = np.linalg.norm(x0 + np.array(motion["displacement"]) - IIWA_JOINT1)
    assume(abs(distance - (IIWA_REACH + offset)) > 1e-6)  # not on the sphere itself
    if distance > IIWA_REACH + offset:
        with pytest.raises(ValueError, match="random.toml: the goal .* is out of reach"):
            from_toml(toml_text(doc), source="random.toml")
        return
    p = from_toml(toml_text(doc), source="random.toml")
    assert np.array_equal(p.q0, q0)
    assert np.array_equal(p.displacement, motion["displacement"])
    assert p.t_f == motion["t_f"] and p.dt == motion["dt"]
    assert p.N == round(motion["t_f"] / motion["dt"])
    assert p.name == doc["name"]
    assert p.robot.container_offset == doc["robot"]["container_offset"]
    assert p.container.radius == doc["container"]["radius"]
    assert p.container.fill_height == doc["container"]["fill_height"]
    for key, value in doc["options"].items():
        assert p.options[key] == value and type(p.options[key]) is type(value), key


# ----------------------------------------------------------------- invalid problems
BASE: dict[str, Any] = {
    "name": "base",
    "robot": {"model": "iiwa7", "container_offset": 0.1},
    "motion": {
        "q0_deg": [-7.7, 87.8, -107.2, -35.2, 103.0, -78.4, 0.0],
        "displacement": [0.0, 0.5, 0.0],
        "t_f": 2.0,
        "dt": 0.01,
    },
    "container": {"radius": 0.035, "fill_height": 0.05},
    "options": {"tilt_tolerance_deg": 0.5, "free_yaw": False},
}

text_values = st.text(st.characters(min_codepoint=32, max_codepoint=126), max_size=8)
non_finite = st.sampled_from([math.nan, math.inf, -math.inf])
tables = st.dictionaries(st.sampled_from(["a", "b", "radius"]), st.integers(0, 3), max_size=2)
not_a_number = st.one_of(
    text_values, st.booleans(), non_finite, st.lists(finite(0.1, 1.0), max_size=3), tables
)
positive_bad = st.one_of(not_a_number, finite(-1e3, 0.0))  # zero or negative
nonnegative_bad = st.one_of(not_a_number, finite(-1e3, -1e-9))
vector_bad = st.one_of(
    text_values,
    st.booleans(),
    finite(-1.0, 1.0),
    tables,
    st.lists(finite(-1.0, 1.0), max_size=12).filter(lambda v: len(v) not in (3, 7)),
    st.lists(st.one_of(st.booleans(), text_values, non_finite), min_size=1, max_size=3).map(
        lambda bad: [0.1, *bad, 0.2, 0.3, 0.4, 0.5][:7] + [0.0] * (7 - len(bad) - 5)
    ),
    st.lists(st.lists(finite(-1.0, 1.0), min_size=1, max_size=3), min_size=1, max_size=3),
)
not_a_table = st.one_of(
    st.lists(st.integers(0, 3), max_size=3), text_values, st.booleans(), finite(-1, 1)
)
not_a_bool = st.one_of(st.integers(0, 1), finite(-1.0, 1.0), non_finite, text_values, tables)
not_a_string = st.one_of(st.booleans(), finite(-1.0, 1.0), st.lists(text_values, max_size=2))

# (section or None for top level, key or None for the section itself, strategy of bad values)
BAD_FIELDS: list[tuple[str | None, str | None, st.SearchStrategy[Any]]] = [
    ("motion", "t_f", positive_bad),
    ("motion", "dt", positive_bad),
    ("motion", "q0_deg", vector_bad),
    ("motion", "displacement", vector_bad.filter(lambda v: not _is_vector(v, 7))),
    ("robot", "container_offset", nonnegative_bad),
    ("robot", "model", not_a_string),
    ("container", "radius", positive_bad),
    ("options", "tilt_tolerance_deg", nonnegative_bad),
    ("options", "regularization", nonnegative_bad),
    ("options", "max_start_tilt_deg", positive_bad),
    ("options", "free_yaw", not_a_bool),
    ("options", "acceleration_bounds", not_a_bool),
    ("options", "no_such_option", st.integers()),
    (None, "name", not_a_string),
    (None, "robot", not_a_table),
    (None, "motion", not_a_table),
    (None, "container", not_a_table),
    (None, "options", not_a_table),
]


def _is_vector(v: Any, n: int) -> bool:
    return isinstance(v, list) and len(v) == n


@st.composite
def invalid_problem(draw: st.DrawFn) -> tuple[str, dict[str, Any]]:
    section, key, values = draw(st.sampled_from(BAD_FIELDS))
    doc = json.loads(json.dumps(BASE))  # a deep copy
    value = draw(values)
    if section is None:
        doc[key] = value
    else:
        doc[section][key] = value
    return f"{section}.{key}={value!r}", doc


def test_the_base_problem_is_valid() -> None:
    assert from_toml(toml_text(BASE)).N == 200


@FAST
@given(invalid_problem())
def test_invalid_problem_files_always_give_a_value_error(case: tuple[str, dict]) -> None:
    label, doc = case
    with pytest.raises(ValueError, match=r"^<toml>: "):
        from_toml(toml_text(doc))


# ----------------------------------------------------------------- trajectory files
json_scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-(2**62), 2**62), finite(-1e300, 1e300), text_values
)
json_values = st.recursive(
    json_scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(text_values, inner, max_size=4)
    ),
    max_leaves=12,
)
any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)


@st.composite
def trajectories(draw: st.DrawFn) -> osl.Trajectory:
    n = draw(st.integers(2, 12))
    nq = draw(st.integers(1, 8))
    t0 = draw(finite(-100.0, 100.0))
    steps = draw(st.lists(finite(1e-3, 10.0), min_size=n - 1, max_size=n - 1))
    t = t0 + np.concatenate([[0.0], np.cumsum(steps)])
    assume(np.all(np.diff(t) > 0))

    def array(*shape: int) -> np.ndarray:
        size = int(np.prod(shape))
        return np.array(draw(st.lists(any_float, min_size=size, max_size=size))).reshape(shape)

    info = draw(st.dictionaries(text_values, json_values, max_size=5))
    return osl.Trajectory(t, array(n, nq), array(n - 1, nq), array(n, 3), array(n, 3, 3), info)


def _same(a: osl.Trajectory, b: osl.Trajectory) -> bool:
    arrays = all(
        np.array_equal(getattr(a, k), getattr(b, k), equal_nan=True)
        for k in ("t", "q", "u", "x", "R")
    )
    return arrays and a.info == b.info


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("trajectories")


@FAST
@given(traj=trajectories())
def test_save_load_round_trip_is_exact(traj: osl.Trajectory, folder: Path) -> None:
    back = osl.Trajectory.load(traj.save(folder / "round.npz"))
    assert _same(back, traj)


@pytest.fixture(scope="module")
def saved(folder: Path) -> tuple[osl.Trajectory, bytes]:
    rng = np.random.default_rng(7)
    n = 21
    traj = osl.Trajectory(
        0.01 * np.arange(n),
        rng.normal(size=(n, 7)),
        rng.normal(size=(n - 1, 7)),
        rng.normal(size=(n, 3)),
        np.tile(np.eye(3), (n, 1, 1)),
        {"status": "success", "zeta": 0.3, "step_times": [1e-3] * 20},
    )
    return traj, traj.save(folder / "clean.npz").read_bytes()


@FAST
@given(data=st.data())
def test_corrupted_files_give_a_value_error_or_the_same_trajectory(
    saved: tuple[osl.Trajectory, bytes], folder: Path, data: st.DataObject
) -> None:
    """A damaged file is refused with a ValueError; bytes that carry no content (zip header
    timestamps, say) may change without effect, but never into another trajectory."""
    traj, clean = saved
    raw = bytearray(clean)
    if data.draw(st.booleans(), label="truncate"):
        raw = raw[: data.draw(st.integers(0, len(raw) - 1), label="length")]
    else:
        for _ in range(data.draw(st.integers(1, 4), label="flips")):
            i = data.draw(st.integers(0, len(raw) - 1), label="position")
            raw[i] = data.draw(st.integers(0, 255).filter(lambda b, old=raw[i]: b != old))
    path = folder / "damaged.npz"
    path.write_bytes(bytes(raw))
    try:
        back = osl.Trajectory.load(path)
    except ValueError:
        return
    assert _same(back, traj)


# ----------------------------------------------------------------- CSV quaternions
@st.composite
def rotations(draw: st.DrawFn) -> np.ndarray:
    """Rotation matrices from random unit quaternions, often exact half turns (w = 0) and
    axis-aligned ones, where the sign of the conversion is delicate."""
    q = np.array([draw(st.sampled_from([0.0, 1.0]) | finite(-1.0, 1.0)) for _ in range(4)])
    if draw(st.booleans()):
        q[0] = 0.0  # a half turn
    assume(np.linalg.norm(q) > 1e-3)
    return quaternion_to_matrix(q / np.linalg.norm(q))


@FAST
@given(Rs=st.lists(rotations(), min_size=2, max_size=6), rate=st.none() | finite(5.0, 300.0))
# half a turn apart (Rz(pi) to Ry(pi)): the resampled blend was projected on a reflection
@example(Rs=[np.diag([-1.0, -1.0, 1.0])] * 5 + [np.diag([-1.0, 1.0, -1.0])], rate=12.0)
def test_csv_quaternions_are_unit_and_reproduce_the_rotation(
    Rs: list[np.ndarray], rate: float | None, folder: Path
) -> None:
    n = len(Rs)
    R = np.array(Rs)
    traj = osl.Trajectory(  # 0.5 s steps: every rate drawn gives two samples or more
        0.5 * np.arange(n), np.zeros((n, 1)), np.zeros((n - 1, 1)), np.zeros((n, 3)), R
    )
    table = np.loadtxt(traj.to_csv(folder / "q.csv", rate=rate), delimiter=",", skiprows=1, ndmin=2)
    quat = table[:, -4:]
    expected = R if rate is None else traj.resample(rate)["R"]
    assert len(quat) == len(expected)
    assert np.allclose(np.linalg.norm(quat, axis=1), 1.0, rtol=0, atol=1e-12)
    assert np.all(quat[:, 0] >= 0)
    for q, Rk in zip(quat, expected, strict=True):
        assert np.abs(quaternion_to_matrix(q) - Rk).max() < 1e-9
