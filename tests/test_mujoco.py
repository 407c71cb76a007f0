"""The MuJoCo plant (issue 16, item 3, first part): the iiwa 7 with its inertias under the
1 kHz computed-torque velocity tracker, against the ideal plant and the arm's torque limits."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import ocp_slosh as osl
from ocp_slosh.plants import MujocoPlant
from ocp_slosh.solvers import RecedingQP


def test_mujoco_plant_tracks_the_ideal_rollout_within_the_torque_limits(problem_a) -> None:
    ctl = RecedingQP(problem_a, 0.3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ideal = ctl.run()
        physical = ctl.run(plant="mujoco")
    assert physical.info["plant"] == "mujoco" and np.all(np.isfinite(physical.q))
    assert np.max(np.abs(physical.q - ideal.q)) < 0.02  # rad: tracking lag of the 30 rad/s loop
    m = osl.evaluate(physical, problem_a)
    assert m.arrival_error_mm <= 2.0
    ratio = physical.info["plant_peak_torque_ratio"]
    assert np.all(ratio <= 1.0) and ratio.max() > 0.1  # the arm works, within its limits
    print(
        f"A zeta=0.3 on MuJoCo: arrival {m.arrival_error_mm:.3f} mm, max |dq| vs ideal "
        f"{np.max(np.abs(physical.q - ideal.q)):.2e} rad, slosh {m.max_slosh_deg:.2f} / "
        f"{m.residual_slosh_deg:.2f} deg, peak |tau|/tau_max {np.round(ratio, 3).tolist()}"
    )


def test_mujoco_plant_holds_a_static_arm_against_gravity(problem_a) -> None:
    """Zero command: the tracker's gravity feed-forward keeps the arm where it is."""
    plant = MujocoPlant(problem_a.robot)
    plant.reset(problem_a.q0)
    q = problem_a.q0
    for _ in range(50):
        q = plant.advance(np.zeros(problem_a.robot.nq), problem_a.dt)
    assert np.max(np.abs(q - problem_a.q0)) < 1e-6


def test_plant_names_are_checked(problem_a) -> None:
    with pytest.raises(ValueError, match="plant must be one of"):
        osl.simulate(problem_a, RecedingQP(problem_a, 0.3), plant="gazebo")
    panda = osl.Robot.from_example_robot_data("panda")
    with pytest.raises(ValueError, match="supports the shipped iiwa7"):
        MujocoPlant(panda)
    # a rate whose run cannot end (1e9 Hz: about 16 h for A's 2 s) is refused up front
    with pytest.raises(ValueError, match=r"rate must be at most 100000 Hz .* got 1e\+09 Hz"):
        osl.simulate(problem_a, RecedingQP(problem_a, 0.3), "mujoco", plant_options={"rate": 1e9})


def test_offline_plan_replayed_on_both_plants(problem_a) -> None:
    """Issue 16: a plan an arm can follow (joint accelerations within 10 rad/s^2, from and to
    rest) tracked on MuJoCo leaves the slosh of its ideal rollout within 0.1 deg or 10 %."""
    from ocp_slosh.solvers.replay import PlanReplay

    problem = problem_a.with_options(joint_acceleration_limit=10.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plan = osl.plan_offline(problem, 0.3)
        ideal = PlanReplay(problem, plan).run()
        physical = PlanReplay(problem, plan).run(plant="mujoco")
    assert np.max(np.abs(ideal.q - plan.q)) < 1e-9  # the ideal plant reproduces the plan
    assert ideal.info["status"] == "success" and plan.info["status"] == "success"
    du = np.diff(np.vstack([np.zeros(7), plan.u, np.zeros(7)]), axis=0) / problem.dt
    assert np.max(np.abs(du)) <= 10.0 + 1e-4  # family 6, by its own finite differences
    assert np.max(np.abs(physical.q - plan.q)) < 0.02
    m, m_ideal = osl.evaluate(physical, problem), osl.evaluate(ideal, problem)
    print(
        f"A zeta=0.3, 10 rad/s^2 plan on MuJoCo: arrival {m.arrival_error_mm:.3f} mm, slosh "
        f"{m.max_slosh_deg:.3f} / {m.residual_slosh_deg:.3f} deg against the ideal "
        f"{m_ideal.max_slosh_deg:.3f} / {m_ideal.residual_slosh_deg:.3f}"
    )
    assert m.arrival_error_mm <= 2.0
    for got, want in ((m.max_slosh_deg, m_ideal.max_slosh_deg),
                      (m.residual_slosh_deg, m_ideal.residual_slosh_deg)):  # fmt: skip
        assert abs(got - want) <= max(0.1, 0.1 * want)
    assert np.all(physical.info["plant_peak_torque_ratio"] <= 1.0)
    with pytest.raises(ValueError, match="plan must be"):
        PlanReplay(problem, plan.q)


def test_ramp_drive_follows_the_first_order_hold_of_the_commands(problem_a) -> None:
    """The drive ramps each command over its step: at the samples the arm is where the
    linear interpolation of the commands puts it, q_k + dt (u_{k-1} + u_k) / 2 (closed form),
    moving at the command; the held drive lags a velocity step instead."""
    n, dt = problem_a.robot.nq, problem_a.dt
    k = np.arange(60)
    commands = 0.3 * np.sin(2 * np.pi * 1.5 * k * dt)[:, None] * np.linspace(1, 0.4, n)
    for drive in ("ramp", "hold"):
        plant = MujocoPlant(problem_a.robot, problem_a.container, reference=drive)
        plant.reset(problem_a.q0)
        expected, previous, worst = problem_a.q0.copy(), np.zeros(n), 0.0
        for u in commands:
            q = plant.advance(u, dt)
            expected = expected + dt * (0.5 * (previous + u) if drive == "ramp" else u)
            previous = u
            worst = max(worst, float(np.max(np.abs(q - expected))))
        if drive == "ramp":
            assert worst < 2e-4
            assert np.max(np.abs(plant.data.qvel[:n] - commands[-1])) < 2e-3
        else:
            assert worst > 5 * 2e-4  # the velocity steps it cannot follow
    with pytest.raises(ValueError, match="reference must be one of"):
        MujocoPlant(problem_a.robot, reference="cubic")
    with pytest.raises(ValueError, match="takes the options"):
        osl.simulate(problem_a, RecedingQP(problem_a, 0.3), plant_options={"rate": 2000.0})
    with pytest.raises(ValueError, match="unknown"):
        osl.simulate(
            problem_a, RecedingQP(problem_a, 0.3), plant="mujoco", plant_options={"gains": 1}
        )


def test_mujoco_model_carries_the_payload_of_pinocchio(iiwa, problem_a) -> None:
    """Two engines, one robot and payload: MuJoCo's inverse dynamics (gravity at rest, then
    with random velocities and accelerations) equal Pinocchio's RNEA of ``with_payload``."""
    import mujoco
    import pinocchio as pin

    from ocp_slosh.dynamics import loaded_robot
    from ocp_slosh.plants import mujoco_joint_index, mujoco_model

    c = problem_a.container
    model, bare = mujoco_model(iiwa, c), mujoco_model(iiwa, None)
    loaded = loaded_robot(iiwa, c)
    pin_mass = sum(loaded.model.inertias[j].mass for j in range(1, loaded.model.njoints))
    assert model.body_mass.sum() == pytest.approx(pin_mass, abs=1e-12)  # the moving links
    assert model.body_mass.sum() - bare.body_mass.sum() == pytest.approx(c.payload_mass)
    data, data0 = mujoco.MjData(model), mujoco.MjData(bare)
    idx, pdata = mujoco_joint_index(model, iiwa), loaded.model.createData()
    rng = np.random.default_rng(3)
    for q in iiwa.random_configurations(4, seed=7, margin=0.05):
        data.qpos[idx], data0.qpos[idx], data.qvel[:] = q, q, 0.0
        mujoco.mj_forward(model, data)
        mujoco.mj_forward(bare, data0)
        gravity = pin.rnea(loaded.model, pdata, q, np.zeros(7), np.zeros(7))
        assert np.max(np.abs(data.qfrc_bias[idx] - gravity)) < 1e-6
        assert np.max(np.abs(data0.qfrc_bias[idx] - gravity)) > 0.05  # the payload matters
        v, a = rng.normal(size=7), rng.normal(size=7)
        data.qvel[idx], data.qacc[idx] = v, a
        mujoco.mj_inverse(model, data)
        tau = pin.rnea(loaded.model, pdata, q, v, a)
        assert np.max(np.abs(data.qfrc_inverse[idx] - tau)) < 1e-6


def test_a_plan_beyond_the_torque_limits_is_flagged_and_saturates_on_mujoco(
    problem_a, tmp_path
) -> None:
    """A's motion in 0.5 s (issue 16): the plan needs more torque than three joints have; RNEA
    flags it, and MuJoCo's tracker saturates on the same joints, which the status and the
    tracking figure show."""
    from ocp_slosh.plot_tracking import plot_tracking, tracking_data
    from ocp_slosh.solvers.replay import PlanReplay

    p = problem_a
    fast = osl.Problem(p.robot, p.q0, p.displacement, t_f=0.5, dt=p.dt, container=p.container,
                       options=p.options, name="A in 0.5 s")  # fmt: skip
    plan = osl.run_receding(fast, 0.3, warn=False)
    over = np.array(osl.evaluate(plan, fast).peak_torque_ratio) > 1.0
    assert plan.info["status"] == "torque_violated" and over.any() and not over.all()
    tracked = PlanReplay(fast, plan).run(plant="mujoco", warn=False)
    info, limit = tracked.info, p.robot.effort_limit
    assert info["status"] == "torque_violated" and info["plant_torque_excess"] > 0
    saturated = np.asarray(info["plant_saturated_substeps"]) > 0
    assert np.array_equal(saturated, over)  # the joints RNEA flags are the ones that saturate
    tau = np.asarray(info["plant_torque"])
    assert tau.shape == (fast.N, 7) and np.all(np.abs(tau) <= limit + 1e-9)
    assert np.allclose(np.abs(tau[:, saturated]).max(axis=0), limit[saturated])  # clipped there
    u, vmax = np.asarray(info["command"]), p.robot.velocity_limit
    assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= vmax + 1e-12)
    assert np.array_equal(tracking_data(tracked, fast).saturated.any(axis=0), saturated)
    path = plot_tracking(tracked, fast, tmp_path / "tracking.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_another_urdf_named_iiwa7_is_not_simulated_as_the_shipped_arm(tmp_path) -> None:
    """MuJoCo loads the shipped URDF: a file of that name with every mass x 5 was simulated as
    the shipped arm (torque ratios 0.30 / 0.38 on MuJoCo against the ideal plant's RNEA 1.47 /
    1.96). It is refused, naming the first difference; the shipped arm's copy is accepted."""
    import importlib.resources  # noqa: PLC0415
    import re  # noqa: PLC0415

    from ocp_slosh.plants import mujoco_model  # noqa: PLC0415

    text = (importlib.resources.files("ocp_slosh") / "data" / "iiwa7.urdf").read_text()
    (tmp_path / "same").mkdir()
    (tmp_path / "same" / "iiwa7.urdf").write_text(text)
    mujoco_model(osl.Robot.from_urdf(tmp_path / "same" / "iiwa7.urdf", "flange"))
    heavier = re.sub(
        r'mass value="([0-9.eE+-]+)"', lambda m: f'mass value="{5 * float(m.group(1))!r}"', text
    )
    (tmp_path / "iiwa7.urdf").write_text(heavier)
    robot = osl.Robot.from_urdf(tmp_path / "iiwa7.urdf", "flange")
    shipped = osl.Robot.iiwa7().model.inertias[1].mass
    assert robot.model.inertias[1].mass == pytest.approx(5 * shipped)
    with pytest.raises(ValueError, match=r"differs from it in joint 1's mass \[kg\]"):
        mujoco_model(robot)
