"""The coarse start's projection onto the corridor centre (solvers/corridor_start.py): checked
against the contract's own per-family violations, Pinocchio's rotation log and the closed form
of the minimal rotation."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import ocp_slosh as osl
from ocp_slosh.metrics import contract_violations
from ocp_slosh.solvers import RecedingQP
from ocp_slosh.solvers.corridor_start import corridor_start
from ocp_slosh.solvers.stagewise import StagewiseNLP
from ocp_slosh.tilt import minimal_rotation, rotation_log

PROJECTED_FAMILIES = ("velocity_corridor", "acceleration_corridor", "tilt", "yaw")


@pytest.fixture(scope="module")
def planner_and_rollout():
    problem = osl.problems.load("A")
    return StagewiseNLP(problem, 0.3, solver="ipopt"), RecedingQP(problem, 0.3).run(warn=False)


def _violations(problem, q):
    traj = osl.Trajectory.from_joints(problem.robot, problem.grid.t, q)
    return contract_violations(traj, problem, zeta=0.3)


def test_a_perturbed_plan_is_moved_onto_the_corridor_centre_with_the_target_tilt(
    planner_and_rollout,
) -> None:
    planner, rollout = planner_and_rollout
    problem = planner.problem
    t = problem.grid.t
    seed = rollout.q + 0.02 * np.sin(np.pi * t / t[-1])[:, None]
    before = _violations(problem, seed)
    assert min(before[f] for f in PROJECTED_FAMILIES) > 1e-3  # the seed is off every family
    q, report = corridor_start(planner, seed)
    assert report["applied"]
    assert report["position_error"] < 1e-9 and report["rotation_error"] < 1e-9
    np.testing.assert_array_equal(q[0], problem.q0)
    after = _violations(problem, q)
    for family in PROJECTED_FAMILIES:
        assert after[family] == pytest.approx(0.0, abs=1e-9), family
    assert after["joint_position"] == 0.0


def test_the_projection_meets_the_contract_on_a_generated_task() -> None:
    """Beyond A: generated task 0 of generate(6, seed=21) (another start, direction, length
    and duration), with the constraint set alone (corridor_start reads the planner's problem
    and constraints only)."""
    from types import SimpleNamespace

    from ocp_slosh.constraints import ConstraintSet
    from ocp_slosh.problems.task_generator import generate

    problem = generate(6, seed=21)[0].problem()
    planner = SimpleNamespace(problem=problem, constraints=ConstraintSet(problem, 0.3))
    rollout = RecedingQP(problem, 0.3).run(warn=False)
    t = problem.grid.t
    seed = rollout.q + 0.02 * np.sin(np.pi * t / t[-1])[:, None]
    before = _violations(problem, seed)
    assert min(before[f] for f in PROJECTED_FAMILIES) > 1e-3
    q, report = corridor_start(planner, seed)
    assert report["applied"]
    after = _violations(problem, q)
    for family in PROJECTED_FAMILIES:
        assert after[family] == pytest.approx(0.0, abs=1e-9), family


def test_a_start_it_cannot_reach_is_left_as_it_was(planner_and_rollout) -> None:
    planner, rollout = planner_and_rollout
    seed = -rollout.q  # the arm mirrored: six Gauss-Newton steps do not reach the path
    q, report = corridor_start(planner, seed)
    assert not report["applied"]
    assert report["position_error"] > 1e-3
    np.testing.assert_array_equal(q, seed)


def test_rotation_log_matches_pinocchio() -> None:
    rng = np.random.default_rng(3)
    axes = rng.normal(size=(50, 3))
    axes /= np.linalg.norm(axes, axis=1)[:, None]
    angles = np.r_[0.0, 1e-9, 1e-4, rng.uniform(0.0, 3.0, 47)]
    R = np.array([pin.exp3(a * w) for a, w in zip(angles, axes, strict=True)])
    expected = np.array([pin.log3(r) for r in R])
    rotvec, angle = rotation_log(R)
    np.testing.assert_allclose(rotvec, expected, atol=1e-12)
    np.testing.assert_allclose(angle, np.linalg.norm(expected, axis=1), atol=1e-12)


def test_minimal_rotation_of_many_targets_takes_the_axis_onto_each() -> None:
    rng = np.random.default_rng(5)
    a = rng.normal(size=3)
    a /= np.linalg.norm(a)
    b = a + rng.normal(scale=0.5, size=(20, 3))
    b /= np.linalg.norm(b, axis=1)[:, None]
    R = minimal_rotation(a, b)
    np.testing.assert_allclose(R @ a, b, atol=1e-12)
    np.testing.assert_allclose(
        R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    # about a x b: the rotation leaves that axis where it is
    c = np.cross(a, b)
    np.testing.assert_allclose(np.einsum("kij,kj->ki", R, c), c, atol=1e-12)
