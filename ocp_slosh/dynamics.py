"""Joint torques along a trajectory: inverse dynamics by Pinocchio's RNEA (numeric).

Discretization: the joint velocity u_k is held over [t_k, t_{k+1}). At each sample t_k the
torque is ``rnea(q_k, qdot_k, qddot_k)`` with the central differences of that
piecewise-constant velocity at the interior samples 0 < k < N:

* qdot_k = (u_{k-1} + u_k) / 2, i.e. (q_{k+1} - q_{k-1}) / (2 dt);
* qddot_k = (u_k - u_{k-1}) / dt, i.e. (q_{k+1} - 2 q_k + q_{k-1}) / dt^2,

and at the ends qdot_0 = u_0, qdot_N = u_{N-1} with the acceleration of the neighbouring
sample (qddot_0 = qddot_1, qddot_N = qddot_{N-1}). The ideal plant's jumps from rest to u_0
and from u_{N-1} back to rest are left out: their differences scale as 1/dt and measure the
step more than the arm, and a tracking controller smooths them out (padded with rest, as the
container's acceleration is, the offline plan of problem B at zeta 0.3, whose first step sets
joint 2 moving at 2.7 rad/s, would need 192 Nm = 1.09 x the limit at t_0).

The payload (the glass and its liquid, ``Container.payload_mass``) is a point mass at the
liquid's centre, half the fill height below the container frame
(:meth:`ocp_slosh.robot.Robot.with_payload`).

The contract family ``"torque"`` is the largest excess of |tau| over the joint's limit [Nm];
joints whose ``effortLimit`` is zero or infinite have no limit (their ratio is NaN), and a
robot with no limited joint has no torque family to violate: its violation is 0 and its
margin NaN.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

if TYPE_CHECKING:
    from .container import Container
    from .robot import Robot


def joint_derivatives(u: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(qdot, qddot) at the N+1 samples from the N held velocities ``u`` (module docstring)."""
    u = np.asarray(u, dtype=float)
    up = np.vstack([u[:1], u, u[-1:]])  # u_0, u_0 .. u_{N-1}, u_{N-1}: no jump from rest
    qdd = (up[1:] - up[:-1]) / dt
    if len(u) >= 2:  # the end samples take the acceleration of their interval's neighbour
        qdd[0], qdd[-1] = qdd[1], qdd[-2]
    return 0.5 * (up[:-1] + up[1:]), qdd


def loaded_robot(robot: Robot, container: Container | None) -> Robot:
    """``robot`` carrying ``container``'s glass and liquid (``robot`` itself when None)."""
    if container is None:
        return robot
    return robot.with_payload(container.payload_mass, -0.5 * container.fill_height)


def joint_torques(
    robot: Robot, q: np.ndarray, u: np.ndarray, dt: float, container: Container | None = None
) -> np.ndarray:
    """Torques [Nm] (N+1, n) by RNEA at the samples, the payload of ``container`` included."""
    loaded = loaded_robot(robot, container)
    model, data = loaded.model, loaded.model.createData()
    qd, qdd = joint_derivatives(u, dt)
    return np.array(
        [pin.rnea(model, data, qk, vk, ak).copy() for qk, vk, ak in zip(q, qd, qdd, strict=True)]
    )


@dataclass(frozen=True)
class TorqueSummary:
    """Peak |tau| per joint [Nm], its ratio to the limit, the margin and the violation."""

    peak: np.ndarray  # (n,) max_k |tau_k| per joint [Nm]
    ratio: np.ndarray  # (n,) peak / limit (NaN for joints without a limit)
    margin: float  # min over limited joints of 1 - |tau|/tau_max (NaN: no limits)
    violation: float  # max over limited joints of |tau| - tau_max, 0 when within [Nm]


def torque_summary(
    robot: Robot, q: np.ndarray, u: np.ndarray, dt: float, container: Container | None = None
) -> TorqueSummary:
    """Peak torques, ratios, margin and the ``"torque"`` violation of a joint trajectory."""
    tau = joint_torques(robot, q, u, dt, container)
    peak = np.max(np.abs(tau), axis=0)
    limit = robot.effort_limit
    limited = np.isfinite(limit) & (limit > 0)
    ratio = np.full(len(peak), np.nan)
    ratio[limited] = peak[limited] / limit[limited]
    if not limited.any():
        return TorqueSummary(peak, ratio, float("nan"), 0.0)
    excess = float(np.max(peak[limited] - limit[limited]))
    return TorqueSummary(peak, ratio, float(1.0 - ratio[limited].max()), max(0.0, excess))
