"""The stage-wise backend (compiled per-step derivatives) against the reference HorizonNLP:
the same plan on A and B (same constraint set, same objective), and its own checks."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import ocp_slosh as osl
from ocp_slosh.solvers.stagewise import StagewiseNLP


@pytest.mark.parametrize(("name", "zeta"), [("A", 0.3), ("B", 0.1)])
def test_stagewise_backend_reaches_the_reference_plan(name, zeta, rollouts) -> None:
    problem = osl.problems.load(name)
    online = rollouts.get(problem, zeta)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reference = osl.plan_offline(problem, zeta, warm_start=online)
        fast = StagewiseNLP(problem, zeta, compiled=False).solve(online)
    assert fast.info["solver_success"] and fast.info["status"] == reference.info["status"]
    assert fast.info["objective"] == pytest.approx(reference.info["objective"], rel=1e-6)
    assert np.max(np.abs(fast.q - reference.q)) < 1e-5
    judged = osl.evaluate(fast, problem)  # the exact set, independently of the solver
    imposed = {k: v for k, v in judged.violations.items() if k != "torque"}
    assert max(imposed.values()) <= 1e-6  # every family the NLPs impose
    # torques are judged, not imposed: A's plan is within the limits; B's (the paper's set)
    # starts a null-space motion in one step and exceeds joint 2's limit at t_0
    assert (judged.status == "success") == (name == "A")


def test_stagewise_rejects_bad_options(problem_a) -> None:
    with pytest.raises(ValueError, match="solver must be one of"):
        StagewiseNLP(problem_a, 0.3, solver="snopt")
    with pytest.raises(ValueError, match="threads"):
        StagewiseNLP(problem_a, 0.3, threads=0)
