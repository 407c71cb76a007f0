"""Joint torques along a trajectory: inverse dynamics by Pinocchio's RNEA (numeric).

Discretization: the joint velocity u_k is held over [t_k, t_{k+1}), the arm at rest before
t_0 and after t_N (u_{-1} = u_N = 0, as for the container's acceleration and constraint
family 6). At each sample t_k, k = 0..N, the torque is ``rnea(q_k, qdot_k, qddot_k)`` with
the central differences of that piecewise-constant velocity:

* qdot_k = (u_{k-1} + u_k) / 2, i.e. (q_{k+1} - q_{k-1}) / (2 dt);
* qddot_k = (u_k - u_{k-1}) / dt, i.e. (q_{k+1} - 2 q_k + q_{k-1}) / dt^2,

so the start from rest and the stop count: an arm that ramps each command over its step (the
MuJoCo plant's drive) performs exactly qddot_k during step k. Until this rule the two end
samples took their neighbour's acceleration, on the argument that a tracking controller
smooths the jumps out; the ramped drive does not, and the offline plans of problem B on the
paper's set (whose first step sets joint 2 moving at 2.7 rad/s) need 1.05-1.12 x joint 2's
limit at t_0, which MuJoCo confirms by saturating there.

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

from .discretization import joint_accelerations, rest_padded_velocities

if TYPE_CHECKING:
    from .container import Container
    from .robot import Robot


def joint_derivatives(u: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(qdot, qddot) at the N+1 samples from the N held velocities ``u`` (module docstring)."""
    up = rest_padded_velocities(u)  # at rest before t_0 and after t_N
    return 0.5 * (up[:-1] + up[1:]), joint_accelerations(u, dt)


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
    """Peak |tau| per joint [Nm], its ratio to the limit, the margin and the violation, and
    where the largest excess |tau| - tau_max over the limited joints lies (``worst_sample``
    k: at t_k; ``worst_joint``: 0-based; both None for a robot without effort limits)."""

    peak: np.ndarray  # (n,) max_k |tau_k| per joint [Nm]
    ratio: np.ndarray  # (n,) peak / limit (NaN for joints without a limit)
    margin: float  # min over limited joints of 1 - |tau|/tau_max (NaN: no limits)
    violation: float  # max over limited joints of |tau| - tau_max, 0 when within [Nm]
    worst_sample: int | None = None  # k of the largest |tau_k| - tau_max (t_k = k dt)
    worst_joint: int | None = None  # its joint (0-based)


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
    excess = np.abs(tau[:, limited]) - limit[limited]  # (N+1, limited joints) [Nm]
    k, j = np.unravel_index(int(np.argmax(excess)), excess.shape)
    return TorqueSummary(
        peak,
        ratio,
        float(1.0 - ratio[limited].max()),
        max(0.0, float(excess[k, j])),
        worst_sample=int(k),
        worst_joint=int(np.flatnonzero(limited)[j]),
    )
