"""Plants of the closed loop (:func:`ocp_slosh.simulate.simulate`): what the joint velocity
command does to the robot.

* :class:`IdealPlant`: q_{k+1} = q_k + dt u_k (perfect velocity tracking, no dynamics).
* :class:`MujocoPlant`: the robot's URDF in MuJoCo (inertias, gravity), driven by a joint-level
  controller at ``rate`` Hz beneath the command: the reference q_ref integrates the commanded
  velocity, and tau = bias(q, qdot) + M(q) [Kp (q_ref - q) + Kd (u - qdot)] (gravity, Coriolis
  and inertia feed-forward), saturated at the joints' torque limits. Needs the ``sim`` extra
  (``pip install "ocp-slosh[sim]"``, MuJoCo).

Units SI (rad, rad/s, Nm). A plant has ``reset(q0)``, ``advance(u, dt) -> q`` (the true joint
positions after one control step), ``peak_torque_ratio`` (MuJoCo: max |tau|/tau_max per joint)
and ``record() -> dict``, its entries of ``traj.info``.
"""

from __future__ import annotations

import importlib.resources
from typing import TYPE_CHECKING, Any

import numpy as np

from .robot import Robot
from .validation import positive

if TYPE_CHECKING:
    from .container import Container

PLANTS = ("ideal", "mujoco")


class IdealPlant:
    """q_{k+1} = q_k + dt u_k."""

    name = "ideal"

    def __init__(self, robot: Robot) -> None:
        self.robot = robot
        self.q = np.zeros(robot.nq)
        self.peak_torque_ratio: np.ndarray | None = None

    def record(self) -> dict[str, Any]:
        """The plant's entries of ``traj.info``: ``plant_peak_torque_ratio`` None (no torques)."""
        return {"plant_peak_torque_ratio": None}

    def reset(self, q0: np.ndarray) -> None:
        self.q = np.array(q0, dtype=float)

    def advance(self, u: np.ndarray, dt: float) -> np.ndarray:
        self.q = self.q + dt * np.asarray(u, dtype=float)
        return self.q.copy()


class MujocoPlant:
    """The shipped iiwa 7 in MuJoCo under a computed-torque velocity tracker (see the module).

    Args:
        robot: the robot (the shipped iiwa 7: its URDF carries the inertias and torque limits).
        container: the container whose glass and liquid the arm carries (a point mass, see
            :func:`mujoco_model`); None: the bare arm.
        rate: rate of the joint-level loop and of MuJoCo's integration [Hz]; a control step of
            dt seconds takes ceil(dt rate) substeps of equal length.
        bandwidth: natural frequency of the tracking error [rad/s] (critically damped:
            Kp = bandwidth^2, Kd = 2 bandwidth).

    Records per control step (:meth:`record`): the applied torque of the substep with the
    largest |tau| per joint (signed) [Nm], how many substeps clipped each joint at its limit,
    and the largest excess of the demanded torque over the limit [Nm].
    """

    name = "mujoco"

    def __init__(
        self,
        robot: Robot,
        container: Container | None = None,
        rate: float = 1000.0,
        bandwidth: float = 30.0,
    ) -> None:
        mujoco = _import_mujoco()
        self.model = mujoco_model(robot, container)
        self.data = mujoco.MjData(self.model)
        self._mujoco = mujoco
        self.robot, self.rate = robot, positive(rate, "rate")
        bandwidth = positive(bandwidth, "bandwidth")
        self.kp, self.kd = bandwidth**2, 2.0 * bandwidth
        self._index = mujoco_joint_index(self.model, robot)
        self.effort = np.asarray(robot.effort_limit, dtype=float)
        self._M = np.zeros((self.model.nv, self.model.nv))  # dense inertia, filled per substep
        self._block = np.ix_(self._index, self._index)
        self.reset(np.zeros(robot.nq))

    def reset(self, q0: np.ndarray) -> None:
        self._mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self._index] = q0
        self.data.qvel[:] = 0.0
        self._mujoco.mj_forward(self.model, self.data)
        self.q_ref = np.array(q0, dtype=float)
        n = self.robot.nq
        self.peak_torque_ratio = np.zeros(n)
        self._torques: list[np.ndarray] = []
        self._saturated = np.zeros(n, dtype=int)
        self._substeps = 0
        self._excess = np.zeros(n)

    def advance(self, u: np.ndarray, dt: float) -> np.ndarray:
        m, d, mj = self.model, self.data, self._mujoco
        steps = max(1, int(np.ceil(dt * self.rate - 1e-9)))
        h = dt / steps
        m.opt.timestep = h
        M, idx = self._M, self._index
        applied = np.zeros((steps, len(idx)))
        for i in range(steps):
            self.q_ref = self.q_ref + h * u
            q, qd = d.qpos[idx], d.qvel[idx]
            _full_inertia(mj, m, d, M)
            accel = self.kp * (self.q_ref - q) + self.kd * (u - qd)
            demand = d.qfrc_bias[idx] + M[self._block] @ accel
            tau = np.clip(demand, -self.effort, self.effort)
            self._excess = np.maximum(self._excess, np.abs(demand) - self.effort)
            self._saturated += np.abs(demand) > self.effort
            applied[i] = tau
            d.qfrc_applied[:] = 0.0
            d.qfrc_applied[idx] = tau
            mj.mj_step(m, d)
        self._substeps += steps
        peak = applied[np.argmax(np.abs(applied), axis=0), np.arange(len(idx))]
        self._torques.append(peak)
        self.peak_torque_ratio = np.maximum(self.peak_torque_ratio, np.abs(peak) / self.effort)
        return d.qpos[idx].copy()

    def record(self) -> dict[str, Any]:
        """The plant's entries of ``traj.info`` for the steps since :meth:`reset`:
        ``plant_torque`` (N, n) [Nm], ``plant_peak_torque_ratio`` (n,),
        ``plant_saturated_substeps`` (n,) of ``plant_substeps``, and
        ``plant_torque_excess`` [Nm]: the largest demanded |tau| beyond a limit (0: never
        saturated)."""
        n = self.robot.nq
        return {
            "plant_torque": np.array(self._torques).reshape(-1, n),
            "plant_peak_torque_ratio": self.peak_torque_ratio.copy(),
            "plant_saturated_substeps": self._saturated.copy(),
            "plant_substeps": self._substeps,
            "plant_torque_excess": float(max(0.0, self._excess.max())),
        }


def mujoco_model(robot: Robot, container: Container | None = None) -> Any:
    """The shipped iiwa 7 URDF as a MuJoCo model, carrying ``container``'s payload.

    The payload is :meth:`Robot.with_payload`'s: a point mass ``container.payload_mass`` [kg]
    half the fill height below the container frame's origin along its z-axis, no rotational
    inertia, fixed to the link of the joint the container frame hangs on (MuJoCo merges it
    into that link). MuJoCo's dynamics then equal Pinocchio's model of
    :func:`ocp_slosh.dynamics.loaded_robot` (tested to round-off)."""
    mujoco = _import_mujoco()
    if robot.name != "iiwa7":
        raise ValueError(
            f"plant='mujoco' supports the shipped iiwa7 (its URDF has the inertias and "
            f"torque limits), got robot {robot.name!r}"
        )
    urdf = importlib.resources.files("ocp_slosh") / "data" / "iiwa7.urdf"
    with importlib.resources.as_file(urdf) as path:
        spec = mujoco.MjSpec.from_file(str(path))
    if container is not None and container.payload_mass > 0:
        frame = robot.model.frames[robot.frame_id]
        link = spec.joint(robot.model.names[frame.parentJoint]).parent
        com = frame.placement.act(np.array([0.0, 0.0, -0.5 * container.fill_height]))
        link.add_body(
            name="payload",
            pos=com,
            mass=container.payload_mass,
            ipos=[0.0, 0.0, 0.0],  # MjSpec's default is unset (NaN): the mass at the body's origin
            inertia=[0.0, 0.0, 0.0],
            explicitinertial=True,
        )
    return spec.compile()


def mujoco_joint_index(model: Any, robot: Robot) -> np.ndarray:
    """MuJoCo's qpos (= qvel: hinge joints) address of each of ``robot``'s joints."""
    names = [robot.model.names[j] for j in range(1, robot.model.njoints)]
    return np.array([model.joint(nm).qposadr[0] for nm in names])


def _full_inertia(mujoco: Any, m: Any, d: Any, out: np.ndarray) -> None:
    """The dense joint-space inertia matrix into ``out`` (MuJoCo 4: mj_fullM(m, d, out);
    MuJoCo 3: mj_fullM(m, out, d.qM))."""
    if hasattr(d, "qM"):
        mujoco.mj_fullM(m, out, d.qM)
    else:
        mujoco.mj_fullM(m, d, out)


def make_plant(
    name: str, robot: Robot, container: Container | None = None, **options: Any
) -> IdealPlant | MujocoPlant:
    """The plant called ``name`` ("ideal" or "mujoco") for ``robot`` carrying ``container``."""
    if name not in PLANTS:
        raise ValueError(f"plant must be one of {PLANTS}, got {name!r}")
    if name == "ideal":
        return IdealPlant(robot)
    return MujocoPlant(robot, container, **options)


def _import_mujoco() -> Any:
    try:
        import mujoco  # noqa: PLC0415 - optional extra
    except ImportError as err:
        raise ImportError(
            "plant='mujoco' needs MuJoCo: pip install \"ocp-slosh[sim]\" (or pip install mujoco)"
        ) from err
    return mujoco
