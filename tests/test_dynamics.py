"""Dynamics of the iiwa 7 (issue 16): the shipped URDF's inertias against the source
description rebuilt by hand, gravity torques, and the torque family of ``evaluate``.

The source (lbr-stack/lbr_fri_ros2_stack, iiwa7_description.xacro, as tabulated in
/work/shared/data/iiwa7_dynamics.md) places its link frames elsewhere along the joint axes
than the project's URDF; its model is built here joint by joint from its own origins, axes and
table, so every comparison checks the re-expression of the centres of mass.
"""

from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest

import ocp_slosh as osl
from ocp_slosh.contract import TOLERANCES, judge
from ocp_slosh.dynamics import joint_derivatives, joint_torques, torque_summary

G = 9.81
#: link: (mass [kg], COM in the source's link frame [m], (ixx, ixy, ixz, iyy, iyz, izz))
TABLE = [
    (4.855658, (-0.012857, 0, 0.069964), (0.017839, 0, 0.000781, 0.022294, 0, 0.021334)),
    (3.394011, (0, -0.034819, 0.123299), (0.021383, 0, 0, 0.020403, 0.003797, 0.007563)),
    (4.031991, (0, 0.039793, 0.086944), (0.031697, 0, 0, 0.03008, 0.005889, 0.009666)),
    (3.394011, (0, 0.034819, 0.123299), (0.021383, 0, 0, 0.020403, -0.003797, 0.007563)),
    (4.031989, (0, -0.039793, 0.086944), (0.031695, 0, 0, 0.030079, -0.005889, 0.009665)),
    (1.529239, (0, -0.029824, 0.076267), (0.008485, 0, 0, 0.007136, 0.002806, 0.003848)),
    (2.403626, (0, 0.07102, 0.00495), (0.007067, 0, 0, 0.006804, 0.000311, 0.004629)),
    (0.259474, (3e-6, -2e-6, 0.013782), (0.000171, 0, 0, 0.000171, 0, 0.000299)),
]
#: the source's joint origins A1..A7 (parent link frame, rpy zero) and axes at q = 0
ORIGINS = [
    (0, 0, 0.1475),
    (0, -0.0105, 0.1925),
    (0, 0.0105, 0.2075),
    (0, 0.0105, 0.1925),
    (0, -0.0105, 0.2075),
    (0, -0.0707, 0.1925),
    (0, 0.0707, 0.091),
]
AXES = [(0, 0, 1), (0, 1, 0), (0, 0, 1), (0, -1, 0), (0, 0, 1), (0, 1, 0), (0, 0, 1)]
SOURCE_FLANGE = 0.035  # link_ee above link 7 in the source


def _inertia(mass: float, com, moments) -> pin.Inertia:
    ixx, ixy, ixz, iyy, iyz, izz = moments
    inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    return pin.Inertia(mass, np.array(com, dtype=float), inertia)


def _joint(axis) -> pin.JointModel:
    return {
        (0, 0, 1): pin.JointModelRZ,
        (0, 1, 0): pin.JointModelRY,
    }.get(axis, lambda: pin.JointModelRevoluteUnaligned(np.array(axis, dtype=float)))()


@pytest.fixture(scope="module")
def source() -> tuple[pin.Model, int]:
    """The source description as a Pinocchio model (and the id of its flange frame)."""
    model = pin.Model()
    model.gravity.linear = np.array([0.0, 0.0, -G])
    model.appendBodyToJoint(0, _inertia(*TABLE[0]), pin.SE3.Identity())
    parent = 0
    for i, (origin, axis) in enumerate(zip(ORIGINS, AXES, strict=True), start=1):
        placement = pin.SE3(np.eye(3), np.array(origin, dtype=float))
        parent = model.addJoint(parent, _joint(axis), placement, f"A{i}")
        model.appendBodyToJoint(parent, _inertia(*TABLE[i]), pin.SE3.Identity())
    flange = pin.SE3(np.eye(3), np.array([0.0, 0.0, SOURCE_FLANGE]))
    fid = model.addFrame(pin.Frame("link_ee", parent, 0, flange, pin.FrameType.OP_FRAME))
    return model, fid


def _configurations(iiwa: osl.Robot) -> np.ndarray:
    horizontal = np.zeros(7)
    horizontal[1] = np.pi / 2
    return np.vstack([np.zeros(7), horizontal, iiwa.random_configurations(5, seed=16)])


def test_total_mass_is_the_tables(iiwa) -> None:
    total = sum(inertia.mass for inertia in iiwa.model.inertias)  # the base link included
    assert total == pytest.approx(23.9, abs=1e-5)
    assert total == pytest.approx(sum(m for m, _, _ in TABLE), abs=1e-12)
    assert iiwa.effort_limit.tolist() == [176, 176, 110, 110, 110, 40, 40]


def test_source_model_has_the_same_kinematics(iiwa, source) -> None:
    model, fid = source
    data = model.createData()
    flange = iiwa.model.getFrameId("flange")
    for q in _configurations(iiwa):
        pin.framesForwardKinematics(model, data, q)
        pin.framesForwardKinematics(iiwa.model, iiwa.data, q)
        assert np.allclose(data.oMf[fid].homogeneous, iiwa.data.oMf[flange].homogeneous, atol=1e-12)


def test_centre_of_mass_matches_the_source(iiwa, source) -> None:
    model, _ = source
    data = model.createData()
    worst = 0.0
    for q in _configurations(iiwa):
        ours = pin.centerOfMass(iiwa.model, iiwa.data, q).copy()
        worst = max(worst, float(np.linalg.norm(ours - pin.centerOfMass(model, data, q))))
    print(f"centre of mass vs the source: worst {worst:.2e} m over 7 configurations")
    assert worst < 1e-9


def test_gravity_torques(iiwa, source) -> None:
    model, _ = source
    data = model.createData()
    for q in _configurations(iiwa):
        ours = pin.computeGeneralizedGravity(iiwa.model, iiwa.data, q)
        assert np.allclose(ours, pin.computeGeneralizedGravity(model, data, q), atol=1e-9)
    upright = pin.computeGeneralizedGravity(iiwa.model, iiwa.data, np.zeros(7)).copy()
    print("gravity torques at q = 0 [Nm]:", np.array2string(upright, precision=6))
    assert np.max(np.abs(upright)) < 1e-4  # vertical arm: no lever about any axis
    q = np.zeros(7)
    q[1] = np.pi / 2  # the arm along +x, horizontal from joint 2 on
    flat = pin.computeGeneralizedGravity(iiwa.model, iiwa.data, q).copy()
    print("gravity torques at q2 = 90 deg [Nm]:", np.array2string(flat, precision=4))
    # closed form: the static moment of links 2..7 about joint 2 (source frames at q = 0:
    # each COM's height above joint 2 becomes its horizontal lever)
    origins = np.cumsum(np.array(ORIGINS, dtype=float), axis=0)
    joint2 = origins[1, 2]
    moment = sum(
        TABLE[i][0] * G * (origins[i - 1, 2] + TABLE[i][1][2] - joint2) for i in (2, 3, 4, 5, 6, 7)
    )
    assert flat[1] == pytest.approx(-moment, abs=1e-9)
    assert abs(flat[1]) < iiwa.effort_limit[1]


def test_payload_is_the_glass_and_its_water(iiwa) -> None:
    c = osl.Container()
    assert c.liquid_mass == pytest.approx(1000 * np.pi * 0.035**2 * 0.05)  # 0.192 kg
    assert c.payload_mass == pytest.approx(0.15 + c.liquid_mass)
    loaded = iiwa.with_payload(c.payload_mass, -c.fill_height / 2)
    masses = [sum(i.mass for i in r.model.inertias) for r in (iiwa, loaded)]
    assert masses[1] - masses[0] == pytest.approx(c.payload_mass, abs=1e-12)
    q = iiwa.random_configurations(3, seed=1)
    for qk in q:
        assert np.allclose(loaded.fk(qk)[0], iiwa.fk(qk)[0], atol=1e-15)  # kinematics kept
    flat = np.zeros(7)
    flat[1] = np.pi / 2
    x_glass = iiwa.fk(flat)[0][0] - c.fill_height / 2  # the liquid's centre, on the x-axis
    tau = [
        pin.computeGeneralizedGravity(r.model, r.model.createData(), flat)[1]
        for r in (iiwa, loaded)
    ]
    assert tau[1] - tau[0] == pytest.approx(-c.payload_mass * G * x_glass, abs=1e-9)


def test_online_plan_is_within_torque_limits_and_four_times_faster_is_not(
    problem_a, rollouts, iiwa
) -> None:
    traj = rollouts.get(problem_a, 0.3)
    m = osl.evaluate(traj, problem_a)
    print("A, zeta 0.3: peak |tau|/tau_max per joint", np.round(m.peak_torque_ratio, 3))
    assert m.violations["torque"] == 0.0 and 0 < m.torque_margin < 1
    assert m.torque_margin == pytest.approx(1 - max(m.peak_torque_ratio))
    # one sample recomputed directly: the central differences of the held velocity
    k, dt = 57, problem_a.dt
    c = problem_a.container
    loaded = iiwa.with_payload(c.payload_mass, -c.fill_height / 2)
    qd = (traj.u[k - 1] + traj.u[k]) / 2
    qdd = (traj.u[k] - traj.u[k - 1]) / dt
    tau = pin.rnea(loaded.model, loaded.model.createData(), traj.q[k], qd, qdd)
    v, a = joint_derivatives(traj.u, dt)
    assert np.allclose(v[k], qd) and np.allclose(a[k], qdd)
    assert np.allclose(joint_torques(iiwa, traj.q, traj.u, dt, c)[k], tau, atol=1e-9)
    # the same path in 0.5 s: velocities x4, accelerations x16 (joint 1's torque is inertial,
    # 0.23 of its limit in 2 s: the torque family is first violated near 2.1x faster)
    fast_problem = osl.Problem(
        problem_a.robot,
        problem_a.q0,
        problem_a.displacement,
        t_f=problem_a.t_f / 4,
        dt=dt / 4,
        container=c,
        options=problem_a.options,
        name="A in 0.5 s",
    )
    fast = osl.Trajectory.from_joints(iiwa, traj.t / 4, traj.q)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mf = osl.evaluate(fast, fast_problem)
    print("A in 0.5 s: peak |tau|/tau_max per joint", np.round(mf.peak_torque_ratio, 3))
    assert mf.status == "torque_violated" and mf.torque_margin < 0
    assert max(mf.peak_torque_ratio) > 1


def test_robot_without_effort_limits_has_no_torque_family(iiwa) -> None:
    model = pin.Model(iiwa.model)
    model.effortLimit = np.zeros(7)
    free = osl.Robot(model, "flange", None, name="no limits")
    q = np.linspace(np.zeros(7), np.full(7, 0.5), 11)
    s = torque_summary(free, q, np.diff(q, axis=0) / 0.1, 0.1)
    assert s.violation == 0.0 and np.isnan(s.margin) and np.all(np.isnan(s.ratio))
    assert np.all(s.peak > 0)


def test_torque_violation_is_located_and_a_start_in_one_step_explained(problem_a, iiwa) -> None:
    """The base joint set turning at v in the first step from rest, then slowed down over
    100 steps: rotating about the vertical base axis, its torque is the inertial M_11 v / dt
    at t_0 (Pinocchio's CRBA, with the payload), the largest excess over a limit anywhere."""
    dt, N, v = problem_a.dt, problem_a.N, 3.0
    u = np.zeros((N, 7))
    u[:50, 0] = v
    u[50:150, 0] = np.linspace(v, 0.0, 102)[1:-1]
    q = problem_a.q0 + np.vstack([np.zeros(7), np.cumsum(u, axis=0) * dt])
    traj = osl.Trajectory.from_joints(iiwa, problem_a.grid.t, q)
    c = problem_a.container
    loaded = iiwa.with_payload(c.payload_mass, -c.fill_height / 2)
    m11 = pin.crba(loaded.model, loaded.model.createData(), problem_a.q0)[0, 0]
    s = torque_summary(iiwa, traj.q, traj.u, dt, c)
    print(f"M_11 = {m11:.4f} kg m^2: tau_1(t_0) = {m11 * v / dt:.1f} Nm")
    assert (s.worst_sample, s.worst_joint) == (0, 0)
    assert s.violation == pytest.approx(m11 * v / dt - iiwa.effort_limit[0], rel=1e-9)
    where = osl.metrics.torque_details(traj, problem_a, s)["torque"]
    assert where.startswith("at t = 0 s, joint 1 (joint 1 starts from rest within one step")
    limited = problem_a.with_options(joint_acceleration_limit=10.0)
    assert osl.metrics.torque_details(traj, limited, s) == {"torque": "at t = 0 s, joint 1"}
    verdict = judge(
        dict.fromkeys(TOLERANCES, 0.0) | {"torque": s.violation}, 0.0, details={"torque": where}
    )
    assert verdict.status == "torque_violated" and where in verdict.message


def test_torque_violation_at_the_stop_and_on_a_robot_with_some_limits(problem_a, iiwa) -> None:
    """The same motion reversed in time (slowed up over 100 steps, stopped within the last):
    the excess is at t_N, where joint 1 comes to rest; on a copy of the arm whose joint 1 has
    no limit, the largest excess is over the limited joints only (brute force over the RNEA
    torques), the indices those of the full arm."""
    dt, N, v = problem_a.dt, problem_a.N, 3.0
    u = np.zeros((N, 7))
    u[-50:, 0] = v
    u[-150:-50, 0] = np.linspace(0.0, v, 102)[1:-1]
    q = problem_a.q0 + np.vstack([np.zeros(7), np.cumsum(u, axis=0) * dt])
    traj = osl.Trajectory.from_joints(iiwa, problem_a.grid.t, q)
    c = problem_a.container
    s = torque_summary(iiwa, traj.q, traj.u, dt, c)
    assert (s.worst_sample, s.worst_joint) == (N, 0)
    where = osl.metrics.torque_details(traj, problem_a, s)["torque"]
    assert where.startswith(f"at t = {N * dt:.3g} s, joint 1 (joint 1 comes to rest within one")
    model = pin.Model(iiwa.model)
    limits = np.array(model.effortLimit)
    limits[0] = 0.0  # joint 1 unlimited
    model.effortLimit = limits
    partial = osl.Robot(model, iiwa.flange_frame, iiwa.container_offset, name="joint 1 unlimited")
    sp = torque_summary(partial, traj.q, traj.u, dt, c)
    tau = np.abs(joint_torques(partial, traj.q, traj.u, dt, c))
    excess = np.where(limits > 0, tau - np.where(limits > 0, limits, 1.0), -np.inf)
    k, j = np.unravel_index(np.argmax(excess), excess.shape)
    assert (sp.worst_sample, sp.worst_joint) == (k, j) and j != 0
    assert sp.violation == pytest.approx(max(0.0, excess[k, j]), abs=1e-12)
