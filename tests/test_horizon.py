"""Offline whole-horizon NLP on the same constraints and objective (issue 5)."""

from __future__ import annotations

import numpy as np
import pytest

import ocp_slosh as osl
from ocp_slosh.objective import shared_objective
from ocp_slosh.solvers import HorizonNLP, SolverError

CASES = [("A", 0.1), ("A", 0.3), ("B", 0.1), ("B", 0.3)]
#: B's plans on the paper's set start a null-space motion at the full velocity limit in one
#: step, beyond joint 2's torque (test_b_on_the_papers_set_needs_more_torque_than_joint_2_has);
#: with the joint-acceleration family (6) they are within every limit
SMOOTH = 10.0


@pytest.fixture(scope="module")
def solved(problem_a, problem_b, rollouts):
    """Online, offline warm-started from it, offline cold-started, per case."""
    problems = {"A": problem_a, "B": problem_b.with_options(joint_acceleration_limit=SMOOTH)}
    online_problems = {"A": problem_a, "B": problem_b}  # the greedy step has no family 6
    out = {}
    for name, zeta in CASES:
        prob = problems[name]
        online = rollouts.get(online_problems[name], zeta)
        nlp = HorizonNLP(prob, zeta)  # built once, solved twice
        out[name, zeta] = (
            prob,
            online,
            nlp.solve(warm_start=online),
            nlp.solve(warm_start="reference"),
        )
    return out


@pytest.mark.parametrize(("name", "zeta"), CASES)
def test_offline_solves_the_exact_set_and_beats_online(solved, name: str, zeta: float) -> None:
    prob, online, warm, _ = solved[name, zeta]
    assert warm.info["solver_status"] == "Solve_Succeeded" and warm.info["status"] == "success"
    # the objective is the one shared function, recomputed here from the joint trajectories
    j_off = shared_objective(prob, warm.q, warm.u)
    j_on = shared_objective(prob, online.q, online.u)
    assert j_off == pytest.approx(warm.info["objective"])
    assert warm.info["online_objective"] == pytest.approx(j_on)
    assert j_off >= j_on
    m = osl.evaluate(warm, prob)
    print(
        f"{name} zeta={zeta}: offline J {j_off:.4f} vs online {j_on:.4f}; violations "
        f"{m.violations}; {warm.info['iterations']} iterations, {warm.info['solve_time']:.2f} s"
    )
    assert all(v <= 1e-6 for v in m.violations.values()), m.violations
    assert m.arrival_error_mm <= 1.0
    assert m.max_tilt_error_deg <= prob.options["tilt_tolerance_deg"]


@pytest.mark.parametrize(("name", "zeta"), CASES)
def test_cold_and_warm_start_agree_or_are_distinct_optima(solved, name: str, zeta: float):
    prob, _, warm, cold = solved[name, zeta]
    assert (
        cold.info["solver_status"] == "Solve_Succeeded"
        and cold.info["status"] == "success"
        and cold.info["warm_start"] == "reference"
    )
    j_w, j_c = warm.info["objective"], cold.info["objective"]
    gap = abs(j_w - j_c) / abs(j_w)
    distance = np.max(np.abs(warm.q - cold.q))
    print(
        f"{name} zeta={zeta}: warm J {j_w:.5f}, cold J {j_c:.5f} (rel. diff {gap:.2%}), "
        f"max |q_warm - q_cold| = {distance:.3f} rad"
    )
    if gap > 0.01:  # two different KKT points: they must be far apart in joint space
        assert distance > 0.05
    # both are feasible for the exact set
    assert max(osl.evaluate(cold, prob).violations.values()) <= 1e-6


def test_b_on_the_papers_set_needs_more_torque_than_joint_2_has(problem_b, iiwa) -> None:
    """Without family 6 the offline plan of B sets joint 2 moving at ~2.7 rad/s in its first
    step: from rest in 10 ms, more torque than joint 2 has (RNEA by hand at t_0), and the
    verdict says so."""
    import pinocchio as pin

    plan = osl.plan_offline(problem_b, 0.1, on_failure="return")
    assert plan.info["solver_success"] and plan.info["status"] == "torque_violated"
    c = problem_b.container
    loaded = iiwa.with_payload(c.payload_mass, -c.fill_height / 2)
    u0 = plan.u[0]
    tau0 = pin.rnea(loaded.model, loaded.model.createData(), plan.q[0], u0 / 2, u0 / problem_b.dt)
    excess = np.abs(tau0) - iiwa.effort_limit
    assert excess.max() > 0 and int(np.argmax(excess)) == 1  # joint 2
    m = osl.evaluate(plan, problem_b)
    assert m.violations["torque"] == pytest.approx(excess.max(), rel=1e-9)
    assert max(v for k, v in m.violations.items() if k != "torque") <= 1e-6


def test_zero_corridor_gives_the_reference_path(problem_a: osl.Problem) -> None:
    traj = osl.plan_offline(problem_a, zeta=0.0, warm_start="reference")
    ref, _, _ = osl.minjerk.rest_to_rest(problem_a.x0, problem_a.xf, problem_a.t_f, traj.t)
    assert np.max(np.linalg.norm(traj.x - ref, axis=1)) <= 1e-3
    assert traj.info["solver_status"] == "Solve_Succeeded"
    # at zeta = 0 the NLP leaves out the acceleration rows as implied by the velocity rows:
    # the exact set, which has them, holds all the same
    v = osl.evaluate(traj, problem_a).violations
    assert v["acceleration_corridor"] <= 1e-6 and max(v.values()) <= 1e-6


def test_unreachable_goal_raises_with_ipopts_status(problem_a: osl.Problem) -> None:
    # within the arm's reach sphere, not within its joint box and tilt tolerance (20 steps)
    far = osl.Problem(problem_a.robot, problem_a.q0, [0.0, 1.0, 0.0], dt=0.1)
    nlp = HorizonNLP(far, 0.1, max_iter=200, max_wall_time=60)
    with pytest.raises(SolverError, match="status 'Infeasible_Problem_Detected'") as err:
        nlp.solve(warm_start="reference")
    assert err.value.info["iterations"] <= 200
    returned = HorizonNLP(far, 0.1, max_iter=20, on_failure="return").solve("reference")
    assert (
        returned.info["solver_success"] is False
        and returned.info["status"] != "success"
        and returned.info["iterations"] <= 20
    )


def test_bad_options(problem_a: osl.Problem) -> None:
    with pytest.raises(ValueError, match="hessian must be 'exact' or 'limited-memory'"):
        HorizonNLP(problem_a, 0.1, hessian="bfgs")
    with pytest.raises(ValueError, match="zeta must be a finite number >= 0"):
        HorizonNLP(problem_a, -1.0)
    for name in ("manipulability", "slosh_model", "compiled"):
        with pytest.raises(ValueError, match=f"{name} must be True or False, got 'no'"):
            HorizonNLP(problem_a, 0.1, **{name: "no"})
    with pytest.raises(ValueError, match="compiled must be True or False, got 'no'"):
        osl.plan_offline(problem_a, 0.1, compiled="no")  # it chose the HorizonNLP backend
    with pytest.raises(ValueError, match="warm_start must be"):
        osl.plan_offline(problem_a, 0.1, warm_start="hot")
    # a start of another problem: it ended in Ipopt's 'Infeasible_Problem_Detected', blaming A
    short_b = osl.problems.load("B").with_steps(problem_a.N)
    other = osl.Trajectory.from_joints(
        short_b.robot, short_b.grid.t, np.tile(short_b.q0, (problem_a.N + 1, 1))
    )
    for backend in ("horizon", "stagewise"):
        with pytest.raises(ValueError, match="warm_start: trajectory of another problem"):
            osl.plan_offline(problem_a, 0.1, warm_start=other, backend=backend)


def test_compiled_hessian_gives_the_same_plan(problem_a: osl.Problem) -> None:
    from ocp_slosh.solvers.codegen import find_compiler

    coarse = osl.Problem(
        problem_a.robot,
        problem_a.q0,
        problem_a.displacement,
        t_f=2.0,
        dt=0.02,
        container=problem_a.container,
        options=problem_a.options,
    )
    vm = HorizonNLP(coarse, 0.3).solve("reference")
    nlp = HorizonNLP(coarse, 0.3, compiled=True)
    assert nlp.hessian_compiled == (find_compiler() is not None)
    compiled = nlp.solve("reference")
    assert compiled.info["solver_status"] == "Solve_Succeeded"
    assert np.max(np.abs(compiled.q - vm.q)) < 1e-6
    assert compiled.info["objective"] == pytest.approx(vm.info["objective"], abs=1e-9)
