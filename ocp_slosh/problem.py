"""The transport problem: robot, start configuration, displacement, timing, container."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any

import numpy as np

from .discretization import Grid, whole_intervals
from .liquid import Container
from .robot import Robot
from .validation import as_vector, positive, short_repr, whole

#: options every solver reads, with their defaults
DEFAULT_OPTIONS: dict[str, Any] = {
    "tilt_tolerance_deg": 0.5,  # exact set: angle between axis and specific force [deg]
    "yaw_tolerance_deg": 0.5,  # exact set: rotation about the container axis [deg]
    "acceleration_bounds": True,  # constraint family 3 on/off
    "regularization": 0.002,  # weight of mean ||u||^2 [1/(rad/s)^2] in the shared objective
    "free_yaw": False,  # leave the rotation about the container axis free
    # largest angle of the container axis at q0 from upright [deg]; the default tilt
    # tolerance, since a start tilted beyond it can meet the tilt family at t_0 only by a lurch
    # from rest (a sideways acceleration of g tan(tilt) in the first step)
    "max_start_tilt_deg": 0.5,
    # family 6 of the shared set: |u_k - u_{k-1}| / dt per joint [rad/s^2], at rest before
    # t_0 and after t_N; None: not imposed (the paper has no joint-acceleration bound)
    "joint_acceleration_limit": None,
    # family 2-3: the state the corridor's bound replans start from. "per-target" (the default
    # since round one): each replan, towards x_f or x_f -/+ zeta alpha, is the quintic through
    # the last three positions ending on its own target, so the bounds start from states that
    # move with their targets; "shared": both bounds start from the centre replan's state, as
    # eq. 13 writes it (v^+- = f'(x_f +- zeta alpha, x(t), v(t), a(t), T')): on most steps
    # the velocity corridor is 5-5.9x and the acceleration corridor 1.6-1.9x narrower (README,
    # Method notes)
    "corridor_state": "per-target",
}
#: the values of option ``corridor_state``
CORRIDOR_STATES = ("per-target", "shared")


#: the most control intervals of a problem: 1 kHz over 100 s. Every solver's memory and time
#: grow with N (a whole-horizon NLP of 2000 steps takes seconds), and a run of 1e7 steps would
#: fill the memory before it failed
MAX_STEPS = 100_000
#: the longest transport [s]: the liquid's simulation steps at a fraction of its period over
#: t_f plus the hold, so a duration of 1e9 s would not finish
MAX_DURATION = 3600.0


@dataclass
class Problem:
    """Carry the container from the pose at ``q0`` by ``displacement`` in ``t_f`` seconds.

    Args:
        robot: the arm (default iiwa7).
        q0: start configuration [rad], container upright at rest.
        displacement: goal minus start of the container origin [m], world frame.
        t_f: motion duration [s]; dt: control interval [s], must divide t_f.
        container: liquid container (for slosh metrics).
        options: see ``DEFAULT_OPTIONS``; unknown keys are an error. A start whose container
            axis is more than ``max_start_tilt_deg`` (default 0.5 deg, the default tilt
            tolerance) from upright is an error.
        name, description: labels.
    """

    robot: Robot
    q0: np.ndarray
    displacement: np.ndarray
    t_f: float = 2.0
    dt: float = 0.01
    container: Container = field(default_factory=Container)
    options: dict[str, Any] = field(default_factory=dict)
    name: str = "custom"
    description: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.robot, Robot):
            raise ValueError(f"robot must be an ocp_slosh.Robot, got {type(self.robot).__name__}")
        if self.robot.nq < 6:  # det(J J^T) of the 6-row Jacobian vanishes: m_max was noise
            raise ValueError(
                f"robot {self.robot.name!r} has {self.robot.nq} joints; a transport problem "
                "needs at least 6: the manipulability index sqrt(det J J^T) of the container's "
                "6-row Jacobian is 0 below that, and the tilt, yaw and path take 6"
            )
        self.q0 = as_vector(self.q0, self.robot.nq, "q0")
        self.displacement = as_vector(self.displacement, 3, "displacement")
        # read-only: ``q = problem.q0; q[0] += 0.3`` changed the problem and left its start
        # pose (x0, R0, computed once) stale; a changed problem is dataclasses.replace(...)
        self.q0.setflags(write=False)
        self.displacement.setflags(write=False)
        self.t_f = positive(self.t_f, "t_f")
        self.dt = positive(self.dt, "dt")
        if self.t_f > MAX_DURATION:
            raise ValueError(
                f"t_f={self.t_f} s is beyond the longest transport this library plans, "
                f"{MAX_DURATION:g} s"
            )
        n = whole_intervals(self.t_f, self.dt)
        if n > MAX_STEPS:
            raise ValueError(
                f"dt={self.dt} divides t_f={self.t_f} into {n} intervals; at most {MAX_STEPS} "
                "are planned (1 kHz for 100 s)"
            )
        lo, hi = self.robot.lower, self.robot.upper
        bad = np.flatnonzero((self.q0 < lo) | (self.q0 > hi))
        if bad.size:
            i = int(bad[0])
            raise ValueError(
                f"q0[{i}]={self.q0[i]:.4f} rad is outside the joint limits "
                f"[{lo[i]:.4f}, {hi[i]:.4f}] of joint {self.robot.model.names[i + 1]!r}"
            )
        if not isinstance(self.container, Container):
            raise ValueError("container must be an ocp_slosh.liquid.Container")
        if not isinstance(self.options, dict) or not all(isinstance(k, str) for k in self.options):
            raise ValueError(
                f"options must be a table (dict) of option names to values, got "
                f"{short_repr(self.options)}; keys among {sorted(DEFAULT_OPTIONS)}"
            )
        unknown = sorted(set(self.options) - set(DEFAULT_OPTIONS))
        if unknown:
            raise ValueError(
                f"unknown option(s) {unknown}; expected keys among {sorted(DEFAULT_OPTIONS)}"
            )
        self.options = {**DEFAULT_OPTIONS, **self.options}
        for key in ("tilt_tolerance_deg", "yaw_tolerance_deg", "regularization"):
            self.options[key] = positive(self.options[key], f"options.{key}", allow_zero=True)
        # a cone of 90 deg or more about the specific force holds every axis of the upper
        # half-space (200 deg was accepted), and a yaw beyond 180 deg is every yaw
        tilt_ok = self.options["tilt_tolerance_deg"] < 90.0
        for key, ok, bound in (
            ("tilt_tolerance_deg", tilt_ok, "below 90"),
            ("yaw_tolerance_deg", self.options["yaw_tolerance_deg"] <= 180.0, "at most 180"),
        ):
            if not ok:
                raise ValueError(
                    f"options.{key} must be an angle {bound} deg, got {self.options[key]!r}"
                )
        self.options["max_start_tilt_deg"] = positive(
            self.options["max_start_tilt_deg"], "options.max_start_tilt_deg"
        )
        for key in ("acceleration_bounds", "free_yaw"):  # validation.flag, in TOML's words
            if not isinstance(self.options[key], (bool, np.bool_)):
                raise ValueError(f"options.{key} must be true or false, got {self.options[key]!r}")
            self.options[key] = bool(self.options[key])
        if self.options["corridor_state"] not in CORRIDOR_STATES:
            raise ValueError(
                f"options.corridor_state must be one of {CORRIDOR_STATES}, got "
                f"{short_repr(self.options['corridor_state'])}"
            )
        self.options["joint_acceleration_limit"] = _acceleration_limit(
            self.options["joint_acceleration_limit"], self.robot.nq
        )
        centre, reach = self.robot.reach()
        distance = float(np.linalg.norm(self.xf - centre))
        if distance > reach:
            raise ValueError(
                f"the goal x_f = x_0 + displacement {np.round(self.xf, 4).tolist()} m is "
                f"{distance:.3f} m from the arm's first joint, beyond the farthest the "
                f"container can be, {reach:.3f} m: displacement "
                f"{np.round(self.displacement, 4).tolist()} m is out of reach"
            )
        tilt = self.start_tilt_deg
        if tilt > self.options["max_start_tilt_deg"]:
            raise ValueError(
                f"the container axis at q0 is tilted {tilt:.2f} deg from upright (world +z; "
                f"container axis {np.round(self.R0[:, 2], 4).tolist()}): the glass must start "
                f"upright, within options.max_start_tilt_deg = "
                f"{self.options['max_start_tilt_deg']:g} deg; choose an upright q0 or raise "
                "max_start_tilt_deg to allow this start"
            )

    def with_options(self, **options: Any) -> Problem:
        """A copy of this problem with ``options`` changed (checked as in the constructor),
        e.g. ``problem.with_options(joint_acceleration_limit=10.0)``."""
        return replace(self, options={**self.options, **options})

    def with_steps(self, N: int) -> Problem:
        """A copy of this problem on N control intervals over the same duration (dt = t_f / N)."""
        return replace(self, dt=self.t_f / whole(N, "N", 3, what="a whole number"))

    @property
    def joint_acceleration_limit(self) -> np.ndarray | None:
        """Per-joint bound on |u_k - u_{k-1}| / dt [rad/s^2] (the arm at rest before t_0 and
        after t_N), or None when the problem imposes none (option
        ``joint_acceleration_limit``)."""
        limit = self.options["joint_acceleration_limit"]
        return None if limit is None else np.array(limit, dtype=float)

    @property
    def start_tilt_deg(self) -> float:
        """Angle [deg] between the container axis at q0 and the world's upward z-axis."""
        axis = self.R0[:, 2]
        return float(np.degrees(np.arctan2(np.hypot(axis[0], axis[1]), axis[2])))

    @cached_property
    def grid(self) -> Grid:
        return Grid(round(self.t_f / self.dt), self.dt)

    @property
    def N(self) -> int:
        """Number of control steps (t_f = N dt)."""
        return self.grid.N

    @cached_property
    def start_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Container position [m] and rotation at q0."""
        return self.robot.fk(self.q0)

    @property
    def x0(self) -> np.ndarray:
        """Start position of the container origin [m], world frame (z up)."""
        return self.start_pose[0]

    @property
    def R0(self) -> np.ndarray:
        """Start rotation of the container (3, 3): its axes as columns, in the world frame."""
        return self.start_pose[1]

    @property
    def xf(self) -> np.ndarray:
        """Goal position of the container origin [m]."""
        return self.x0 + self.displacement

    @property
    def m_max(self) -> float:
        """The robot's largest manipulability sqrt(det(J J^T)) over its joint box, the
        objective's normalization (J: the container frame's 6 x nv Jacobian in world-aligned
        axes, linear rows first; the value mixes m and rad, so only ratios m / m_max mean
        anything)."""
        return self.robot.max_manipulability()


def _acceleration_limit(value: object, n: int) -> list[float] | None:
    """The option ``joint_acceleration_limit``: None, one positive number for every joint or
    ``n`` of them [rad/s^2]; stored as a list (TOML- and JSON-friendly)."""
    if value is None:
        return None
    expected = (
        f"options.joint_acceleration_limit must be a positive number or {n} of them [rad/s^2]"
    )
    if isinstance(value, (bool, np.bool_, str)):
        raise ValueError(f"{expected}, got {short_repr(value)}")
    try:
        arr = np.broadcast_to(np.asarray(value, dtype=float), (n,))
    except (TypeError, ValueError) as err:
        raise ValueError(f"{expected}, got {short_repr(value)}") from err
    if not np.all(np.isfinite(arr) & (arr > 0)):
        raise ValueError(f"{expected}, got {short_repr(value)}")
    return [float(v) for v in arr]
