"""GIF animation of a trajectory: the arm as a stick figure carrying the glass.

Joint origins come from Pinocchio's forward kinematics; the glass is drawn by its rim and
bottom circles and its axis, the liquid by its free surface (a disc normal to the simulated
surface normal, :func:`ocp_slosh.liquid.simulate_slosh`) and that normal. Written with
matplotlib's :class:`~matplotlib.animation.PillowWriter` on a bare Figure (no display needed).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin
from matplotlib.animation import PillowWriter
from matplotlib.figure import Figure

from .plotting import checked_inputs, figure_path
from .validation import positive

if TYPE_CHECKING:
    from .problem import Problem
    from .robot import Robot
    from .trajectory import Trajectory

__all__ = ["animate", "stick_points"]


def stick_points(robot: Robot, q: np.ndarray) -> np.ndarray:
    """Points of the stick figure at ``q``: base, every joint origin, flange, glass (k, 3)."""
    model, data = robot.model, robot.model.createData()
    pin.framesForwardKinematics(model, data, np.asarray(q, dtype=float))
    points = [np.zeros(3)] + [data.oMi[j].translation.copy() for j in range(1, model.njoints)]
    for frame in (robot.flange_frame, robot.container_frame):
        points.append(data.oMf[model.getFrameId(frame)].translation.copy())
    return np.array(points)


def _circle(centre: np.ndarray, normal: np.ndarray, radius: float, n: int = 36) -> np.ndarray:
    normal = normal / np.linalg.norm(normal)
    helper = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(normal, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    phi = np.linspace(0.0, 2 * np.pi, n)
    return centre + radius * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)


def animate(
    traj: Trajectory,
    problem: Problem,
    path: str | Path,
    *,
    fps: float = 20.0,
    hold: float = 1.0,
    dpi: int = 80,
    glass_scale: float = 2.0,
    elev: float = 25.0,
    azim: float = -50.0,
) -> Path:
    """Write a GIF of ``traj`` (motion, then ``hold`` seconds at rest) and return its path.

    ``glass_scale`` enlarges the glass and liquid drawing (not the motion) so that they stay
    visible next to a 1 m arm; the title gives the true tilt and surface angles.
    """
    from .liquid import simulate_slosh

    checked_inputs(traj, problem, None)  # another problem's arm was drawn with these joints
    path = figure_path(path, ("gif",))  # (PillowWriter writes GIFs; .mp4 failed after rendering)
    fps = positive(fps, "fps [frames/s]")
    hold = positive(hold, "hold [s]", allow_zero=True)
    glass_scale = positive(glass_scale, "glass_scale")
    dpi = positive(dpi, "dpi")
    robot, container = problem.robot, problem.container
    slosh = simulate_slosh(traj.t, traj.x, traj.R, container, hold=hold)
    times = np.arange(0.0, traj.t[-1] + hold + 1e-9, 1.0 / fps)
    k_of = np.minimum(np.searchsorted(traj.t, times - 1e-9), len(traj.t) - 1)
    j_of = np.minimum(np.searchsorted(slosh.t, times - 1e-9), len(slosh.t) - 1)

    all_points = np.vstack([stick_points(robot, traj.q[k]) for k in (0, len(traj.t) // 2, -1)])
    lo, hi = all_points.min(axis=0), all_points.max(axis=0)
    centre, half = (lo + hi) / 2, max(np.max(hi - lo) / 2, 0.3) * 1.1

    fig = Figure(figsize=(6, 6), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(max(0.0, centre[2] - half), max(0.0, centre[2] - half) + 2 * half)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=elev, azim=azim)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.plot(*np.vstack([problem.x0, problem.xf]).T, color="black", linestyle=":", linewidth=0.8)
    (arm,) = ax.plot([], [], [], color="tab:gray", linewidth=3, marker="o", markersize=4)
    (trail,) = ax.plot([], [], [], color="tab:blue", linewidth=1.2)
    (rim,) = ax.plot([], [], [], color="black", linewidth=1.0)
    (bottom,) = ax.plot([], [], [], color="black", linewidth=1.0)
    (axis,) = ax.plot([], [], [], color="black", linewidth=1.5)
    (surface,) = ax.plot([], [], [], color="tab:cyan", linewidth=2.0)
    (normal,) = ax.plot([], [], [], color="tab:red", linewidth=1.5)

    R_glass = glass_scale * container.radius
    h_glass = glass_scale * container.fill_height

    def set3(line, pts: np.ndarray) -> None:
        line.set_data(pts[:, 0], pts[:, 1])
        line.set_3d_properties(pts[:, 2])

    writer = PillowWriter(fps=fps)
    with writer.saving(fig, str(path), dpi):
        for t, k, j in zip(times, k_of, j_of, strict=True):
            x, z = traj.x[k], traj.R[k][:, 2]
            n = -slosh.r[j]
            set3(arm, stick_points(robot, traj.q[k]))
            set3(trail, traj.x[: k + 1])
            set3(rim, _circle(x + 0.3 * h_glass * z, z, R_glass))
            set3(bottom, _circle(x - h_glass * z, z, R_glass))
            set3(axis, np.vstack([x - h_glass * z, x + 0.6 * h_glass * z]))
            set3(surface, _circle(x, n, R_glass))
            set3(normal, np.vstack([x, x + 1.2 * h_glass * n]))
            tilt = np.degrees(np.arccos(np.clip(z[2], -1.0, 1.0)))
            phase = "moving" if t <= traj.t[-1] + 1e-9 else "at rest"
            ax.set_title(
                f"{problem.name}: t = {t:4.2f} s ({phase})\ntilt {tilt:4.1f} deg, "
                f"surface angle {slosh.angle_deg[j]:4.1f} deg rel. glass "
                f"(glass drawn x{glass_scale:g})",
                fontsize=10,
            )
            writer.grab_frame()
    return path
