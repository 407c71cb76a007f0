"""Every option the README names, and other arms, through both solvers, judged by one
evaluate (issue 11)."""

from __future__ import annotations

import warnings

import casadi as ca
import numpy as np
import pytest

import ocp_slosh as osl
from ocp_slosh.contract import TOLERANCES
from ocp_slosh.solvers import HorizonNLP, RecedingQP


def quiet(fn, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*args, **kwargs)


def upright_start(robot: osl.Robot, seed: int) -> np.ndarray:
    """A configuration near a seeded random one with the container axis exactly upright and
    the arm away from singularities (Ipopt on the robot's own kinematics)."""
    q = ca.SX.sym("q", robot.nq)
    _, R = robot.kinematics.fk(q)
    q_ref = robot.random_configurations(1, seed=seed, margin=0.3)[0]
    m = robot.kinematics.manipulability(q)
    solver = ca.nlpsol(
        "upright",
        "ipopt",
        {"x": q, "f": ca.sumsqr(q - q_ref) - 10 * m, "g": R[2, 2]},
        {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"},
    )
    margin = 0.2
    sol = solver(x0=q_ref, lbx=robot.lower + margin, ubx=robot.upper - margin, lbg=1.0, ubg=1.0)
    return np.asarray(sol["x"]).ravel()


@pytest.fixture(scope="module", params=["panda", "ur5"])
def other_arm(request) -> osl.Problem:
    robot = osl.Robot.from_example_robot_data(request.param)
    q0 = upright_start(robot, seed=3)
    return osl.Problem(robot, q0, [0.08, 0.05, 0.0], t_f=1.0, dt=0.02, name=request.param)


def test_other_arms_through_both_solvers(other_arm: osl.Problem) -> None:
    """Both solvers run on panda and ur5 and are judged by the same evaluate; the offline
    plan, with the joint-acceleration family (without it ur5's plan starts in one step beyond
    a joint's torque: 1.04 x), meets the exact set, and it does at least as well as the
    online step (which has no family 6)."""
    online = quiet(osl.run_receding, other_arm, 0.05)
    smooth = other_arm.with_options(joint_acceleration_limit=10.0)
    offline = quiet(osl.plan_offline, smooth, 0.05, warm_start=online, on_failure="return")
    m_on, m_off = osl.evaluate(online, other_arm), osl.evaluate(offline, smooth)
    print(
        f"{other_arm.name}: online {m_on.status} J={m_on.objective:.4f}; offline "
        f"{m_off.status} ({offline.info['solver_status']}) J={m_off.objective:.4f}"
    )
    assert online.info["status"] == m_on.status and offline.info["status"] == m_off.status
    assert np.all(np.abs(online.u) <= other_arm.robot.velocity_limit + 1e-12)
    assert m_off.status == "success", m_off.violations
    assert m_off.objective >= m_on.objective - 1e-6


def test_acceleration_smoothing_and_history_change_the_rollout(problem_a, rollouts) -> None:
    default = rollouts.get(problem_a, 0.3)
    plain = quiet(osl.run_receding, problem_a, 0.3, acceleration_smoothing=0.0)
    measured = quiet(osl.run_receding, problem_a, 0.3, history="measured")
    assert plain.info["acceleration_smoothing"] == 0.0 and measured.info["history"] == "measured"
    # the smoothing term is what keeps the greedy step's tilt prediction honest
    m_def, m_plain = osl.evaluate(default, problem_a), osl.evaluate(plain, problem_a)
    assert m_plain.max_tilt_error_deg > 10 * m_def.max_tilt_error_deg
    # with an ideal plant the measured and commanded histories differ by the step model's
    # linearization error only, which the three-point estimator amplifies
    assert not np.allclose(measured.q, default.q)


def test_free_yaw_is_recorded_and_judged(problem_a) -> None:
    free = quiet(osl.run_receding, problem_a, 0.3, free_yaw=True)
    assert free.info["free_yaw"] is True
    m = osl.evaluate(free, problem_a)
    held = osl.constraint_violations(free, problem_a, free_yaw=False)
    assert m.violations["yaw"] == 0.0  # yaw is free for this run ...
    twist = np.degrees(
        [abs(osl.tilt.twist_angle(R, problem_a.R0)) for R in free.R]
    ).max()  # ... and measured for a held-yaw judgement
    assert held["yaw"] == pytest.approx(max(twist - 0.5, 0.0), abs=1e-6)


def test_offline_without_tilt_keeps_the_glass_upright(problem_a) -> None:
    plan = quiet(osl.plan_offline, problem_a, 0.3, tilt=False, warm_start="reference")
    assert plan.info["tilt"] == "none"
    m = osl.evaluate(plan, problem_a)
    assert m.status == "success" and m.max_tilt_deg <= 0.5 + TOLERANCES["tilt"]


def test_limited_memory_hessian_reaches_the_exact_hessians_plan(problem_a) -> None:
    short = osl.Problem(problem_a.robot, problem_a.q0, [0.0, 0.2, 0.0], t_f=1.0, dt=0.02)
    exact = quiet(osl.plan_offline, short, 0.1)
    lbfgs = quiet(osl.plan_offline, short, 0.1, hessian="limited-memory", max_iter=1500)
    assert lbfgs.info["hessian"] == "limited-memory"
    assert osl.evaluate(lbfgs, short).status == "success"
    assert lbfgs.info["objective"] == pytest.approx(exact.info["objective"], rel=1e-3)


def test_compiled_step_or_its_announced_fallback(problem_a, monkeypatch) -> None:
    from ocp_slosh.solvers import codegen

    monkeypatch.setattr(codegen, "compile_function", lambda *a, **k: None)
    with pytest.warns(UserWarning, match="compiling failed"):
        ctl = RecedingQP(problem_a, 0.3, compiled=True)
    assert ctl.compiled is False
    vm = RecedingQP(problem_a, 0.3)
    a, b = quiet(ctl.run), quiet(vm.run)
    assert np.array_equal(a.q, b.q)  # the fallback is the VM step itself


def test_reference_offline_without_manipulability(problem_a) -> None:
    ref = quiet(osl.plan_offline, problem_a, 0.0, manipulability=False, warm_start="reference")
    line, _, _ = osl.minjerk.rest_to_rest(problem_a.x0, problem_a.xf, problem_a.t_f, ref.t)
    assert ref.info["manipulability"] is False and ref.info["status"] == "success"
    assert np.max(np.linalg.norm(ref.x - line, axis=1)) <= 1e-3
    # minimum-norm: no other feasible plan at zeta = 0 has smaller joint speeds than it,
    # in particular not the manipulability-maximizing one
    best = quiet(osl.plan_offline, problem_a, 0.0, warm_start="reference")
    assert np.sum(ref.u**2) <= np.sum(best.u**2) + 1e-9
    assert HorizonNLP(problem_a, 0.0, manipulability=False).manipulability is False
