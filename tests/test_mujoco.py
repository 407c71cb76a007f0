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


def test_offline_plan_replayed_on_both_plants(problem_a) -> None:
    from ocp_slosh.solvers.replay import PlanReplay

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plan = osl.plan_offline(problem_a, 0.3)
        ideal = PlanReplay(problem_a, plan).run()
        physical = PlanReplay(problem_a, plan).run(plant="mujoco")
    assert np.max(np.abs(ideal.q - plan.q)) < 1e-9  # the ideal plant reproduces the plan
    assert ideal.info["status"] == "success"
    assert np.max(np.abs(physical.q - plan.q)) < 0.05
    assert osl.evaluate(physical, problem_a).arrival_error_mm <= 2.0
    assert np.all(physical.info["plant_peak_torque_ratio"] <= 1.0)
    with pytest.raises(ValueError, match="plan must be"):
        PlanReplay(problem_a, plan.q)
