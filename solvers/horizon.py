"""Offline whole-horizon planner: the horizon NLP solved by Ipopt (via CasADi).

What the NLP is (decision variables, the shared constraint rows, the shared objective) is in
:mod:`ocp_slosh.solvers.horizon_transcription`, its exact Hessian in
:mod:`ocp_slosh.solvers.horizon_hessian`, the warm starts in
:mod:`ocp_slosh.solvers.horizon_start`. Here: the options, the Ipopt call (built once per
planner and reused for every solve) and the planned trajectory with its info.

The run's status is the verdict of :mod:`ocp_slosh.contract` on the exact set; Ipopt's own
status is kept in ``info["solver_status"]``.
"""

from __future__ import annotations

import inspect
import time
from typing import Any

import casadi as ca
import numpy as np

from ocp_slosh.constraints import ConstraintSet, tilt_mode
from ocp_slosh.contract import Verdict, warn_unless_success
from ocp_slosh.metrics import verdict
from ocp_slosh.objective import shared_objective
from ocp_slosh.options import check_options, options_named_on_build_error
from ocp_slosh.problem import Problem
from ocp_slosh.trajectory import Trajectory
from ocp_slosh.validation import flag, one_of, positive, whole

from . import horizon_start
from .heap import solved_in_kept_heap
from .horizon_hessian import hessian_of_lagrangian
from .horizon_start import WARM_STARTS
from .horizon_transcription import HorizonTranscription

#: nlpsol options that are CasADi's own, not Ipopt's (other keys get the "ipopt." prefix)
_CASADI_NLPSOL_KEYS = {
    "print_time",
    "error_on_fail",
    "expand",
    "hess_lag",
    "jac_g",
    "grad_f",
    "record_time",
    "verbose",
    "jit",
    "jit_options",
    "compiler",
}


class SolverError(RuntimeError):
    """The NLP solver did not succeed; ``status`` is its return status, ``info`` the details."""

    def __init__(self, message: str, status: str, info: dict[str, Any]) -> None:
        super().__init__(message)
        self.status = status
        self.info = info


class HorizonNLP:
    """Whole-horizon planner.

    Args:
        problem: the transport problem.
        zeta: corridor width parameter [m] (>= 0).
        tilt: True/"quasi-static" (eq. 1) or False/"none" (stay upright).
        manipulability: include the manipulability term of the shared objective (False: the
            paper's reference, only the regularization of u).
        free_yaw, acceleration_bounds: as for :class:`~ocp_slosh.constraints.ConstraintSet`.
        hessian: ``"exact"`` (default) or ``"limited-memory"`` (L-BFGS).
        max_iter: Ipopt iteration limit; max_wall_time: wall-time limit [s].
        print_level: Ipopt print level (0 silent .. 12).
        tol: Ipopt tolerance (also used, divided by 100, as the constraint tolerance).
        on_failure: ``"raise"`` (SolverError with Ipopt's status) or ``"return"`` (the
            trajectory with ``info["status"]``).
        ipopt_options: extra Ipopt options.
        slosh_model: add the equivalent pendulum of the liquid (states at every sample,
            discretized exactly as :func:`~ocp_slosh.liquid.simulate_slosh`) with a bound on
            the surface angle relative to the container during the motion and on the
            liquid's residual energy at arrival (as an equivalent amplitude) together with
            the glass's final tilt, which bound the surface angle relative to the glass
            after arrival (``horizon_transcription.slosh_bounds``).
        slosh_bound_deg: surface angle bound during the motion [deg], at the control
            samples: between them the angle may exceed it a little (A zeta = 0.3: 0.318 deg
            in ``evaluate``'s ``max_slosh_deg`` for 0.3); a planning row, not a judged family.
        residual_bound_deg: bound on the surface angle relative to the glass after arrival
            [deg] (the liquid's amplitude plus the glass's final tilt from upright).
        slosh_hessian: ``"exact"`` (default) or ``"gauss-newton"`` (leaves out the curvature
            of the pendulum's interval map: 3x cheaper iterations, slower convergence).
        frequency_uncertainty: relative half-width u of the band of first-mode frequencies
            the plan must tolerate (with ``slosh_model``): three pendulums at (1 - u, 1, 1 + u)
            times the nominal frequency, each with the slosh bounds; 0: the nominal only.
        compiled: generate C code for the exact Hessian and compile it (when a C compiler is
            present; the CasADi VM otherwise). The first build compiles for several
            seconds, later builds load it from the cache.
    """

    def __init__(
        self,
        problem: Problem,
        zeta: float = 0.0,
        tilt: bool | str = True,
        manipulability: bool = True,
        free_yaw: bool | None = None,
        acceleration_bounds: bool | None = None,
        hessian: str = "exact",
        max_iter: int = 500,
        max_wall_time: float = 120.0,
        print_level: int = 0,
        tol: float = 1e-8,
        on_failure: str = "raise",
        ipopt_options: dict[str, Any] | None = None,
        slosh_model: bool = False,
        slosh_bound_deg: float = 0.3,
        residual_bound_deg: float = 0.15,
        slosh_hessian: str = "exact",
        compiled: bool = False,
        frequency_uncertainty: float = 0.0,
    ) -> None:
        max_wall_time, tol = _checked_solver_arguments(
            hessian, on_failure, max_iter, max_wall_time, tol, print_level, ipopt_options
        )
        self.constraints = ConstraintSet.for_solver(
            problem, zeta, tilt, free_yaw, acceleration_bounds, offline=True
        )
        self.problem, self.zeta, self.tilt = problem, self.constraints.zeta, self.constraints.tilt
        self.manipulability = flag(manipulability, "manipulability")
        self.free_yaw = self.constraints.free_yaw
        self.hessian = hessian
        self.slosh_model = flag(slosh_model, "slosh_model")
        self.compiled = flag(compiled, "compiled")
        self.hessian_compiled = False
        if slosh_hessian not in ("exact", "gauss-newton"):
            raise ValueError(
                f"slosh_hessian must be 'exact' or 'gauss-newton', got {slosh_hessian!r}"
            )
        self.slosh_hessian = slosh_hessian
        self.slosh_bound_deg = positive(slosh_bound_deg, "slosh_bound_deg")
        self.residual_bound_deg = positive(residual_bound_deg, "residual_bound_deg")
        self.frequency_uncertainty = checked_uncertainty(frequency_uncertainty, self.slosh_model)
        u = self.frequency_uncertainty
        self.frequency_scales = (1.0,) if u == 0 else (1.0 - u, 1.0, 1.0 + u)
        self.on_failure = on_failure
        self.method, self.backend, self.solver = "horizon_nlp", "horizon", "ipopt"
        self._options = _ipopt_options(hessian, max_iter, max_wall_time, print_level, tol)
        self._options.update(_prefixed(ipopt_options))
        with options_named_on_build_error("horizon NLP", "ipopt_options", ipopt_options):
            self._build()

    # ------------------------------------------------------------------ build once
    def _build(self) -> None:
        """The transcription, its exact Hessian (unless limited-memory) and the Ipopt solver."""
        slosh_bounds = (self.slosh_bound_deg, self.residual_bound_deg)
        tr = HorizonTranscription(
            self.problem,
            self.constraints,
            manipulability=self.manipulability,
            slosh_bounds_deg=slosh_bounds if self.slosh_model else None,
            frequency_scales=self.frequency_scales,
        )
        options = dict(self._options)
        if self.hessian == "exact":
            hess = hessian_of_lagrangian(tr, self.slosh_hessian)
            if self.compiled:  # C code for the Hessian (56 % of a solve on the VM)
                from .codegen import compile_function  # noqa: PLC0415 - optional path

                hess = compile_function(hess, "horizon_hess_lag") or hess
            self.hessian_compiled = hess.class_name() == "External"
            options["hess_lag"] = hess
        self.transcription = tr
        nlp = {"x": tr.x, "f": -tr.objective, "g": tr.g}
        self._solver = ca.nlpsol("horizon_nlp", "ipopt", nlp, options)
        self.n_variables, self.n_constraints = int(tr.x.numel()), int(tr.g.numel())

    # ------------------------------------------------------------------ solve
    def initial_guess(self, warm_start: Trajectory | str | None) -> tuple[np.ndarray, str, Any]:
        """Joint positions (N+1, n) to start from, a label and the online trajectory if any."""
        return horizon_start.initial_guess(self, warm_start)

    def quasi_static_planner(self) -> HorizonNLP:
        """The same planner without the liquid model (the slosh-aware plan's default start)."""
        return HorizonNLP(
            self.problem,
            self.zeta,
            tilt=self.tilt,
            manipulability=self.manipulability,
            free_yaw=self.free_yaw,
            acceleration_bounds=self.constraints.acceleration_bounds,
            on_failure="raise",
        )

    def pendulum_states(self, q: np.ndarray) -> np.ndarray:
        """Pendulum states (N+2, 6) at t_0..t_{N+1} along joint positions ``q`` (N+1, n),
        with the discretization of the NLP (and of simulate_slosh)."""
        return horizon_start.pendulum_states(self.problem, q)

    @solved_in_kept_heap
    def solve(self, warm_start: Trajectory | str | None = None, warn: bool = True) -> Trajectory:
        """Solve the NLP from ``warm_start``: None / "online" (run the receding QP first, the
        default), "reference" (the paper's reference rollout: a cold start), "coarse" (this
        NLP planned on a coarse grid of at most ``COARSE_STEPS`` (60) steps, itself started
        online (with the liquid model: the quasi-static plan), resampled by a rest-to-rest
        spline and moved onto the corridor centre with the target tilt
        (:mod:`.corridor_start`); its time is counted in ``solve_time``, its report is in
        ``info["coarse"]``), or a Trajectory.
        With ``slosh_model``, None starts from the quasi-static offline plan (itself started
        from the online rollout). It runs inside :func:`~.heap.kept_heap`
        (``info["kept_heap"]``). ``info["start_time"]`` [s] is the time taken to make the
        start: the rollout, the quasi-static plan, the coarse plan (without its planner's
        one-time build), about 0 for a Trajectory. Only the coarse start's is counted in
        ``solve_time``. ``info["wall_time"]`` [s] is the whole call.
        """
        entered = time.perf_counter()
        prob, tr = self.problem, self.transcription
        q_init, label, start_traj = self.initial_guess(warm_start)
        start_time = time.perf_counter() - entered
        q_init = np.vstack([prob.q0, np.clip(q_init[1:], prob.robot.lower, prob.robot.upper)])
        x0 = [q_init[1:].ravel()]
        for scale in self.frequency_scales if self.slosh_model else ():
            x0.append(horizon_start.pendulum_states(prob, q_init, scale).ravel())  # vec(S)
        tic = time.perf_counter()
        sol = self._solver(x0=np.concatenate(x0), lbx=tr.lbx, ubx=tr.ubx, lbg=tr.lbg, ubg=tr.ubg)
        elapsed = time.perf_counter() - tic
        x_opt, stats = np.asarray(sol["x"]).ravel(), self._solver.stats()
        traj = finished_plan(
            self, stats, x_opt, q_init, label, start_traj, elapsed, warn, start_time=start_time
        )
        traj.info["wall_time"] = time.perf_counter() - entered
        return traj


def solve_info(
    planner: Any,
    stats: dict[str, Any],
    traj: Trajectory,
    q_init: np.ndarray,
    label: str,
    elapsed: float,
    solver: str | None = None,
) -> dict[str, Any]:
    """The plan's settings, the solver's statistics and the objective at the start and the
    end (``solver``: the one that planned, default the planner's)."""
    prob = planner.problem
    return {
        "method": planner.method,
        "backend": planner.backend,
        "solver": solver or planner.solver,
        "zeta": planner.zeta,
        "tilt": planner.tilt,
        "manipulability": planner.manipulability,
        "free_yaw": planner.free_yaw,
        "acceleration_bounds": planner.constraints.acceleration_bounds,
        "joint_acceleration_limit": prob.options["joint_acceleration_limit"],
        "hessian": planner.hessian,
        "solver_status": str(stats.get("return_status", "unknown")),
        "solver_success": bool(stats.get("success", False)),
        "iterations": int(stats.get("iter_count", -1)),
        "solve_time": elapsed,
        "objective": shared_objective(prob, traj.q, traj.u),
        "warm_start": label,
        "start_objective": shared_objective(prob, q_init, np.diff(q_init, axis=0) / prob.dt),
        "arrival_error": float(np.linalg.norm(traj.x[-1] - prob.xf)),
        "n_variables": planner.n_variables,
        "n_constraints": planner.n_constraints,
    }


#: solver names in messages
_SOLVER_NAMES = {"ipopt": "Ipopt", "condensed": "the condensed interior point", "fatrop": "fatrop"}


def finished_plan(
    planner: Any,
    stats: dict[str, Any],
    x_opt: np.ndarray,
    q_init: np.ndarray,
    label: str,
    start_traj: Trajectory | None,
    elapsed: float,
    warn: bool,
    solver: str | None = None,
    start_time: float = 0.0,
) -> Trajectory:
    """The planned trajectory from the solver's statistics and x = (vec(Q), the pendulums'
    vec(S)), with its info and the contract's verdict; SolverError if the solver failed and
    the planner's ``on_failure`` is "raise". ``start_time`` [s]: the time taken to make the
    start (``info["start_time"]``; for the coarse start the coarse plan's own)."""
    prob = planner.problem
    n_q = prob.N * prob.robot.nq
    q = np.vstack([prob.q0, x_opt[:n_q].reshape(prob.N, prob.robot.nq)])
    traj = Trajectory.from_joints(prob.robot, prob.grid.t, q)
    fine_time = elapsed
    if label == "coarse":  # the coarse plan that started this solve is part of its time
        # (its planner's one-time build is not, as a planner's own build is not)
        start_time = start_traj.info["start_time"]
        elapsed += start_time
    traj.info = info = solve_info(planner, stats, traj, q_init, label, elapsed, solver)
    info["start_time"] = start_time
    if planner.slosh_model:
        nominal = n_q + 6 * (prob.N + 2) * planner.frequency_scales.index(1.0)
        info["slosh_model"] = True
        info["frequency_uncertainty"] = planner.frequency_uncertainty
        info["pendulum_states"] = x_opt[nominal : nominal + 6 * (prob.N + 2)].reshape(prob.N + 2, 6)
    if label == "coarse":
        info["coarse"] = {**horizon_start.coarse_report(start_traj), "fine_solve_time": fine_time}
    else:
        info.update(horizon_start.start_report(start_traj))
    if np.all(np.isfinite(q)):
        judged = verdict(traj, prob)
    else:  # never seen; the verdict cannot measure a non-finite plan
        judged = Verdict("solver_failed", "the solver returned a non-finite plan", None, 0.0)
    info.update(judged.as_info(), goal=prob.xf.tolist())  # Trajectory.check_matches reads it
    name = type(planner).__name__
    if not info["solver_success"] and planner.on_failure == "raise":
        raise SolverError(
            f"{_SOLVER_NAMES.get(info['solver'], info['solver'])} did not solve the horizon NLP "
            f"({prob.name}, zeta={planner.zeta}, {name}): "
            f"status {info['solver_status']!r} after {info['iterations']} iterations, "
            f"{elapsed:.1f} s; {info['status_message']}",
            info["solver_status"],
            info,
        )
    if warn:
        warn_unless_success(judged, name)
    return traj


def _checked_solver_arguments(
    hessian: str,
    on_failure: str,
    max_iter: Any,
    max_wall_time: Any,
    tol: Any,
    print_level: Any,
    ipopt_options: Any,
) -> tuple[float, float]:
    """ValueError for a bad solver argument (the problem is checked by the constraint set);
    ``max_wall_time`` and ``tol`` as positive floats."""
    if hessian not in ("exact", "limited-memory"):
        raise ValueError(f"hessian must be 'exact' or 'limited-memory', got {hessian!r}")
    if on_failure not in ("raise", "return"):
        raise ValueError(f"on_failure must be 'raise' or 'return', got {on_failure!r}")
    whole(max_iter, "max_iter", what="a whole number")
    max_wall_time = positive(max_wall_time, "max_wall_time")
    tol = positive(tol, "tol")
    if not isinstance(print_level, (int, np.integer)) or not 0 <= print_level <= 12:
        raise ValueError(f"print_level must be a whole number in 0..12, got {print_level!r}")
    if ipopt_options is not None and not isinstance(ipopt_options, dict):
        raise ValueError(f"ipopt_options must be a dict of Ipopt options, got {ipopt_options!r}")
    return max_wall_time, tol


def _ipopt_options(
    hessian: str, max_iter: int, max_wall_time: float, print_level: int, tol: float
) -> dict[str, Any]:
    """nlpsol's options for Ipopt from the planner's arguments (before the user's own)."""
    return {
        "ipopt.print_level": int(print_level),
        "print_time": False,
        "ipopt.sb": "yes",
        "ipopt.max_iter": int(max_iter),
        "ipopt.max_wall_time": float(max_wall_time),
        "ipopt.tol": float(tol),
        "ipopt.constr_viol_tol": float(tol) / 100,
        "ipopt.hessian_approximation": hessian,
        "error_on_fail": False,
        # the adaptive barrier with the probing oracle: from a nearly feasible warm start
        # the default oracle drops mu at once and crawls (86 vs 24 iterations on A)
        **(
            {"ipopt.mu_strategy": "adaptive", "ipopt.mu_oracle": "probing"}
            if hessian == "exact"
            else {}
        ),
    }


def _prefixed(ipopt_options: dict[str, Any] | None) -> dict[str, Any]:
    """The user's Ipopt options as nlpsol options: "ipopt." before every key that is not
    CasADi's own."""
    return {
        (k if k.startswith("ipopt.") or k in _CASADI_NLPSOL_KEYS else f"ipopt.{k}"): v
        for k, v in (ipopt_options or {}).items()
    }


def checked_uncertainty(value: object, slosh_model: bool) -> float:
    u = positive(value, "frequency_uncertainty", allow_zero=True)
    if u >= 0.5:
        raise ValueError(f"frequency_uncertainty must lie in [0, 0.5), got {value!r}")
    if u > 0 and not slosh_model:
        raise ValueError("frequency_uncertainty needs slosh_model=True (it widens the liquid)")
    return u


#: plan_offline's backends: "auto" picks StagewiseNLP where it solves the same NLP
BACKENDS = ("auto", "horizon", "stagewise")
#: HorizonNLP options that StagewiseNLP does not have (with the values it would need)
_HORIZON_ONLY = {"manipulability": True, "hessian": "exact", "slosh_hessian": "exact"}


def plan_offline(
    problem: Problem,
    zeta: float = 0.0,
    warm_start: Trajectory | str | None = None,
    backend: str = "auto",
    **options: Any,
) -> Trajectory:
    """Plan the whole motion with the horizon NLP (see :class:`HorizonNLP` for options).

    ``zeta``: the corridor width parameter [m] (>= 0; 0: the minimum-jerk path itself).
    ``warm_start``: None (the planner's own start: the online rollout up to 300 steps and the
    coarse start beyond, or with ``slosh_model`` the quasi-static plan; HorizonNLP itself
    starts online at every N), "online", "reference", "coarse" or a Trajectory of
    ``problem`` (:meth:`HorizonNLP.solve`, :meth:`StagewiseNLP.solve`). The plan's positions
    are in the world frame (z up), its joints in rad and rad/s (:class:`~ocp_slosh.Trajectory`).
    ``backend``: ``"horizon"`` (:class:`HorizonNLP`, the reference), ``"stagewise"``
    (:class:`~ocp_slosh.solvers.StagewiseNLP`: the same NLP with compiled per-step
    derivatives, solved by its condensed interior point with Ipopt as recorded fallback, or
    by Ipopt where the condensed solver does not apply (zeta = 0, the liquid model, Ipopt
    options); the same plan 4-8x faster at N = 200; the first use of a robot, dt and
    tolerances compiles for ~30 s, with the liquid model ~45 s more, later ones load the
    cache) or ``"auto"``
    (the default): stagewise for the NLP with the shared objective and exact Hessians
    (quasi-static or with the liquid model), horizon otherwise (``manipulability=False``,
    ``hessian="limited-memory"``, ``slosh_hessian="gauss-newton"``, ``compiled``).
    ``info["backend"]`` says which one planned.

    Joint torques are judged, not imposed. The paper's set bounds no joint acceleration, so a
    plan may start or stop a joint within one step, at a torque that grows as 1 / dt: on
    A and B the plans on 400 steps or more are ``torque_violated`` (README, "Torques and the
    grid"). ``problem.with_options(joint_acceleration_limit=...)`` [rad/s^2] imposes family 6,
    with which they succeed on every grid."""
    check_plan_options({**options, "backend": backend, "warm_start": warm_start})
    if not isinstance(problem, Problem):
        raise ValueError(f"problem must be an ocp_slosh.Problem, got {type(problem).__name__}")
    unsupported = _horizon_only(options)
    if backend == "auto":
        backend = "horizon" if unsupported else "stagewise"
    if backend == "horizon":
        return HorizonNLP(problem, zeta, **options).solve(warm_start)
    from .stagewise import StagewiseNLP  # noqa: PLC0415 - sibling backend

    if unsupported:
        raise ValueError(f"backend='stagewise' does not take {unsupported}; use 'horizon'")
    options = dict(options)
    for key in _HORIZON_ONLY:
        options.pop(key, None)
    ipopt = options.pop("ipopt_options", None) or {}
    options["solver_options"] = {k.removeprefix("ipopt."): v for k, v in ipopt.items()}
    options.setdefault("on_failure", "raise")
    with options_named_on_build_error("stage-wise NLP", "ipopt_options", ipopt):
        planner = StagewiseNLP(problem, zeta, **options)
    return planner.solve(warm_start)


def check_plan_options(options: dict[str, Any]) -> None:
    """The checks of a :func:`plan_offline` call's keyword ``options`` that need no problem,
    made before anything builds (and by a sweep before its first task): a ValueError names
    an option it does not take (its own ``warm_start`` and ``backend``, and those of
    :class:`HorizonNLP`, are expected), a bad ``backend``, a ``warm_start`` that is not a
    start's name or a Trajectory, the solver's arguments (``hessian``, ``on_failure``,
    ``max_iter``, ``max_wall_time``, ``tol``, ``print_level``, ``ipopt_options``) and the
    offline set's ``tilt`` (NotImplementedError for the online "dynamic")."""
    own = [name for name, p in inspect.signature(plan_offline).parameters.items()
           if p.kind is p.POSITIONAL_OR_KEYWORD and name not in ("problem", "zeta")]  # fmt: skip
    check_options(HorizonNLP, options, "plan_offline", own)
    one_of("backend", options.get("backend", "auto"), BACKENDS)
    start = options.get("warm_start")
    if not (
        start is None
        or isinstance(start, Trajectory)
        or (isinstance(start, str) and start in WARM_STARTS)
    ):
        raise ValueError(f"{horizon_start.WARM_START_EXPECTED}, got {start!r}")
    _checked_solver_arguments(
        options.get("hessian", "exact"),
        options.get("on_failure", "raise"),
        options.get("max_iter", 500),
        options.get("max_wall_time", 120.0),
        options.get("tol", 1e-8),
        options.get("print_level", 0),
        options.get("ipopt_options"),
    )
    if tilt_mode(options.get("tilt", True)) == "dynamic":
        raise NotImplementedError(
            "tilt='dynamic' is an online option; offline use slosh_model=True"
        )


def _horizon_only(options: dict[str, Any]) -> dict[str, Any]:
    """The plan_offline options only HorizonNLP solves (empty: StagewiseNLP solves the same
    NLP): values of ``_HORIZON_ONLY`` other than StagewiseNLP's, ``compiled`` (HorizonNLP's
    own compiled Hessian), CasADi nlpsol keys in ``ipopt_options`` (options of its own NLP)."""
    out = {k: options[k] for k, v in _HORIZON_ONLY.items() if options.get(k, v) != v}
    if "compiled" in options:
        out["compiled"] = options["compiled"]
    casadi_keys = [k for k in options.get("ipopt_options") or {} if k in _CASADI_NLPSOL_KEYS]
    if casadi_keys:
        out["ipopt_options"] = casadi_keys
    return out
