"""Where the horizon NLP starts: the warm start's joint positions, the pendulum states along
them, and what the start's own run reports (its objective, the online step times)."""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from ocp_slosh.discretization import rest_to_rest_spline
from ocp_slosh.liquid import interval_step_function, rotation_rate
from ocp_slosh.problem import Problem
from ocp_slosh.trajectory import Trajectory

from .corridor_start import corridor_start
from .horizon_transcription import pendulum_params, rest_state

if TYPE_CHECKING:
    from .horizon import HorizonNLP

#: warm_start="coarse": the coarse grid has at most this many steps (planners take their
#: ``coarse_steps`` if they have one). Session 12 (before the corridor projection) chose 125
#: at N = 1000 (A, B, generated tasks 0-3: 223 fine iterations in all from 100 or 125 coarse
#: steps, 244 from 60, 260 from 200). With the projection the grid's size hardly matters, and
#: 60 steps cost less (session 14, benchmarks/results/coarse_steps_60_n*.md, 125 -> 60): the
#: coarse plan 0.25-0.31 s -> 0.17-0.19 s at N = 1000; the fine iterations on the six tasks
#: 92 -> 93 at N = 400 (coarse grid 100 -> 58; each task 0.03-0.21 s faster), 109 -> 106 at
#: N = 1000 (session 13), and 196 -> 214 at N = 2000 without the corrector step
COARSE_STEPS = 60
#: warm_start="coarse": the resampled coarse plan is moved onto the fine grid's corridor
#: centre with the target tilt (:mod:`.corridor_start`). Measured at N = 1000 (session 13,
#: benchmarks/results/corridor_start_n1000.md): fewer fine iterations on A, B and generated
#: tasks 0-3, to the same objectives. False: the resampled plan as it is (for measurements)
CORRIDOR_PROJECTION = True


#: the named starts of the offline planners (besides None, their default, and a Trajectory)
WARM_STARTS = ("online", "reference", "coarse")
WARM_START_EXPECTED = (
    f"warm_start must be None, {', '.join(map(repr, WARM_STARTS))} or a Trajectory"
)


def initial_guess(
    nlp: HorizonNLP, warm_start: Trajectory | str | None
) -> tuple[np.ndarray, str, Any]:
    """Joint positions (N+1, n) to start ``nlp`` from, a label and the start's trajectory if
    any (see :meth:`HorizonNLP.solve` for ``warm_start``)."""
    from .receding import RecedingQP  # noqa: PLC0415 - sibling solver

    if nlp.slosh_model and warm_start is None:
        # refine the quasi-static plan: from the online rollout Ipopt struggles to find
        # the slosh-free region, from the quasi-static optimum it gets there directly
        plain = nlp.quasi_static_planner().solve(None)
        return plain.q, "quasi-static offline", plain
    same_set = {
        "tilt": nlp.tilt,
        "free_yaw": nlp.free_yaw,
        "acceleration_bounds": nlp.constraints.acceleration_bounds,
    }
    # the greedy step imposes no joint-acceleration limit: its rollout is only a start
    greedy_problem = nlp.problem.with_options(joint_acceleration_limit=None)
    if warm_start is None or warm_start == "online":
        online = RecedingQP(
            greedy_problem, nlp.zeta, manipulability=nlp.manipulability, **same_set
        ).run(warn=False)
        return online.q, "online", online
    if isinstance(warm_start, str):
        if warm_start == "coarse":
            return coarse_start(nlp)
        if warm_start != "reference":
            raise ValueError(f"{WARM_START_EXPECTED}, got {warm_start!r}")
        ref = RecedingQP(greedy_problem, 0.0, manipulability=False, **same_set).run(warn=False)
        return ref.q, "reference", None
    if isinstance(warm_start, Trajectory):
        shape = (nlp.problem.N + 1, nlp.problem.robot.nq)
        if warm_start.q.shape != shape:
            raise ValueError(f"warm_start.q must have shape {shape}, got {warm_start.q.shape}")
        warm_start.check_finite("warm_start")  # (its u is not used, but a NaN u is a broken file)
        try:  # a start of another problem ended in Ipopt's 'Infeasible_Problem_Detected'
            warm_start.check_matches(nlp.problem)
        except ValueError as err:
            raise ValueError(f"warm_start: {err}") from None
        return warm_start.q, "trajectory", warm_start
    raise ValueError(f"{WARM_START_EXPECTED}, got {type(warm_start).__name__}")


def coarse_steps(N: int, most: int = COARSE_STEPS) -> int:
    """The coarse grid's step count for a horizon of N steps: N / k for the smallest whole k
    that brings it to at most ``most`` (rounded up): with 60, 1000 -> 59, 400 -> 58,
    300 -> 60."""
    return math.ceil(N / math.ceil(N / most))


def coarse_planner(nlp: Any) -> Any:
    """The quasi-static StagewiseNLP on the coarse grid of ``nlp``'s problem, with its
    constraint set's options (built once per planner; compiled Functions come from the cache)."""
    from .stagewise import StagewiseNLP  # noqa: PLC0415 - sibling solver

    planner = getattr(nlp, "_coarse_planner", None)
    if planner is None:
        if not nlp.manipulability:
            raise ValueError(
                "warm_start='coarse' plans the coarse grid with StagewiseNLP, which has the "
                "shared objective only; manipulability=False has no coarse start"
            )
        prob = nlp.problem
        most = getattr(nlp, "coarse_steps", COARSE_STEPS)
        N_c = coarse_steps(prob.N, most)
        if N_c >= prob.N:
            raise ValueError(
                f"warm_start='coarse' needs a horizon longer than the coarse grid: N = {prob.N} "
                f"steps, coarse_steps = {most}"
            )
        planner = StagewiseNLP(
            prob.with_steps(N_c),
            nlp.zeta,
            tilt=nlp.tilt,
            free_yaw=nlp.free_yaw,
            acceleration_bounds=nlp.constraints.acceleration_bounds,
            # HorizonNLP's "compiled" is its own Hessian's; the coarse planner is compiled
            compiled=nlp.compiled if nlp.backend == "stagewise" else True,
            cache_dir=getattr(nlp, "cache_dir", None),
        )
        nlp._coarse_planner = planner
    return planner


def coarse_start(nlp: Any) -> tuple[np.ndarray, str, Trajectory]:
    """The plan of the same NLP on a coarse grid (see :func:`coarse_steps`; itself started
    from its online rollout; with the liquid model, the quasi-static plan), resampled onto
    ``nlp``'s grid by a rest-to-rest cubic spline and moved onto the fine grid's corridor
    centre with the target tilt (:func:`~.corridor_start.corridor_start`). The coarse plan's
    info holds its solve time [s] and the projection's time and report (both counted in the
    fine plan's solve time, as ``start_time``)."""
    planner = coarse_planner(nlp)
    tic = time.perf_counter()
    coarse = planner.solve(None, warn=False)
    prob = nlp.problem
    q = rest_to_rest_spline(coarse.t, coarse.q, prob.grid.t)
    q[0] = prob.q0
    q = np.clip(q, prob.robot.lower, prob.robot.upper)
    projection = None
    if CORRIDOR_PROJECTION:
        moved = time.perf_counter()
        q, projection = corridor_start(nlp, q)
        projection["time"] = time.perf_counter() - moved
    coarse.info["projection"] = projection
    # the rollout, the coarse solve, the resampling and the projection
    coarse.info["start_time"] = time.perf_counter() - tic
    return q, "coarse", coarse


def coarse_report(coarse: Trajectory) -> dict[str, Any]:
    """What a coarse start reports in the fine plan's info["coarse"]."""
    info = coarse.info
    return {
        "N": len(coarse.t) - 1,
        "solver": info.get("solver"),
        "solver_status": info.get("solver_status"),
        "iterations": info.get("iterations"),
        "solve_time": info.get("solve_time"),
        "start_time": info.get("start_time"),
        "objective": info.get("objective"),
        "status": info.get("status"),
        "fallback": info.get("fallback"),
        "projection": info.get("projection"),
    }


def pendulum_states(problem: Problem, q: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """Pendulum states (N+2, 6) at t_0..t_{N+1} along joint positions ``q`` (N+1, n),
    with the discretization of the NLP (and of simulate_slosh); the first mode's frequency
    times ``scale``."""
    traj = Trajectory.from_joints(problem.robot, problem.grid.t, q)
    pivot = traj.x + problem.container.pivot_offset * traj.R[:, :, 2]
    x = np.vstack([pivot[:1], pivot[:1], pivot, pivot[-1:], pivot[-1:]])
    a = (x[2:] - 2 * x[1:-1] + x[:-2]) / problem.dt**2  # a_{-1} .. a_{N+1}
    R = np.concatenate([traj.R, traj.R[-1:]])
    step = interval_step_function(problem.dt)
    params = pendulum_params(problem, scale)
    state = rest_state(problem)
    out = []
    for j in range(problem.N + 2):
        w = rotation_rate(R[j - 1], R[j], problem.dt) if 1 <= j <= problem.N else np.zeros(3)
        state = np.asarray(step(state, a[j], a[j + 1], w, params)).ravel()
        out.append(state)
    return np.array(out)


def start_report(start: Trajectory | None) -> dict[str, Any]:
    """What the start's own run reports for the plan's info: the online objective and step
    times (an online start), or the online and quasi-static objectives (a quasi-static plan
    that was itself started online)."""
    if start is not None and start.info.get("method") == "receding_qp":
        return {
            "online_objective": start.info["objective"],
            "online_step_times": start.info.get("step_times"),
        }
    if start is not None and "online_objective" in start.info:
        return {
            "online_objective": start.info["online_objective"],
            "quasi_static_objective": start.info["objective"],
        }
    return {}
