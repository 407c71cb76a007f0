"""Plants of the closed loop (:func:`ocp_slosh.simulate.simulate`): what the joint velocity
command does to the robot.

* :class:`IdealPlant`: q_{k+1} = q_k + dt u_k (perfect velocity tracking, no dynamics).
* :class:`MujocoPlant`: the robot's URDF in MuJoCo (inertias, gravity), driven by a joint-level
  controller at ``rate`` Hz beneath the command. Its reference velocity v_ref is the command
  ramped linearly from the previous one over the control step (``reference="ramp"``, the
  default: a first-order hold, as robot drivers interpolate setpoints; a_ref = (u_k - u_{k-1})
  / dt) or held (``reference="hold"``: v_ref = u_k, a_ref = 0, a velocity step at every
  command); q_ref integrates v_ref, and tau = bias(q, qdot) + M(q) [a_ref + Kp (q_ref - q) +
  Kd (v_ref - qdot)] (gravity, Coriolis and inertia feed-forward), saturated at the joints'
  torque limits. The ramp reaches each command at the end of its step: at the samples the
  reference is the ideal plant's path half a step later, q_ref(t_k) = (q_{k-1} + q_k) / 2,
  which the tracker follows closely (measured: benchmarks/tracking.py); the held reference is
  the ideal path itself, which no arm can follow through the velocity steps. Needs the ``sim``
  extra (``pip install "ocp-slosh[sim]"``, MuJoCo).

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
REFERENCES = ("ramp", "hold")  # the MuJoCo tracker's reference between two commands
MUJOCO_OPTIONS = ("rate", "bandwidth", "reference")  # MujocoPlant's keywords
#: the joint loop's and MuJoCo's fastest rate [Hz]: 100 x the default, ~3 s of compute per
#: second simulated
MAX_RATE = 1e5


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
        rate: rate of the joint-level loop and of MuJoCo's integration [Hz], at most
            :data:`MAX_RATE`; a control step of dt seconds takes ceil(dt rate) substeps of
            equal length.
        bandwidth: natural frequency of the tracking error [rad/s] (critically damped:
            Kp = bandwidth^2, Kd = 2 bandwidth).
        reference: ``"ramp"`` (the command interpolated linearly from the previous one over
            the step, its acceleration fed forward) or ``"hold"`` (the command held: a
            velocity step at every command); see the module.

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
        reference: str = "ramp",
    ) -> None:
        if reference not in REFERENCES:
            raise ValueError(f"reference must be one of {REFERENCES}, got {reference!r}")
        mujoco = _import_mujoco()
        self.reference = reference
        self.model = mujoco_model(robot, container)
        self.data = mujoco.MjData(self.model)
        self._mujoco = mujoco
        self.robot, self.rate = robot, positive(rate, "rate")
        if self.rate > MAX_RATE:  # 1e5 Hz already takes ~6 s per 2 s run; 1e9 would take 16 h
            raise ValueError(
                f"rate must be at most {MAX_RATE:g} Hz (a {1e6 / MAX_RATE:g} us substep), got "
                f"{self.rate:g} Hz"
            )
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
        self.u_prev = np.zeros(n)  # the arm starts at rest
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
        ramp = self.reference == "ramp"
        u_prev = self.u_prev if ramp else u
        a_ref = (u - u_prev) / dt
        for i in range(steps):
            v0, v1 = u_prev + a_ref * (i * h), u_prev + a_ref * ((i + 1) * h)
            q, qd = d.qpos[idx], d.qvel[idx]
            _full_inertia(mj, m, d, M)
            if ramp:  # the tracker aims at the reference at the substep's start
                accel = a_ref + self.kp * (self.q_ref - q) + self.kd * (v0 - qd)
            else:  # the held command's reference, as before the ramp existed
                accel = self.kp * (self.q_ref + h * u - q) + self.kd * (u - qd)
            self.q_ref = self.q_ref + 0.5 * h * (v0 + v1)
            demand = d.qfrc_bias[idx] + M[self._block] @ accel
            tau = np.clip(demand, -self.effort, self.effort)
            self._excess = np.maximum(self._excess, np.abs(demand) - self.effort)
            self._saturated += np.abs(demand) > self.effort
            applied[i] = tau
            d.qfrc_applied[:] = 0.0
            d.qfrc_applied[idx] = tau
            mj.mj_step(m, d)
        self._substeps += steps
        self.u_prev = np.array(u, dtype=float)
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
    _check_shipped_arm(robot)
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


def _check_shipped_arm(robot: Robot) -> None:
    """ValueError unless ``robot``'s joints and bodies are the shipped iiwa 7's: MuJoCo loads
    the shipped URDF, so any other file called iiwa7.urdf (masses x 5, say) was simulated as
    the shipped arm while the ideal plant's torques were its own."""
    shipped = Robot.iiwa7().model
    model = robot.model
    if model.njoints != shipped.njoints:
        raise ValueError(
            f"plant='mujoco' simulates the shipped iiwa 7 ({shipped.njoints - 1} joints); robot "
            f"{robot.name!r} has {model.njoints - 1}: it is another arm of that name"
        )
    checks = (
        ("mass [kg]", lambda m, j: [m.inertias[j].mass]),
        ("centre of mass [m]", lambda m, j: m.inertias[j].lever),
        ("rotational inertia [kg m^2]", lambda m, j: m.inertias[j].inertia.flatten()),
        ("joint placement", lambda m, j: m.jointPlacements[j].homogeneous.flatten()),
        ("effort limit [Nm]", lambda m, j: [m.effortLimit[j - 1]]),
        ("velocity limit [rad/s]", lambda m, j: [m.velocityLimit[j - 1]]),
        ("position limits [rad]", lambda m, j: [m.lowerPositionLimit[j - 1],
                                                m.upperPositionLimit[j - 1]]),
    )  # fmt: skip
    for j in range(1, model.njoints):
        for what, values in checks:
            own, ship = np.asarray(values(model, j)), np.asarray(values(shipped, j))
            if not np.allclose(own, ship, rtol=1e-9, atol=1e-12):
                raise ValueError(
                    f"plant='mujoco' simulates the shipped iiwa 7, but robot {robot.name!r} "
                    f"differs from it in joint {j}'s {what} ({np.round(own, 6).tolist()} against "
                    f"{np.round(ship, 6).tolist()}): another URDF of that name; use the ideal "
                    "plant, or the shipped Robot.iiwa7()"
                )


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
    allowed = () if name == "ideal" else MUJOCO_OPTIONS
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise ValueError(f"plant {name!r} takes the options {list(allowed)}, got unknown {unknown}")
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
