"""The shared constraint set (DESIGN.md), written once for every solver and metric.

Families, for a discrete trajectory q_0..q_N with container positions x_k and rotations R_k:

1. joint limits: q_k inside the joint box, |u_k| <= velocity limit;
2. ``velocity_corridor`` (eq. 12-13): the step velocity (x_{k+1} - x_k)/dt lies, per axis,
   between the velocities of the minimum-jerk replans from the state at t_k towards
   x_f -/+ zeta alpha(t_k); the replans are linear in the target, so the corridor is its
   centre (replan towards x_f) plus or minus a half-width. The state each bound replan starts
   from is problem option ``corridor_state``: "per-target" (default) fits it through the last
   three positions and the bound's own target, "shared" takes the centre's (eq. 13 as
   written; a narrower corridor at the same zeta);
3. ``acceleration_corridor``: the acceleration (x_{k+2} - 2 x_{k+1} + x_k)/dt^2 lies between
   the same two replans' accelerations, for k <= N-2 (k <= N-3 with the shared state, where
   step N-2's bounds coincide; switch: option ``acceleration_bounds``);
4. ``tilt``: the angle between the container axis R_k e_z and the target axis is at most the
   tolerance, at t_0..t_N and once more at rest after arrival (the glass is put down upright).
   Target: the specific force a_k + g e_z (``tilt="quasi-static"``, eq. 1) or the start axis
   (``tilt="none"``);
5. ``yaw``: the rotation about the container axis relative to the start stays within its
   tolerance, unless ``free_yaw``;
6. ``joint_acceleration``: |u_k - u_{k-1}| / dt at most the problem's
   ``joint_acceleration_limit`` per joint, for k = 0..N with the arm at rest before t_0 and
   after t_N (u_{-1} = u_N = 0), so that an arm can follow the plan (off, and 0, when the
   problem sets no limit: the paper has none).

The online QP takes the next-step form of these functions (linearized), the offline NLP the
whole-horizon form; :meth:`ConstraintSet.violations` measures any trajectory against them.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from .discretization import joint_accelerations, padded_history
from .minjerk import scaling, smoothstep
from .tilt import G, specific_force, twist_angle
from .validation import flag, is_number

if TYPE_CHECKING:
    from .problem import Problem

TILT_MODES = ("quasi-static", "none", "dynamic")

Array = Any


def tilt_mode(tilt: bool | str) -> str:
    """Normalize the ``tilt`` option: True -> "quasi-static", False -> "none"."""
    if tilt is True:
        return "quasi-static"
    if tilt is False:
        return "none"
    if isinstance(tilt, str) and tilt in TILT_MODES:
        return tilt
    raise ValueError(f"tilt must be True, False or one of {TILT_MODES}, got {tilt!r}")


#: a corridor half-width beyond this [m/s, m/s^2] is no bound (inf), as Ipopt reads bounds
#: beyond 1e19: zeta = 1e308 made the solvers' complementarity sums overflow
UNBOUNDED = 1e19


def _unbounded_beyond(half_width: float) -> float:
    return float(half_width) if half_width < UNBOUNDED else np.inf


def check_zeta(zeta: object) -> float:
    """The corridor width parameter zeta [m] as a float >= 0, or a ValueError."""
    if not is_number(zeta) or not np.isfinite(float(zeta)) or float(zeta) < 0:  # type: ignore[arg-type]
        raise ValueError(f"zeta must be a finite number >= 0 [m], got {zeta!r}")
    return float(zeta)  # type: ignore[arg-type]


def _lin(w: Array, X: list[Array]) -> Array:
    """w[0] X[0] + ... + w[3] X[3]."""
    return w[0] * X[0] + w[1] * X[1] + w[2] * X[2] + w[3] * X[3]


@dataclass(frozen=True)
class StepData:
    """Numbers of step k: replan weights one and two steps ahead, half-widths, activity."""

    w1: np.ndarray  # (4,) weights on (x_{k-2}, x_{k-1}, x_k, x_f) of the replan at t_k + dt
    w2: np.ndarray  # (4,) same at t_k + 2 dt
    half_velocity: float  # [m/s]
    half_acceleration: float  # [m/s^2]
    velocity_active: bool
    acceleration_active: bool


class ConstraintSet:
    """The shared constraints of ``problem`` at corridor width ``zeta`` [m].

    Args:
        problem: the transport problem.
        zeta: corridor width parameter (>= 0) [m].
        tilt: True / "quasi-static" (eq. 1), False / "none" (stay upright), "dynamic".
        free_yaw: leave the yaw free (default: the problem's option).
        acceleration_bounds: family 3 on/off (default: the problem's option).
    """

    def __init__(
        self,
        problem: Problem,
        zeta: float,
        tilt: bool | str = True,
        free_yaw: bool | None = None,
        acceleration_bounds: bool | None = None,
    ) -> None:
        self.problem = problem
        self.zeta = check_zeta(zeta)
        self.tilt = tilt_mode(tilt)
        opts = problem.options
        self.free_yaw = opts["free_yaw"] if free_yaw is None else flag(free_yaw, "free_yaw")
        self.acceleration_bounds = (
            opts["acceleration_bounds"]
            if acceleration_bounds is None
            else flag(acceleration_bounds, "acceleration_bounds")
        )
        self.joint_acceleration_limit = problem.joint_acceleration_limit  # None: family off
        self.tilt_tolerance = np.radians(opts["tilt_tolerance_deg"])
        self.yaw_tolerance = np.radians(opts["yaw_tolerance_deg"])
        self.g = G
        self.grid = problem.grid
        self.xf = problem.xf
        self.R0 = problem.R0
        # stages k = 0..N, and k = N+1: the rest after arrival (the glass is put down upright)
        self.n_stages = self.grid.N + 2
        self.steps = [self._step_data(k) for k in range(self.n_stages)]

    @classmethod
    def for_solver(
        cls,
        problem: Problem,
        zeta: float,
        tilt: bool | str = True,
        free_yaw: bool | None = None,
        acceleration_bounds: bool | None = None,
        offline: bool = False,
        solver: str | None = None,
    ) -> ConstraintSet:
        """The set a solver imposes, with its arguments checked: ``problem`` must be a
        :class:`~ocp_slosh.problem.Problem`; an ``offline`` solver has no ``tilt="dynamic"``
        (the online observer's law; offline the pendulum is a model of the NLP instead).
        ``solver``: the name of a solver that does not impose family 6, which then refuses a
        problem with a ``joint_acceleration_limit`` (NotImplementedError) rather than ignore
        it; None: the solver imposes it."""
        from .problem import Problem  # noqa: PLC0415 - the core's problem type, at run time

        if not isinstance(problem, Problem):
            raise ValueError(f"problem must be an ocp_slosh.Problem, got {type(problem).__name__}")
        if solver is not None and problem.joint_acceleration_limit is not None:
            raise NotImplementedError(
                f"{solver} does not impose options.joint_acceleration_limit (constraint family "
                "6); plan with plan_offline (HorizonNLP), or set the option to None"
            )
        if offline and tilt_mode(tilt) == "dynamic":
            raise NotImplementedError(
                "tilt='dynamic' is an online option; offline use slosh_model=True"
            )
        return cls(problem, zeta, tilt, free_yaw=free_yaw, acceleration_bounds=acceleration_bounds)

    # ---------------------------------------------------------------- per-step numbers
    def _step_data(self, k: int) -> StepData:
        grid, dt = self.grid, self.grid.dt
        w1, w2 = np.zeros(4), np.zeros(4)
        if k < grid.N:
            W = grid.weights(k)
            D = grid.remaining(k)
            w1 = W[:, 2] if dt < D - 1e-12 else np.array([0.0, 0.0, 0.0, 1.0])
            w2 = W[:, 3] if 2 * dt < D - 1e-12 else np.array([0.0, 0.0, 0.0, 1.0])
        width = self.zeta * float(scaling(k * dt, grid.t_f))
        # how far x_{k+1} and x_{k+2} move per metre of target: with the target's own state
        # (w1, w2 fit the state through the target too), or from the centre's state, where the
        # replan's position depends on its target through s(tau) alone (eq. 13)
        on1, on2 = abs(w1[3]), abs(w2[3] - 2 * w1[3])
        acceleration_active = self.acceleration_bounds and k < grid.N - 1
        if self.problem.options["corridor_state"] == "shared" and k < grid.N:
            D = grid.remaining(k)
            s1, s2 = (float(smoothstep(min(j * dt / D, 1.0))) for j in (1, 2))
            on1, on2 = s1, abs(s2 - 2 * s1)
            # two steps before the end the two-step replan ends on its target at t_N, and the
            # acceleration at t_{N-1} no longer depends on the target (s(1) - 2 s(1/2) = 0):
            # eq. 13's two bounds coincide, a zero-width band that would pin x_{N-1} to the
            # centre replan. That is an artefact of the discrete form, so the row is left out,
            # as the last step's is; the velocity rows of steps N-2 and N-1 still bound that
            # acceleration (on A at zeta = 0.3 to +-0.019 m/s^2 about their centres' difference)
            acceleration_active = acceleration_active and 2 * dt < D - 1e-12
        with np.errstate(over="ignore"):  # a huge zeta's band is unbounded, not a warning
            half_velocity = np.float64(on1) * width / dt
            half_acceleration = np.float64(on2) * width / dt**2
        return StepData(
            w1=w1,
            w2=w2,
            half_velocity=_unbounded_beyond(half_velocity),
            half_acceleration=_unbounded_beyond(half_acceleration),
            velocity_active=k < grid.N,
            acceleration_active=acceleration_active,
        )

    # ---------------------------------------------------------------- residuals
    def velocity_residual(
        self, w1: Array, history: list[Array], x_next: Array, xf: Array | None = None
    ) -> Array:
        """Step velocity minus the corridor centre [m/s]; bounds +-``half_velocity``.

        ``w1``: the step's replan weights (``steps[k].w1``), ``history`` = [x_{k-2}, x_{k-1},
        x_k] (rest-padded), ``x_next`` = x_{k+1}; ``xf``: the goal [m] (default the
        problem's)."""
        xf = self.xf if xf is None else xf
        return (x_next - _lin(w1, [*history, xf])) / self.grid.dt

    def acceleration_residual(
        self,
        w1: Array,
        w2: Array,
        history: list[Array],
        x_next: Array,
        x_next2: Array,
        xf: Array | None = None,
    ) -> Array:
        """(x_{k+2} - 2 x_{k+1} + x_k)/dt^2 minus the corridor centre [m/s^2]."""
        a = (x_next2 - 2 * x_next + history[2]) / self.grid.dt**2
        return a - self.acceleration_centre(w1, w2, history, xf)

    def velocity_centre(self, w1: Array, history: list[Array]) -> Array:
        """x_{k+1} of the replan from t_k towards x_f [m]: the velocity corridor's centre."""
        return _lin(w1, [*history, self.xf])

    def acceleration_centre(
        self, w1: Array, w2: Array, history: list[Array], xf: Array | None = None
    ) -> Array:
        """Acceleration at t_{k+1} of the replan from t_k towards x_f [m/s^2]: the centre of
        the acceleration corridor."""
        X = [*history, self.xf if xf is None else xf]
        return (_lin(w2, X) - 2 * _lin(w1, X) + history[2]) / self.grid.dt**2

    def target_axis(self, a: Array) -> Array:
        """Unit target axis for acceleration ``a`` [m/s^2]: the specific force (eq. 1) or,
        with tilt "none", the start axis. Symbolic-safe (free fall is excluded by ``fmax``)."""
        if self.tilt == "none":
            return ca.DM(self.R0[:, 2]) if not isinstance(a, np.ndarray) else self.R0[:, 2]
        n = specific_force(a, self.g)
        if isinstance(n, np.ndarray):
            return n / max(np.linalg.norm(n), 1e-9)
        return n / ca.fmax(ca.norm_2(n), 1e-9)

    def yaw_residual(self, R: Array, R0: Array | None = None) -> Array:
        """Rotation about the container axis relative to the start ``R0`` [rad] (default the
        problem's start)."""
        return twist_angle(R, self.R0 if R0 is None else R0)

    # ---------------------------------------------------------------- whole horizon
    def specific_force(self, a: Array, R0: Array | None = None) -> Array:
        """Un-normalized target direction [m/s^2] as a CasADi vector: a + g e_z
        (:func:`ocp_slosh.tilt.specific_force`), or g times the start axis when tilt is
        "none" (``R0``: the start rotation, default the problem's)."""
        if self.tilt == "none":
            start = self.R0 if R0 is None else R0
            return self.g * (start[:, 2] if isinstance(start, ca.SX) else ca.DM(start[:, 2]))
        return specific_force(a if isinstance(a, (ca.SX, ca.MX)) else ca.DM(a), self.g)

    def tilt_cone_rows(self, z: Array, n: Array) -> tuple[Array, Array]:
        """The smooth (inner) form of the tilt cone for axis ``z`` and specific force ``n``:
        rows c = (z x n)_xy / g and their half-width m = TILT_BOX sin(tol) n_z / g, to be held
        as -m <= c <= m. Both solvers use this form (the offline NLP through
        ``stage_function("smooth")``, the online QP linearized in u); it implies the exact cone
        (angle <= 0.98 tol for an axis within 90 degrees of n), which ``violations`` checks."""
        c = ca.cross(z, n)[0:2] / self.g
        margin = self.TILT_BOX * np.sin(self.tilt_tolerance) * n[2] / self.g
        return c, margin

    def rest_force(self) -> ca.DM:
        """The specific force at rest after arrival (put-down stage) [m/s^2]."""
        return self.specific_force(ca.DM.zeros(3))

    #: inner approximation of the tilt cone used by ``form="smooth"``: each horizontal
    #: component of axis x n bounded by TILT_BOX sin(tol) n_z, with n_z <= |n|, keeps the
    #: angle below 0.98 tol (the vertical component only adds a factor 1 + tilt^2/2)
    TILT_BOX = 0.69

    def stage_function(self, form: str = "exact", task_inputs: bool = False) -> ca.Function:
        """Constraints of one step as a CasADi Function.

        Inputs: X (3 x 5) = [x_{k-2}, x_{k-1}, x_k, x_{k+1}, x_{k+2}], R_k (3 x 3),
        w1 (4), w2 (4); with ``task_inputs`` also the goal x_f (3) [m] and the start rotation
        R_0 (3 x 3), which are otherwise the problem's constants (one compiled Function then
        serves every task of a robot, grid and tolerances). Outputs: velocity residual (3)
        [m/s], acceleration residual (3) [m/s^2], then the tilt row(s) and the yaw [rad].

        ``form="exact"``: one tilt row, 1 - cos(angle between axis and target). ``"smooth"``:
        four rows, c_i -/+ TILT_BOX sin(tol) n_z for the horizontal components c_i of
        axis x n, n = a + g e_z, divided by g: bilinear in the container's axis and positions
        (far better conditioned for Newton-type solvers than the normalized form, whose
        curvature in positions scales with 1/dt^4), an inner approximation of the same cone.
        """
        if form not in ("exact", "smooth"):
            raise ValueError(f"form must be 'exact' or 'smooth', got {form!r}")
        X = ca.SX.sym("X", 3, 5)
        R = ca.SX.sym("R", 3, 3)
        w1 = ca.SX.sym("w1", 4)
        w2 = ca.SX.sym("w2", 4)
        xs = [X[:, i] for i in range(5)]
        dt = self.grid.dt
        xf, R0 = (ca.SX.sym("xf", 3), ca.SX.sym("R0", 3, 3)) if task_inputs else (None, None)
        g_vel = self.velocity_residual(w1, xs[:3], xs[3], xf)
        g_acc = self.acceleration_residual(w1, w2, xs[:3], xs[3], xs[4], xf)
        a = (xs[3] - 2 * xs[2] + xs[1]) / dt**2
        if form == "exact":
            g_tilt = 1 - ca.dot(R[:, 2], self.target_axis(a))
        else:
            c, margin = self.tilt_cone_rows(R[:, 2], self.specific_force(a, R0))
            g_tilt = ca.vertcat(c - margin, c + margin)
        g_yaw = self.yaw_residual(R, R0)
        inputs, names = [X, R, w1, w2], ["X", "R", "w1", "w2"]
        if task_inputs:
            inputs, names = [*inputs, xf, R0], [*names, "xf", "R0"]
        return ca.Function(
            f"stage_{form}", inputs, [ca.vertcat(g_vel, g_acc, g_tilt, g_yaw)], names, ["g"]
        )

    @cached_property
    def stage(self) -> ca.Function:
        """The exact stage Function (see :meth:`stage_function`)."""
        return self.stage_function("exact")

    @cached_property
    def stage_parameters(self) -> tuple[np.ndarray, np.ndarray]:
        """(w1, w2) of every stage, shape (4, N+2) each."""
        return (np.array([s.w1 for s in self.steps]).T, np.array([s.w2 for s in self.steps]).T)

    def bounds_for(self, form: str = "exact") -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds (rows, N+2) of :meth:`stage_function` over the horizon."""
        n = self.n_stages
        n_tilt = 1 if form == "exact" else 4
        rows = 6 + n_tilt + 1
        lo, hi = np.full((rows, n), -np.inf), np.full((rows, n), np.inf)
        for k, s in enumerate(self.steps):
            if s.velocity_active:
                lo[0:3, k], hi[0:3, k] = -s.half_velocity, s.half_velocity
            if s.acceleration_active:
                lo[3:6, k], hi[3:6, k] = -s.half_acceleration, s.half_acceleration
            if form == "exact":
                hi[6, k] = 1 - np.cos(self.tilt_tolerance)
            else:  # c - margin <= 0 <= c + margin
                hi[6:8, k], lo[8:10, k] = 0.0, 0.0
            if not self.free_yaw:
                lo[-1, k], hi[-1, k] = -self.yaw_tolerance, self.yaw_tolerance
        return lo, hi

    @cached_property
    def stage_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds (8, N+2) of the exact stage outputs over the horizon."""
        return self.bounds_for("exact")

    @staticmethod
    def stage_windows(x: Array, n: int) -> Array:
        """Stack the 5-sample windows [x_{k-2} .. x_{k+2}] of padded positions (3, n+4) for
        k = 0..n-1 side by side: (3, 5 n). Works for numpy and CasADi."""
        cols = []
        for k in range(n):
            cols.append(x[:, k : k + 5])
        return ca.horzcat(*cols) if not isinstance(x, np.ndarray) else np.hstack(cols)

    def evaluate_stages(self, x: np.ndarray, R: np.ndarray) -> np.ndarray:
        """Stage outputs (8, N+2) of a numeric trajectory: x (N+1, 3), R (N+1, 3, 3).

        Stage N+1 is the rest after arrival: positions and rotation stay at x_N, R_N."""
        n = self.n_stages
        xp = np.vstack([padded_history(x), x[-1:], x[-1:]]).T  # x_{-2} .. x_{N+3}
        windows = self.stage_windows(xp, n)
        Rs = np.hstack([*R, R[-1]])
        w1, w2 = self.stage_parameters
        return np.asarray(self.stage.map(n)(windows, Rs, w1, w2))

    def violations(
        self, q: np.ndarray, u: np.ndarray, x: np.ndarray, R: np.ndarray
    ) -> dict[str, float]:
        """Worst violation of each family: its excess over the bound (0 when satisfied).

        Units: joint position rad, joint velocity rad/s, velocity corridor m/s, acceleration
        corridor m/s^2, tilt deg (angle between the axis and the target beyond the tilt
        tolerance, t_0..t_N), put-down deg (the same at rest after arrival), yaw deg (beyond
        the yaw tolerance), joint acceleration rad/s^2. Never NaN: a non-finite trajectory is
        an error."""
        for name, arr in (("q", q), ("u", u), ("x", x), ("R", R)):
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"trajectory {name} has non-finite entries")
        robot = self.problem.robot
        out = {
            "joint_position": float(max(0.0, np.max(robot.lower - q), np.max(q - robot.upper))),
            "joint_velocity": float(max(0.0, np.max(np.abs(u) - robot.velocity_limit)))
            if len(u)
            else 0.0,
        }
        g = self.evaluate_stages(x, R)
        lo, hi = self.stage_bounds
        excess = np.maximum(lo - g, 0.0) + np.maximum(g - hi, 0.0)
        excess = np.where(np.isfinite(excess), excess, 0.0)
        out["velocity_corridor"] = float(excess[0:3].max())
        out["acceleration_corridor"] = float(excess[3:6].max())
        angle = np.degrees(np.arccos(np.clip(1 - g[6], -1.0, 1.0)))
        excess_deg = np.maximum(angle - np.degrees(self.tilt_tolerance), 0.0)
        out["tilt"] = float(excess_deg[:-1].max())
        out["put_down"] = float(excess_deg[-1])
        out["yaw"] = float(np.degrees(excess[7].max()))
        limit = self.joint_acceleration_limit
        out["joint_acceleration"] = (
            0.0
            if limit is None
            else float(max(0.0, np.max(np.abs(joint_accelerations(u, self.grid.dt)) - limit)))
        )
        return out


#: the options a trajectory was solved with, as recorded in ``traj.info``, that decide which
#: constraint set judges it
SOLVED_WITH = ("zeta", "tilt", "free_yaw", "acceleration_bounds")


def solved_with(info: dict[str, Any], problem: Problem, **given: Any) -> dict[str, Any]:
    """The set's options for a trajectory: those ``given`` (not None), else those recorded in
    its ``info``, else the defaults (zeta 0, quasi-static tilt, the problem's options)."""
    opts = {
        "zeta": 0.0,
        "tilt": "quasi-static",
        "free_yaw": problem.options["free_yaw"],
        "acceleration_bounds": problem.options["acceleration_bounds"],
    }
    for key in SOLVED_WITH:
        value = given.get(key)
        if value is None:
            value = info.get(key)
        if value is not None:
            opts[key] = value
    opts["zeta"] = check_zeta(opts["zeta"])
    opts["tilt"] = tilt_mode(opts["tilt"])
    return opts


def constraint_violations(
    traj: Any,
    problem: Problem,
    zeta: float | None = None,
    tilt: bool | str | None = None,
    free_yaw: bool | None = None,
    acceleration_bounds: bool | None = None,
) -> dict[str, float]:
    """Worst violation per constraint family of ``traj`` (see :meth:`ConstraintSet.violations`).

    Every option defaults to the one the trajectory was solved with (``traj.info``). With
    ``tilt="dynamic"`` the tilt family here is the quasi-static one; :func:`ocp_slosh.evaluate`
    replaces it by the dynamic law's own (the liquid's surface angle to the container)."""
    opts = solved_with(
        getattr(traj, "info", {}) or {},
        problem,
        zeta=zeta,
        tilt=tilt,
        free_yaw=free_yaw,
        acceleration_bounds=acceleration_bounds,
    )
    cs = ConstraintSet(
        problem,
        opts["zeta"],
        tilt="quasi-static" if opts["tilt"] == "dynamic" else opts["tilt"],
        free_yaw=opts["free_yaw"],
        acceleration_bounds=opts["acceleration_bounds"],
    )
    return cs.violations(traj.q, traj.u, traj.x, traj.R)
