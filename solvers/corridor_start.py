"""A start on the corridor's centre: joint positions whose container poses are the centre of
the minimum-jerk corridor, tilted exactly to the target axis (issue 13).

The coarse start resamples a plan of a coarser grid onto the fine one. Between the coarse
knots its container leaves the fine grid's per-step corridors, which are narrow (half-widths
of 1e-6-1e-4 m/s on B), and its tilt drifts off the specific force: at N = 1000 that start
violated the fine rows by up to 0.8 (scaled), and Ipopt's first iterations from it took steps
of 1e-4-1e-2. This module moves every step's joints, by damped least-norm Gauss-Newton steps
on the container pose, onto

* the position x_k of the corridor centre path: x_0 the start, x_{k+1} the centre of step k's
  velocity corridor, ``ConstraintSet.velocity_centre`` (the replan from x_{k-2}, x_{k-1}, x_k
  towards the goal), so that every velocity and acceleration residual is zero. This is the
  minimum-jerk path itself, not the nearest feasible pose: the plans bend away from it
  within the corridor (by 5-16 cm on A, B and generated tasks at zeta 0.1-0.3), so the
  joints move by 0.2-0.6 rad, in the Jacobian's row space (the coarse plan keeps the
  posture in the redundant direction);
* the rotation that swings the start rotation's axis onto the target axis of the path's
  acceleration at step k (``ConstraintSet.target_axis``: the specific force, eq. 1), with no
  twist about it (the yaw residual is zero).

The start is then feasible in every corridor, tilt and yaw row, though farther from the
optimum than the resampled plan. Measured at N = 1000 (stage-wise Ipopt from the coarse start,
interleaved, benchmarks/results/corridor_start_n1000.md): the fine solve's iterations on A, B
and generated tasks 0-3 fell from 32, 34, 46, 40, 40, 31 to 23, 24, 23, 29, 23, 24, to the
same objectives (within 6e-11). The same projection of the online rollout was mixed (B's
rollout is too far off for it to converge; task 2 took 180 iterations against 46), so only
the coarse start uses it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ocp_slosh.tilt import minimal_rotation, rotation_log

#: Gauss-Newton steps at most, and the pose error [m, rad] at which they stop
MAX_STEPS, POSE_TOL = 6, 1e-10
#: the projection is used only if it brings every pose within this [m, rad] of its target
#: (otherwise the start is left as it was and ``applied`` is False)
ACCEPT_ERROR = 1e-3
#: damping of the least-norm step (J J' + DAMPING I)
DAMPING = 1e-9


def centre_path(constraints: Any, problem: Any) -> np.ndarray:
    """The corridor centre path x_0..x_N (N+1, 3) [m, world frame]: x_0 the start position,
    x_{k+1} the centre of step k's velocity corridor given x_{k-2}, x_{k-1}, x_k (rest-padded
    before the start), so that every velocity and acceleration residual along it is zero."""
    N = problem.N
    w1, _ = constraints.stage_parameters
    p0 = np.asarray(problem.robot.kinematics.fk(problem.q0)[0]).ravel()
    X = np.empty((N + 1, 3))
    X[0] = p0
    for k in range(N):
        history = [X[max(k - 2, 0)], X[max(k - 1, 0)], X[k]]
        X[k + 1] = constraints.velocity_centre(w1[:, k], history)
    return X


def target_rotations(constraints: Any, problem: Any, X: np.ndarray) -> np.ndarray:
    """Rotations (N, 3, 3) of steps 1..N along the path X: the start rotation R_0 with its
    axis swung onto the target axis of the path's acceleration (x_{k+1} - 2 x_k + x_{k-1}) /
    dt^2 at step k (x_{N+1} = x_N: at rest after arrival), no twist about it."""
    R0 = np.asarray(problem.R0, dtype=float)
    padded = np.vstack([X, X[-1:]])
    a = (padded[2:] - 2 * padded[1:-1] + padded[:-2]) / problem.dt**2  # steps 1..N
    axes = np.array([np.asarray(constraints.target_axis(acc), dtype=float).ravel() for acc in a])
    return minimal_rotation(R0[:, 2], axes) @ R0


def project_poses(
    kinematics: Any, q: np.ndarray, X: np.ndarray, R_target: np.ndarray
) -> tuple[np.ndarray, float, float, int]:
    """Joint positions q (N+1, n) [rad] with steps 1..N moved so that the container poses
    reach (X[1:], R_target): damped least-norm Gauss-Newton steps on the pose error (position
    [m] and world-frame rotation vector [rad]; the Jacobian is LOCAL_WORLD_ALIGNED, linear rows
    first). Returns the new q, the largest position and rotation errors, and the steps taken."""
    N, n = q.shape[0] - 1, q.shape[1]
    fk, jac = kinematics.fk.map(N), kinematics.jacobian.map(N)
    q = np.array(q, dtype=float)

    def errors(qs: np.ndarray) -> np.ndarray:
        p, R = fk(qs.T)
        R = np.asarray(R).reshape(3, N, 3).transpose(1, 0, 2)
        e_rot = rotation_log(np.einsum("kij,klj->kil", R_target, R))[0]  # R_target R'
        return np.hstack([X[1:] - np.asarray(p).T, e_rot])

    e, steps = errors(q[1:]), 0
    while steps < MAX_STEPS and np.max(np.abs(e)) > POSE_TOL:
        J = np.asarray(jac(q[1:].T)).reshape(6, N, n).transpose(1, 0, 2)  # (N, 6, n)
        JJt = np.einsum("kij,klj->kil", J, J) + DAMPING * np.eye(6)
        q[1:] += np.einsum("kji,kj->ki", J, np.linalg.solve(JJt, e[..., None])[..., 0])
        e, steps = errors(q[1:]), steps + 1
    return q, float(np.max(np.abs(e[:, :3]))), float(np.max(np.abs(e[:, 3:]))), steps


def corridor_start(nlp: Any, q: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
    """``q`` (N+1, n) moved onto the corridor centre with the target tilt (see the module),
    within the joint limits, if every pose then lies within ACCEPT_ERROR of its target; else
    ``q`` unchanged. Returns the joints and a report: applied, the largest position [m] and
    rotation [rad] errors after the steps, the steps, the largest joint change [rad]."""
    prob, cs = nlp.problem, nlp.constraints
    X = centre_path(cs, prob)
    R_target = target_rotations(cs, prob, X)
    moved, e_pos, e_rot, steps = project_poses(prob.robot.kinematics, q, X, R_target)
    moved = np.clip(moved, prob.robot.lower, prob.robot.upper)
    moved[0] = q[0]
    applied = bool(np.all(np.isfinite(moved)) and e_pos <= ACCEPT_ERROR and e_rot <= ACCEPT_ERROR)
    report = {
        "applied": applied,
        "position_error": e_pos,
        "rotation_error": e_rot,
        "steps": steps,
        "max_joint_change": float(np.max(np.abs(moved - q))) if applied else 0.0,
    }
    return (moved if applied else q), report


__all__ = ["centre_path", "corridor_start", "project_poses", "target_rotations"]
