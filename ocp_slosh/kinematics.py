"""Symbolic kinematics of a container frame as CasADi SX Functions.

Two backends build the same Functions:

* ``"pinocchio.casadi"``: Pinocchio's own CasADi interface, when it is importable (it ships in
  conda-forge builds, not in the PyPI wheel ``pin``);
* ``"tracer"``: a built-in tracer that walks the Pinocchio model (parents, joint placements,
  joint axes, frame placements) with CasADi SX.

Conventions: world frame z up, SI units. ``jacobian(q)`` is 6 x nv, linear rows first, with
world-aligned axes at the container origin (Pinocchio's ``LOCAL_WORLD_ALIGNED``).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin

_REVOLUTE_AXES = {
    "JointModelRX": (1.0, 0.0, 0.0),
    "JointModelRY": (0.0, 1.0, 0.0),
    "JointModelRZ": (0.0, 0.0, 1.0),
}
_PRISMATIC_AXES = {
    "JointModelPX": (1.0, 0.0, 0.0),
    "JointModelPY": (0.0, 1.0, 0.0),
    "JointModelPZ": (0.0, 0.0, 1.0),
}
_UNALIGNED = {
    "JointModelRevoluteUnaligned": "revolute",
    "JointModelPrismaticUnaligned": "prismatic",
}


def joint_kind_and_axis(model: pin.Model, joint_id: int) -> tuple[str, np.ndarray]:
    """("revolute" | "prismatic", unit axis in the joint frame) or a ValueError naming the joint."""
    joint = model.joints[joint_id]
    kind = joint.shortname()
    if kind in _REVOLUTE_AXES:
        return "revolute", np.array(_REVOLUTE_AXES[kind])
    if kind in _PRISMATIC_AXES:
        return "prismatic", np.array(_PRISMATIC_AXES[kind])
    if kind in _UNALIGNED:
        axis = np.asarray(joint.extract().axis, dtype=float).reshape(3)
        return _UNALIGNED[kind], axis / np.linalg.norm(axis)
    urdf_word = " (a URDF 'continuous' joint: unbounded, as cos/sin)" if "RUB" in kind else ""
    raise ValueError(
        f"joint {model.names[joint_id]!r} has unsupported type {kind}{urdf_word}; supported: "
        "revolute and prismatic joints (RX/RY/RZ, RevoluteUnaligned, PX/PY/PZ, "
        'PrismaticUnaligned): give the joint type="revolute" with limits in the URDF'
    )


def check_supported_joints(model: pin.Model) -> None:
    """Raise a ValueError naming the first joint the kinematics cannot handle."""
    for joint_id in range(1, model.njoints):
        joint_kind_and_axis(model, joint_id)


def _axis_rotation(axis: np.ndarray, angle: ca.SX) -> ca.SX:
    """Rotation by ``angle`` about the unit ``axis`` (Rodrigues)."""
    c, s = ca.cos(angle), ca.sin(angle)
    if np.count_nonzero(axis) == 1:  # aligned axes: the familiar sparse matrices
        i = int(np.flatnonzero(axis)[0])
        sign = float(np.sign(axis[i]))
        j, k = (i + 1) % 3, (i + 2) % 3
        rot = ca.SX.eye(3)
        rot[j, j], rot[k, k] = c, c
        rot[k, j], rot[j, k] = sign * s, -sign * s
        return rot
    K = ca.skew(ca.DM(axis))
    return ca.SX.eye(3) + s * K + (1 - c) * (K @ K)


def _trace(model: pin.Model, frame_id: int, q: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Built-in tracer: (position, rotation, 6 x nv LOCAL_WORLD_ALIGNED Jacobian) of a frame."""
    check_supported_joints(model)
    rotations: list[ca.SX] = [ca.SX.eye(3)]
    positions: list[ca.SX] = [ca.SX.zeros(3)]
    for joint_id in range(1, model.njoints):
        parent = model.parents[joint_id]
        placement = model.jointPlacements[joint_id]
        r_parent, p_parent = rotations[parent], positions[parent]
        r_fixed = r_parent @ ca.DM(placement.rotation)
        p_fixed = p_parent + r_parent @ ca.DM(placement.translation)
        kind, axis = joint_kind_and_axis(model, joint_id)
        qi = q[model.joints[joint_id].idx_q]
        if kind == "revolute":
            rotations.append(r_fixed @ _axis_rotation(axis, qi))
            positions.append(p_fixed)
        else:
            rotations.append(r_fixed)
            positions.append(p_fixed + r_fixed @ ca.DM(axis) * qi)
    frame = model.frames[frame_id]
    joint_of_frame = frame.parentJoint
    r_frame = rotations[joint_of_frame] @ ca.DM(frame.placement.rotation)
    p_frame = positions[joint_of_frame] + rotations[joint_of_frame] @ ca.DM(
        frame.placement.translation
    )
    jac = ca.SX.zeros(6, model.nv)
    for joint_id in model.supports[joint_of_frame]:
        if joint_id == 0:
            continue
        kind, axis = joint_kind_and_axis(model, joint_id)
        # the joint axis is fixed in the child frame, at the child frame's origin
        w = rotations[joint_id] @ ca.DM(axis)
        col = model.joints[joint_id].idx_v
        if kind == "revolute":
            jac[0:3, col] = ca.cross(w, p_frame - positions[joint_id])
            jac[3:6, col] = w
        else:
            jac[0:3, col] = w
    return p_frame, r_frame, jac


def _pinocchio_casadi(model: pin.Model, frame_id: int, q: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Pinocchio's CasADi interface (conda-forge builds)."""
    import pinocchio.casadi as cpin  # noqa: PLC0415 - optional backend

    cmodel = cpin.Model(model)
    cdata = cmodel.createData()
    cpin.framesForwardKinematics(cmodel, cdata, q)
    placement = cdata.oMf[frame_id]
    jac = cpin.computeFrameJacobian(cmodel, cdata, q, frame_id, pin.LOCAL_WORLD_ALIGNED)
    return placement.translation, placement.rotation, jac


def pinocchio_casadi_available() -> bool:
    """True when ``pinocchio.casadi`` can be imported."""
    try:
        import pinocchio.casadi  # noqa: F401, PLC0415
    except ImportError:
        return False
    return True


class Kinematics:
    """CasADi SX Functions of the container frame's kinematics, built once.

    Attributes:
        fk: ``q -> (p [m], R)``, container position and rotation in the world frame.
        jacobian: ``q -> J`` (6 x nv), linear rows first, LOCAL_WORLD_ALIGNED.
        manipulability: ``q -> sqrt(det(J J^T))``.
        manipulability_gradient: ``q -> dm/dq`` by algorithmic differentiation.
        manipulability_gradient_fd: ``q -> forward-difference gradient`` (paper's eq. 9, step
            ``fd_step``).
        backend: ``"pinocchio.casadi"`` or ``"tracer"``.
    """

    def __init__(
        self, model: pin.Model, frame_id: int, backend: str | None = None, fd_step: float = 1e-6
    ) -> None:
        check_supported_joints(model)
        if backend is None:
            backend = "pinocchio.casadi" if pinocchio_casadi_available() else "tracer"
        if backend not in ("pinocchio.casadi", "tracer"):
            raise ValueError(
                f"unknown kinematics backend {backend!r}; expected 'pinocchio.casadi' or 'tracer'"
            )
        self.backend = backend
        self.nq = model.nq
        self.fd_step = fd_step
        q = ca.SX.sym("q", model.nq)
        build = _pinocchio_casadi if backend == "pinocchio.casadi" else _trace
        p, rot, jac = build(model, frame_id, q)
        m = manipulability_expression(jac)
        self.fk = ca.Function("fk", [q], [p, rot], ["q"], ["p", "R"])
        self.jacobian = ca.Function("jacobian", [q], [jac], ["q"], ["J"])
        self.manipulability = ca.Function("manipulability", [q], [m], ["q"], ["m"])
        # d sqrt(det) = d det / (2 m) is 0/0 at an exact singularity (m = 0): there the
        # gradient is taken as 0 (if_else discards the NaN branch), so a step stays finite
        grad_m = ca.if_else(m > 1e-12, ca.gradient(m, q), ca.DM.zeros(model.nq))
        self.manipulability_gradient = ca.Function(
            "manipulability_gradient", [q], [grad_m], ["q"], ["dm_dq"]
        )
        m_shifted = [
            self.manipulability(q + fd_step * ca.DM.eye(model.nq)[:, i]) for i in range(model.nq)
        ]
        grad_fd = (ca.vertcat(*m_shifted) - m) / fd_step
        self.manipulability_gradient_fd = ca.Function(
            "manipulability_gradient_fd", [q], [grad_fd], ["q"], ["dm_dq"]
        )

    def gradient(self, method: str = "ad") -> ca.Function:
        """The manipulability gradient Function: ``"ad"`` (exact) or ``"fd"`` (paper's eq. 9)."""
        if method == "ad":
            return self.manipulability_gradient
        if method == "fd":
            return self.manipulability_gradient_fd
        raise ValueError(f"unknown gradient method {method!r}; expected 'ad' or 'fd'")


def manipulability_expression(jac: ca.SX) -> ca.SX:
    """Yoshikawa's index sqrt(det(J J^T)).

    The determinant of the symmetric positive semi-definite J J^T is the product of the pivots
    of its LDL^T factorization (no pivoting needed): O(n^3) operations instead of the n!
    of cofactor expansion, which keeps the exact Hessian of m small. Pivots are clipped at
    zero against round-off, so an exactly singular configuration gives m = 0, not NaN.
    """
    A = jac @ jac.T
    n = A.shape[0]
    L = [[None] * n for _ in range(n)]
    d: list[ca.SX] = []
    for j in range(n):
        dj = A[j, j] - sum((L[j][k] ** 2 * d[k] for k in range(j)), ca.SX(0))
        dj = ca.fmax(dj, 0.0)
        d.append(dj)
        safe = ca.fmax(dj, 1e-300)
        for i in range(j + 1, n):
            off = A[i, j] - sum((L[i][k] * L[j][k] * d[k] for k in range(j)), ca.SX(0))
            L[i][j] = off / safe
    det = d[0]
    for dj in d[1:]:
        det = det * dj
    return ca.sqrt(det)
