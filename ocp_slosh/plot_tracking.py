"""The tracking figure of a closed-loop run: commanded vs tracked joint velocities and the joint
torques against their limits, with saturation marked.

Velocities [rad/s]: the command the controller sent (``traj.info["command"]``, recorded by
:func:`ocp_slosh.simulate.simulate`; the trajectory's own when absent) and the tracked velocity,
the plant's mean over each control step ((q_{k+1} - q_k) / dt, ``traj.u``). Torques [Nm]: on
MuJoCo the torque the plant applied (per control step, the substep of largest |tau|:
``traj.info["plant_torque"]``, :mod:`ocp_slosh.plants`), which saturation clips at the limit;
otherwise inverse dynamics of the trajectory (Pinocchio RNEA with the container's payload,
:mod:`ocp_slosh.dynamics`), which may exceed it. Red: a torque at (MuJoCo) or beyond (RNEA) its
limit. Written with the object-oriented matplotlib API (no pyplot), as PNG.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.figure import Figure

from .dynamics import joint_torques
from .plotting import _finish, checked_inputs

if TYPE_CHECKING:
    from .problem import Problem
    from .trajectory import Trajectory

__all__ = ["TrackingData", "plot_tracking", "tracking_data"]

#: |tau| within this fraction of the limit counts as saturated (the plant clips exactly at it)
SATURATION_TOLERANCE = 1e-9


@dataclass(frozen=True)
class TrackingData:
    """What the tracking figure shows; arrays per joint in columns, SI units."""

    t: np.ndarray  # (N+1,) sample times [s]
    command: np.ndarray  # (N, n) commanded joint velocity, held over [t_k, t_k+1) [rad/s]
    tracked: np.ndarray  # (N, n) tracked mean joint velocity over each step [rad/s]
    torque: np.ndarray  # (N, n) per step (applied) or (N+1, n) per sample (RNEA) [Nm]
    torque_source: str  # "applied" (MuJoCo) or "rnea"
    saturated: np.ndarray  # bool, torque's shape: |tau| at or beyond the joint's limit

    @property
    def torque_t(self) -> np.ndarray:
        """Times of the torque rows: step starts (applied) or samples (RNEA) [s]."""
        return self.t[: len(self.torque)]


def tracking_data(traj: Trajectory, problem: Problem) -> TrackingData:
    """The velocities and torques of ``traj`` for :func:`plot_tracking` (module docstring)."""
    info = traj.info or {}
    command = np.asarray(info.get("command", traj.u), dtype=float).reshape(traj.u.shape)
    limit = np.asarray(problem.robot.effort_limit, dtype=float)
    applied = info.get("plant_torque")
    if applied is not None and len(applied):
        torque, source = np.asarray(applied, dtype=float).reshape(traj.u.shape), "applied"
    else:
        torque = joint_torques(problem.robot, traj.q, traj.u, problem.dt, problem.container)
        source = "rnea"
    limited = np.isfinite(limit) & (limit > 0)
    saturated = limited & (np.abs(torque) >= (1.0 - SATURATION_TOLERANCE) * limit)
    return TrackingData(traj.t, command, traj.u, torque, source, saturated)


def plot_tracking(
    traj: Trajectory,
    problem: Problem,
    path: str | Path | None = None,
    *,
    title: str | None = None,
) -> Path | Figure:
    """Per joint (rows): commanded vs tracked velocity against its limit (left) and torque
    against its limit (right), saturated torques in red. Returns the path, or the
    :class:`~matplotlib.figure.Figure` with ``path=None``."""
    checked_inputs(traj, problem, path)  # another problem's robot and glass gave its torques
    data = tracking_data(traj, problem)
    robot, n = problem.robot, problem.robot.nq
    vmax, tmax = robot.velocity_limit, np.asarray(robot.effort_limit, dtype=float)
    fig = Figure(figsize=(12, 1.55 * n + 1.6), layout="constrained")
    axs = fig.subplots(n, 2, sharex=True, squeeze=False)
    for i in range(n):
        _velocity_axes(axs[i, 0], data, i, vmax[i])
        _torque_axes(axs[i, 1], data, i, tmax[i])
    for ax in axs[-1]:
        ax.set_xlabel("time t [s]")
    axs[0, 0].set_title("velocity [rad/s]: commanded vs tracked (dashed: limits)")
    source = "applied by MuJoCo" if data.torque_source == "applied" else "RNEA"
    axs[0, 1].set_title(f"torque [Nm], {source} (dashed: limits, red: saturated)")
    axs[0, 0].legend(fontsize="x-small", loc="upper right", ncol=2)
    fig.suptitle(title or _title(traj, problem, data))
    return _finish(fig, path)


def _velocity_axes(ax: object, data: TrackingData, i: int, limit: float) -> None:
    t0 = data.t[:-1]
    ax.step(t0, data.command[:, i], where="post", color="tab:blue", lw=1.0, label="commanded")
    ax.step(t0, data.tracked[:, i], where="post", color="tab:orange", lw=1.0, ls="--",
            label="tracked")  # fmt: skip
    for level in (-limit, limit):
        ax.axhline(level, color="black", lw=0.7, ls="--")
    ax.set_ylabel(f"joint {i + 1}")
    ax.grid(True, alpha=0.3)


def _torque_axes(ax: object, data: TrackingData, i: int, limit: float) -> None:
    tt, tau, sat = data.torque_t, data.torque[:, i], data.saturated[:, i]
    if data.torque_source == "applied":
        ax.step(tt, tau, where="post", color="tab:green", lw=1.0)
    else:
        ax.plot(tt, tau, color="tab:green", lw=1.0)
    if sat.any():
        ax.plot(tt[sat], tau[sat], "o", color="tab:red", ms=2.5)
        unit = "steps" if data.torque_source == "applied" else "samples"
        ax.text(0.01, 0.85, f"{int(sat.sum())} {unit} saturated", transform=ax.transAxes,
                color="tab:red", fontsize="small")  # fmt: skip
    if np.isfinite(limit) and limit > 0:
        for level in (-limit, limit):
            ax.axhline(level, color="black", lw=0.7, ls="--")
        peak = float(np.max(np.abs(tau))) if len(tau) else 0.0
        ax.set_ylim(-1.15 * max(limit, peak), 1.15 * max(limit, peak))
    ax.grid(True, alpha=0.3)


def _title(traj: Trajectory, problem: Problem, data: TrackingData) -> str:
    """Problem, method, plant, status; peak |tau|/tau_max per joint."""
    info = traj.info or {}
    limit = np.asarray(problem.robot.effort_limit, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.max(np.abs(data.torque), axis=0) / limit
    method = info.get("method", "?")
    if method == "plan_replay":
        method = f"replay of {info.get('plan_method', '?')}"
    loop = f"plant {info.get('plant', 'ideal')}"
    if info.get("noise") or info.get("latency"):
        loop += f", noise {float(info.get('noise', 0.0)):g} rad, latency {info.get('latency', 0)}"
    ratios = " ".join(f"{r:.2f}" for r in ratio)
    return (
        f"Problem {problem.name}: {method}, ζ = {float(info.get('zeta', np.nan)):g} m, {loop}, "
        f"status {info.get('status', '?')}\npeak |τ|/τ_max per joint: {ratios}"
    )
