"""Tilt law (paper eq. 1): the container axis follows the specific force.

n = (a_x, a_y, a_z + g) is the specific force the liquid feels (per unit mass, up to sign);
the liquid's free surface at rest in the container's frame is normal to n, so the container
axis is aligned with n. Tilt theta = atan2(||(a_x, a_y)||, g + a_z). The rotation about the
container axis (yaw) is held at its start value by the swing-twist rule: the desired rotation
is the minimal rotation taking the start axis onto n, applied to the start rotation.

Free fall (a_z <= -g) has no defined direction: it raises a ValueError (numerically) or,
in symbolic form, uses the start axis as the documented fallback once ||n|| < ``eps``.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

G = 9.81

Array = Any


def specific_force(a: Array, g: float = G) -> Array:
    """n = a + g e_z [m/s^2] for accelerations ``a`` of shape (3,) or (n, 3) (numpy), or for a
    CasADi 3-vector (SX, MX, DM: the result is of its type)."""
    if isinstance(a, (ca.SX, ca.MX, ca.DM)):
        return a + ca.DM([0.0, 0.0, g])
    a = np.asarray(a, dtype=float)
    return a + np.array([0.0, 0.0, g])


def tilt_angle(a: np.ndarray, g: float = G) -> np.ndarray:
    """theta = atan2(||(a_x, a_y)||, g + a_z) [rad]; ValueError in free fall."""
    n = specific_force(a, g)
    norm = np.linalg.norm(n, axis=-1)
    if np.any(norm < 1e-9) or np.any(n[..., 2] <= 0):
        raise ValueError(
            "free fall or downward specific force (a_z <= -g): the tilt law is undefined; "
            f"got a = {np.asarray(a).tolist()}"
        )
    return np.arctan2(np.linalg.norm(n[..., :2], axis=-1), n[..., 2])


def desired_axis(a: np.ndarray, g: float = G) -> np.ndarray:
    """Unit container axis along the specific force; ValueError in free fall."""
    tilt_angle(a, g)  # validates
    n = specific_force(a, g)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def rotation_log(R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The log map of rotation matrices R (n, 3, 3): rotation vectors (n, 3) [rad] for angles
    below pi, and the angles (n,) [rad] in [0, pi] (by atan2, so exact near 0 and near pi)."""
    w = 0.5 * np.stack(
        [R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], 1
    )
    s = np.linalg.norm(w, axis=1)
    c = np.clip((np.trace(R, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arctan2(s, c)
    factor = np.where(s > 1e-12, angle / np.maximum(s, 1e-300), 1.0 + angle**2 / 6.0)
    return w * factor[:, None], angle


def minimal_rotation(a: Array, b: Array) -> Array:
    """Rotation taking unit vector ``a`` onto unit vector ``b`` about a x b (numpy or CasADi;
    numpy also for ``b`` of shape (n, 3): the n rotations, shape (n, 3, 3)).

    Undefined for b = -a (never met: tilts stay far below 90 degrees)."""
    if isinstance(a, np.ndarray) and isinstance(b, np.ndarray):
        c = np.cross(a, b)
        zero = np.zeros_like(c[..., 0])
        K = np.stack(
            [
                np.stack([zero, -c[..., 2], c[..., 1]], -1),
                np.stack([c[..., 2], zero, -c[..., 0]], -1),
                np.stack([-c[..., 1], c[..., 0], zero], -1),
            ],
            -2,
        )
        return np.eye(3) + K + K @ K / (1.0 + b @ a)[..., None, None]
    K = ca.skew(ca.cross(a, b))
    return ca.SX.eye(3) + K + (K @ K) / (1.0 + ca.dot(a, b))


def desired_rotation(a: np.ndarray, R0: np.ndarray, g: float = G) -> np.ndarray:
    """Container rotation for acceleration ``a`` with the yaw of ``R0`` held (swing-twist)."""
    z = desired_axis(a, g)
    return minimal_rotation(R0[:, 2], z) @ R0


def twist_angle(R: Array, R0: Array) -> Array:
    """Rotation about the container axis of ``R`` relative to ``R0`` [rad] (swing-twist).

    Undo the swing (minimal rotation of R's axis back onto R0's axis); what remains is a
    rotation about R0's axis by the returned angle. Works on numpy and CasADi.
    """
    z0, x0 = R0[:, 2], R0[:, 0]
    if isinstance(R, np.ndarray):
        back = minimal_rotation(R[:, 2], z0) @ R[:, 0]
        return np.arctan2(z0 @ np.cross(x0, back), x0 @ back)
    if not isinstance(R0, (ca.SX, ca.MX)):  # a symbolic R0 (a Function's input) stays as is
        z0, x0 = ca.DM(z0), ca.DM(x0)
    back = minimal_rotation(R[:, 2], z0) @ R[:, 0]
    return ca.atan2(ca.dot(z0, ca.cross(x0, back)), ca.dot(x0, back))


def axis_error(z: np.ndarray, a: np.ndarray, g: float = G) -> np.ndarray:
    """Angle [rad] between container axes ``z`` (n, 3) and the specific force of ``a``."""
    n = specific_force(a, g)
    norms = np.linalg.norm(n, axis=-1) * np.linalg.norm(z, axis=-1)
    cosang = np.sum(z * n, axis=-1) / np.maximum(norms, 1e-300)  # free fall: n = 0 -> 90 deg
    return np.arccos(np.clip(cosang, -1.0, 1.0))
