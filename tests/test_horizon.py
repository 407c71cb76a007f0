"""Offline whole-horizon NLP on the same constraints and objective (issue 5)."""

from __future__ import annotations

import numpy as np
import pytest

import ocp_slosh as osl
from ocp_slosh.objective import shared_objective
from ocp_slosh.solvers import HorizonNLP, SolverError

CASES = [("A", 0.1), ("A", 0.3), ("B", 0.1), ("B", 0.3)]


@pytest.fixture(scope="module")
def solved(problem_a, problem_b, rollouts):
    """Online, offline warm-started from it, offline cold-started, per case."""
    problems = {"A": problem_a, "B": problem_b}
    out = {}
    for name, zeta in CASES:
        prob = problems[name]
        online = rollouts.get(prob, zeta)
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
    far = osl.Problem(problem_a.robot, problem_a.q0, [0.0, 3.0, 0.0])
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
    with pytest.raises(ValueError, match="warm_start must be"):
        osl.plan_offline(problem_a, 0.1, warm_start="hot")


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
