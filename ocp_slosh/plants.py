"""Plants of the closed loop (:func:`ocp_slosh.simulate.simulate`): what the joint velocity
command does to the robot.

* :class:`IdealPlant`: q_{k+1} = q_k + dt u_k (perfect velocity tracking, no dynamics).
* :class:`MujocoPlant`: the robot's URDF in MuJoCo (inertias, gravity), driven by a joint-level
  controller at ``rate`` Hz beneath the command: the reference q_ref integrates the commanded
  velocity, and tau = bias(q, qdot) + M(q) [Kp (q_ref - q) + Kd (u - qdot)] (gravity, Coriolis
  and inertia feed-forward), saturated at the joints' torque limits. Needs the ``sim`` extra
  (``pip install "ocp-slosh[sim]"``, MuJoCo).

Units SI (rad, rad/s, Nm). A plant has ``reset(q0)``, ``advance(u, dt) -> q`` (the true joint
positions after one control step) and ``peak_torque_ratio`` (MuJoCo: max |tau|/tau_max per joint).
"""

from __future__ import annotations

import importlib.resources
from typing import Any

import numpy as np

from .robot import Robot

PLANTS = ("ideal", "mujoco")


class IdealPlant:
    """q_{k+1} = q_k + dt u_k."""

    name = "ideal"

    def __init__(self, robot: Robot) -> None:
        self.robot = robot
        self.q = np.zeros(robot.nq)
        self.peak_torque_ratio: np.ndarray | None = None

    def reset(self, q0: np.ndarray) -> None:
        self.q = np.array(q0, dtype=float)

    def advance(self, u: np.ndarray, dt: float) -> np.ndarray:
        self.q = self.q + dt * np.asarray(u, dtype=float)
        return self.q.copy()


class MujocoPlant:
    """The shipped iiwa 7 in MuJoCo under a computed-torque velocity tracker (see the module).

    Args:
        robot: the robot (the shipped iiwa 7: its URDF carries the inertias and torque limits).
        rate: rate of the joint-level loop and of MuJoCo's integration [Hz].
        bandwidth: natural frequency of the tracking error [rad/s] (critically damped:
            Kp = bandwidth^2, Kd = 2 bandwidth).
    """

    name = "mujoco"

    def __init__(self, robot: Robot, rate: float = 1000.0, bandwidth: float = 30.0) -> None:
        mujoco = _import_mujoco()
        if robot.name != "iiwa7":
            raise ValueError(
                f"plant='mujoco' supports the shipped iiwa7 (its URDF has the inertias and "
                f"torque limits), got robot {robot.name!r}"
            )
        urdf = importlib.resources.files("ocp_slosh") / "data" / "iiwa7.urdf"
        with importlib.resources.as_file(urdf) as path:
            self.model = mujoco.MjModel.from_xml_path(str(path))
        self.model.opt.timestep = 1.0 / float(rate)
        self.data = mujoco.MjData(self.model)
        self._mujoco = mujoco
        self.robot, self.rate = robot, float(rate)
        self.kp, self.kd = bandwidth**2, 2.0 * bandwidth
        names = [robot.model.names[j] for j in range(1, robot.model.njoints)]
        self._index = np.array([self.model.joint(nm).qposadr[0] for nm in names])
        self.effort = np.asarray(robot.effort_limit, dtype=float)
        self._M = np.zeros((self.model.nv, self.model.nv))  # dense inertia, filled per substep
        self._block = np.ix_(self._index, self._index)
        self.peak_torque_ratio = np.zeros(robot.nq)

    def reset(self, q0: np.ndarray) -> None:
        self._mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self._index] = q0
        self.data.qvel[:] = 0.0
        self._mujoco.mj_forward(self.model, self.data)
        self.q_ref = np.array(q0, dtype=float)
        self.peak_torque_ratio = np.zeros(self.robot.nq)

    def advance(self, u: np.ndarray, dt: float) -> np.ndarray:
        m, d, mj = self.model, self.data, self._mujoco
        steps = max(1, round(dt * self.rate))
        h = dt / steps
        M, idx = self._M, self._index
        for _ in range(steps):
            self.q_ref = self.q_ref + h * u
            q, qd = d.qpos[idx], d.qvel[idx]
            _full_inertia(mj, m, d, M)
            accel = self.kp * (self.q_ref - q) + self.kd * (u - qd)
            tau = d.qfrc_bias[idx] + M[self._block] @ accel
            tau = np.clip(tau, -self.effort, self.effort)
            self.peak_torque_ratio = np.maximum(self.peak_torque_ratio, np.abs(tau) / self.effort)
            d.qfrc_applied[:] = 0.0
            d.qfrc_applied[idx] = tau
            mj.mj_step(m, d)
        return d.qpos[idx].copy()


def _full_inertia(mujoco: Any, m: Any, d: Any, out: np.ndarray) -> None:
    """The dense joint-space inertia matrix into ``out`` (MuJoCo 4: mj_fullM(m, d, out);
    MuJoCo 3: mj_fullM(m, out, d.qM))."""
    if hasattr(d, "qM"):
        mujoco.mj_fullM(m, out, d.qM)
    else:
        mujoco.mj_fullM(m, d, out)


def make_plant(name: str, robot: Robot, **options: Any) -> IdealPlant | MujocoPlant:
    """The plant called ``name`` ("ideal" or "mujoco") for ``robot``."""
    if name not in PLANTS:
        raise ValueError(f"plant must be one of {PLANTS}, got {name!r}")
    if name == "ideal":
        return IdealPlant(robot)
    return MujocoPlant(robot, **options)


def _import_mujoco() -> Any:
    try:
        import mujoco  # noqa: PLC0415 - optional extra
    except ImportError as err:
        raise ImportError(
            "plant='mujoco' needs MuJoCo: pip install \"ocp-slosh[sim]\" (or pip install mujoco)"
        ) from err
    return mujoco
