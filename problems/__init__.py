"""Built-in problems and the TOML problem format.

A problem file::

    name = "A"
    description = "..."

    [robot]
    model = "iiwa7"            # "iiwa7", an example-robot-data arm ("panda", "ur5"), or
    # urdf = "arm.urdf"        # a URDF path (relative to the file) with flange = "frame"
    container_offset = 0.10    # [m] flange -> container frame along the flange z-axis

    [motion]
    q0_deg = [0, 30, 0, -60, 0, 90, 0]   # or q0 = [...] in rad
    displacement = [0.0, 0.5, 0.0]       # [m], world frame
    t_f = 2.0                            # [s]
    dt = 0.01                            # [s]

    [container]                # optional, ocp_slosh.liquid.Container fields
    radius = 0.035
    fill_height = 0.05
    height = 0.09              # [m] rim above the bottom (the spill margin)
    glass_mass = 0.15          # [kg] empty glass (the payload of the torques)

    [options]                  # optional, ocp_slosh.problem.DEFAULT_OPTIONS keys
    tilt_tolerance_deg = 0.5

Unknown sections or keys are an error, so that a typo never passes silently.
"""

from __future__ import annotations

import dataclasses
import importlib.resources
from pathlib import Path
from typing import Any

import numpy as np

from ocp_slosh.liquid import Container
from ocp_slosh.problem import Problem
from ocp_slosh.robot import Robot
from ocp_slosh.validation import as_vector, positive, read_utf8, short_repr

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

BUILTIN = {"A": "scenario_a.toml", "B": "scenario_b.toml"}

_SCHEMA: dict[str, set[str]] = {
    "": {"name", "description", "robot", "motion", "container", "options", "notes"},
    "robot": {"model", "urdf", "flange", "container_offset"},
    "motion": {"q0", "q0_deg", "displacement", "t_f", "dt"},
    # every field of the dataclass: height (the spill margin's rim), glass_mass and
    # liquid_density (the payload of the torques) were refused
    "container": {f.name for f in dataclasses.fields(Container)},
}


def available() -> dict[str, str]:
    """Built-in problem names and the first sentence of their descriptions."""
    out = {}
    for name in BUILTIN:
        text = " ".join(load(name).description.split())
        out[name] = text.split(". ")[0].rstrip(".") + "."
    return out


def load(name_or_path: str | Path) -> Problem:
    """A built-in problem ("A", "B") or a problem TOML file. A built-in name means the
    built-in problem even where a file of that name exists; such a file is read when given
    as a path (``./A``)."""
    key = str(name_or_path)
    if not key.strip():  # Path("") is the current folder
        raise ValueError(
            f"problem {key!r}: expected a built-in problem name {sorted(BUILTIN)} or a problem "
            "TOML file"
        )
    if key.upper() in BUILTIN and not isinstance(name_or_path, Path):
        res = importlib.resources.files("ocp_slosh.problems") / BUILTIN[key.upper()]
        return from_toml(res.read_text(encoding="utf-8"), base=None, source=BUILTIN[key.upper()])
    path = Path(key)
    if path.is_dir():
        raise ValueError(f"problem {key!r} is a folder; expected a built-in name or a TOML file")
    if not path.is_file():
        if path.suffix.lower() == ".toml" or len(path.parts) > 1:  # meant as a file
            raise ValueError(f"problem file {key!r} not found (from {Path.cwd()})")
        raise ValueError(
            f"unknown problem {key!r}: expected one of {sorted(BUILTIN)} or a TOML file path"
        )
    text = read_utf8(key, "problem file", "a TOML file is expected")  # TOML is UTF-8
    return from_toml(text, base=path.parent, source=str(path))


def _check_keys(table: dict[str, Any], section: str, source: str) -> None:
    unknown = sorted(set(table) - _SCHEMA[section])
    if unknown:
        where = f"[{section}]" if section else "top level"
        raise ValueError(
            f"{source}: unknown key(s) {unknown} in {where}; expected {sorted(_SCHEMA[section])}"
        )


def _table(data: dict[str, Any], section: str, source: str) -> dict[str, Any]:
    value = data.get(section, {})
    if not isinstance(value, dict):
        raise ValueError(
            f"{source}: [{section}] must be a table (a [{section}] section or "
            f"{section} = {{ key = value }}), got {short_repr(value)}"
        )
    return value


def _string(table: dict[str, Any], key: str, where: str, default: str) -> str:
    value = table.get(key, default)
    if not isinstance(value, str):
        raise ValueError(f'{where}{key} must be a string ("..."), got {short_repr(value)}')
    return value


def from_toml(text: str, base: Path | None = None, source: str = "<toml>") -> Problem:
    """Parse a problem from TOML text (see the module docstring for the format).

    Every bad value is a ValueError that starts with ``source`` and names the field and the
    expected form.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{source}: malformed TOML: {_one_line(err)}") from err
    _check_keys(data, "", source)
    tables = {s: _table(data, s, source) for s in ("robot", "motion", "container", "options")}
    for section in ("robot", "motion", "container"):
        _check_keys(tables[section], section, source)
    if "motion" not in data:
        raise ValueError(f"{source}: missing [motion] table")
    try:
        return _problem(data, tables, base, source)
    except ValueError as err:
        raise ValueError(f"{source}: {_one_line(err)}") from None


def _problem(
    data: dict[str, Any], tables: dict[str, dict[str, Any]], base: Path | None, source: str
) -> Problem:
    name = _string(data, "name", "", source)
    description = _string(data, "description", "", "")
    _string(data, "notes", "", "")
    robot = _robot(tables["robot"], base)
    motion = tables["motion"]
    if ("q0" in motion) == ("q0_deg" in motion):
        raise ValueError("[motion] needs exactly one of q0 (rad) or q0_deg (deg)")
    if "displacement" not in motion:
        raise ValueError("[motion] needs displacement = [dx, dy, dz] (m)")
    if "q0_deg" in motion:
        q0 = np.radians(_vector(motion, "q0_deg", robot.nq))
    else:
        q0 = _vector(motion, "q0", robot.nq)
    return Problem(
        robot=robot,
        q0=q0,
        displacement=_vector(motion, "displacement", 3),
        t_f=positive(motion.get("t_f", 2.0), "[motion] t_f"),
        dt=positive(motion.get("dt", 0.01), "[motion] dt"),
        container=Container(**tables["container"]),
        options=dict(tables["options"]),
        name=name,
        description=description,
    )


def _vector(motion: dict[str, Any], key: str, length: int) -> np.ndarray:
    """A flat TOML array of ``length`` finite numbers (a nested array is an error)."""
    value = motion[key]
    if isinstance(value, list) and any(isinstance(v, (list, dict)) for v in value):
        raise ValueError(
            f"[motion] {key} must be a flat array of {length} finite numbers, "
            f"got {short_repr(value)}"
        )
    return as_vector(value, length, f"[motion] {key}")


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def _robot(table: dict[str, Any], base: Path | None) -> Robot:
    where = "[robot] "
    offset = positive(table.get("container_offset", 0.10), f"{where}container_offset", True)
    if "urdf" in table:
        if "flange" not in table:
            raise ValueError(f'{where}with urdf needs flange = "frame name"')
        path = Path(_string(table, "urdf", where, ""))
        flange = _string(table, "flange", where, "")
        if base is not None and not path.is_absolute():
            path = base / path
        return Robot.from_urdf(path, flange, container_offset=offset)
    model = _string(table, "model", where, "iiwa7")
    flange = table.get("flange")
    if flange is not None:
        flange = _string(table, "flange", where, "")
    if model == "iiwa7":
        if flange is not None:
            raise ValueError(f"{where}flange is only for urdf or example-robot-data arms")
        return Robot.iiwa7(container_offset=offset)
    return Robot.from_example_robot_data(model, flange_frame=flange, container_offset=offset)
