"""The closed loop: a plant driven by any controller, apart from the controllers themselves.

A controller is anything with ``reset()`` and ``step(q, t) -> u`` (joint positions [rad] in,
joint velocity command [rad/s] out, held over [t, t + dt]) and, optionally, a ``last`` dict
(``solve_time`` [s], ``status``, ``slack``, ``fallback``) and ``describe() -> dict`` (its
options, copied into ``traj.info``). The simulator owns the plant, the measurement (noise,
latency), the per-step records and the verdict of :mod:`ocp_slosh.contract`, so every
controller is judged by the same rule.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np

from .constraints import check_zeta
from .contract import warn_unless_success
from .metrics import verdict
from .objective import shared_objective
from .plants import make_plant
from .problem import Problem
from .trajectory import Trajectory
from .validation import flag, positive, short_repr, whole


class Controller(Protocol):
    def reset(self) -> None: ...

    def step(self, q: np.ndarray, t: float) -> np.ndarray: ...


def simulate(
    problem: Problem,
    controller: Controller,
    plant: str = "ideal",
    noise: float = 0.0,
    latency: int = 0,
    seed: int = 0,
    q0: np.ndarray | None = None,
    warn: bool = True,
    plant_options: Mapping[str, Any] | None = None,
    zeta: float | None = None,
) -> Trajectory:
    """Close the loop around ``controller`` on ``problem`` for its N steps.

    Args:
        plant: ``"ideal"`` (q_{k+1} = q_k + dt u_k) or ``"mujoco"`` (the iiwa 7 in MuJoCo under a
            1 kHz computed-torque velocity tracker with torque saturation; the ``sim`` extra;
            see :mod:`ocp_slosh.plants`).
        noise: standard deviation [rad] of Gaussian noise added to every measured joint.
        latency: whole control steps of measurement delay (the controller at t_k sees
            q_{k - latency}; before the start it sees q_0).
        seed: seed of the noise generator.
        q0: start configuration (default: the problem's).
        warn: warn when the run's status is not ``success``.
        plant_options: keywords of the plant (MuJoCo: ``rate``, ``bandwidth``, ``reference``
            of :class:`ocp_slosh.plants.MujocoPlant`; the ideal plant takes none).
        zeta: the corridor width [m] the run is judged on, for a controller that records
            none in its ``describe()`` (the project's controllers do: giving another value is
            an error). Without either the run is judged at zeta = 0, and its status message
            says so.

    The controller gets a copy of each measurement: one that changed its input changed the
    recorded run. An exception in its ``step`` carries the step and time as a note.

    Returns the trajectory of the plant (true joint positions; ``traj.u`` their mean velocity
    over each step); ``info`` holds the controller's options, the ``command`` (N, n) [rad/s]
    it sent, per-step ``step_times`` [s], ``statuses``, ``slack`` (max per step),
    ``fallback_steps``, the plant's records (``plant_torque``, ...: :mod:`ocp_slosh.plants`)
    and the verdict (``status``, ``status_message``, ...). On MuJoCo the ``"torque"`` family
    also counts the torque the tracker demanded beyond a joint's limit (saturation).
    """
    if not isinstance(problem, Problem):  # a name failed with "'str' has no attribute 'robot'"
        raise ValueError(
            f"problem must be an ocp_slosh.Problem (ocp_slosh.problems.load('A'), say), got "
            f"{type(problem).__name__} {short_repr(problem)}"
        )
    if plant_options is not None and not isinstance(plant_options, Mapping):
        raise ValueError(
            f"plant_options must be a mapping of the plant's keywords (e.g. {{'reference': "
            f"'ramp'}}), got {short_repr(plant_options)}"
        )
    warn = flag(warn, "warn")  # "no" was taken as True
    model = make_plant(plant, problem.robot, problem.container, **dict(plant_options or {}))
    noise = positive(noise, "noise", allow_zero=True)
    latency = whole(latency, "latency", what="a whole number of steps")
    if latency > problem.N:
        raise ValueError(
            f"latency must be at most the problem's N = {problem.N} steps, got {latency}"
        )
    rng = np.random.default_rng(None if seed is None else whole(seed, "seed", what="an integer"))
    N, dt, n = problem.N, problem.dt, problem.robot.nq
    qs = np.zeros((N + 1, n))
    qs[0] = problem.q0 if q0 is None else problem.robot.check_q(q0, "q0")
    moved = float(np.abs(qs[0] - problem.q0).max())
    if moved > 1e-6:  # a run from elsewhere is not the problem's
        raise ValueError(
            f"q0 differs from the start of problem {problem.name!r} by "
            f"{moved:.3g} rad: a run from another start is a "
            "run of another problem, which evaluate would refuse; simulate "
            "dataclasses.replace(problem, q0=q0) instead"
        )
    if not all(callable(getattr(controller, m, None)) for m in ("step", "reset")):
        # a bare function failed with "'function' object has no attribute 'reset'"
        raise ValueError(
            "controller must be an object with step(q, t) -> joint velocities [rad/s] and "
            f"reset() (ocp_slosh.simulate.Controller), got {type(controller).__name__} "
            f"{short_repr(controller)}"
        )
    _check_controller_problem(controller, problem)
    describe = getattr(controller, "describe", None)
    described: dict[str, Any] = dict(describe()) if callable(describe) else {}
    judged_zeta = _judged_zeta(described, zeta)
    us = np.zeros((N, n))
    times, slack, statuses = np.zeros(N), np.zeros(N), []
    fallbacks = 0
    controller.reset()
    model.reset(qs[0])
    for k in range(N):
        measured = qs[max(k - latency, 0)].copy()  # not a view of the record
        if noise:
            measured += rng.normal(0.0, noise, n)
        try:
            command = controller.step(measured, k * dt)
        except Exception as err:
            err.add_note(f"in controller.step at step {k} (t = {k * dt:g} s) of simulate")
            raise
        us[k] = _checked_command(command, n, k, dt)
        qs[k + 1] = model.advance(us[k], dt)
        if not np.isfinite(qs[k + 1]).all():  # the controllers would carry on from estimates
            raise ValueError(
                f"the {plant!r} plant's joints are not finite after step {k} (t = {k * dt:g} s, "
                f"command {np.round(us[k], 4).tolist()} rad/s): the simulation diverged"
            )
        last = getattr(controller, "last", {}) or {}
        times[k] = float(last.get("solve_time", np.nan))
        slack[k] = float(last.get("slack", 0.0))
        statuses.append(str(last.get("status", "")))
        fallbacks += bool(last.get("fallback", False))
    traj = Trajectory.from_joints(problem.robot, problem.grid.t, qs)
    info = described
    if judged_zeta is not None:
        info["zeta"] = judged_zeta
    info.update(
        plant=plant,
        **model.record(),
        plant_options=dict(plant_options or {}),
        command=us,
        noise=noise,
        latency=int(latency),
        seed=seed if noise else None,  # (no noise: nothing was drawn)
        step_times=times,
        slack=slack,
        slack_max=float(slack.max()) if N else 0.0,
        statuses=statuses,
        fallback_steps=fallbacks,
        arrival_error=float(np.linalg.norm(traj.x[-1] - problem.xf)),
        goal=problem.xf.tolist(),  # the container's goal [m], world frame (check_matches)
        objective=shared_objective(problem, traj.q, traj.u),
    )
    traj.info = info
    judged = verdict(traj, problem)
    info.update(judged.as_info())
    if "zeta" not in info:  # a hand-written controller: the corridor it is judged on
        info["status_message"] += (
            "; judged at zeta = 0 m (the controller records no zeta: simulate(..., zeta=...))"
        )
    if warn:
        warn_unless_success(judged, str(info.get("method", type(controller).__name__)))
    return traj


def _judged_zeta(described: dict[str, Any], zeta: float | None) -> float | None:
    """The zeta [m] ``simulate`` records for the verdict: the one given, which must agree with
    the controller's own where it records one; None where neither gives one."""
    if zeta is None:
        return None
    zeta = check_zeta(zeta)
    own = described.get("zeta")
    if own is not None and abs(float(own) - zeta) > 1e-12:
        raise ValueError(
            f"zeta={zeta:g} m, but the controller was built for zeta = {float(own):g} m (its "
            "describe()); a run is judged on the corridor it steered in"
        )
    return zeta


def _check_controller_problem(controller: Any, problem: Any) -> None:
    """ValueError when ``controller`` was built for another problem (its ``problem``: another
    grid, start or goal): it would steer towards its own goal on its own grid."""
    own = getattr(controller, "problem", None)
    if own is None or own is problem:
        return
    same = (
        own.N == problem.N
        and abs(own.dt - problem.dt) <= 1e-12
        and np.allclose(own.q0, problem.q0, rtol=0, atol=1e-9)
        and np.allclose(own.xf, problem.xf, rtol=0, atol=1e-9)
    )
    if not same:
        raise ValueError(
            f"the controller was built for problem {own.name!r} (N = {own.N}, dt = {own.dt:g} "
            f"s, goal {np.round(own.xf, 4).tolist()} m), not for problem {problem.name!r} "
            f"(N = {problem.N}, dt = {problem.dt:g} s, goal {np.round(problem.xf, 4).tolist()} m)"
        )


def _checked_command(u: object, n: int, k: int, dt: float) -> np.ndarray:
    """A controller's command at step k as (n,) finite floats [rad/s]; otherwise a ValueError
    naming the step (a physics engine fed NaN resets itself and the run would go on from
    there, and numpy would broadcast a scalar to every joint)."""
    try:
        command = np.asarray(u, dtype=float)
    except (TypeError, ValueError):
        command = np.full(0, np.nan)
    if command.shape != (n,) or not np.isfinite(command).all():
        raise ValueError(
            f"the controller's command at step {k} (t = {k * dt:g} s) must be {n} finite joint "
            f"velocities [rad/s], got {short_repr(u)}"
        )
    return command
