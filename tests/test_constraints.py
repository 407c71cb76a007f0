"""The shared constraint set (issue 3): zero on a trajectory built to satisfy it, and each
family flagged on its own by a trajectory built to break it."""

from __future__ import annotations

import numpy as np
import pytest

import ocp_slosh as osl
from ocp_slosh.constraints import ConstraintSet
from ocp_slosh.discretization import acceleration, padded_history
from ocp_slosh.minjerk import scaling
from ocp_slosh.tilt import desired_rotation


def corridor_path(cs: ConstraintSet, sigma: np.ndarray, settle: int | None = None) -> np.ndarray:
    """Positions built step by step: x_{k+1} = corridor centre + sigma_k * half-width.

    The last ``settle`` steps (default: the second half) follow the centre: the replans from a
    departed state brake late and hard (the corridor bounds departures from replans, not
    accelerations), and the glass must come to rest slowly enough to be put down upright."""
    prob = cs.problem
    sigma = np.array(sigma, dtype=float)
    sigma[prob.N - (prob.N // 2 if settle is None else settle) :] = 0.0
    x = [prob.x0] * 3
    for k in range(prob.N):
        s = cs.steps[k]
        centre = cs.velocity_centre(s.w1, x[-3:])
        x.append(centre + sigma[k] * s.half_velocity * prob.dt)
    return np.array(x[2:])


def tilted_rotations(prob: osl.Problem, x: np.ndarray) -> np.ndarray:
    a = acceleration(x, prob.dt)
    return np.array([desired_rotation(ak, prob.R0) for ak in a])


def violations(cs: ConstraintSet, x: np.ndarray, R: np.ndarray | None = None, q=None, u=None):
    prob = cs.problem
    R = tilted_rotations(prob, x) if R is None else R
    q = np.tile(prob.q0, (prob.N + 1, 1)) if q is None else q
    u = np.zeros((prob.N, prob.robot.nq)) if u is None else u
    return cs.violations(q, u, x, R)


def test_trajectory_built_to_satisfy_the_set_has_no_violation(problem_a: osl.Problem) -> None:
    for zeta, sigma in ((0.0, 0.0), (0.3, 0.9), (0.3, -0.5)):
        cs = ConstraintSet(problem_a, zeta, acceleration_bounds=False)
        v = violations(cs, corridor_path(cs, np.full(problem_a.N, sigma)))
        assert all(val == 0.0 for val in v.values()), v


def test_reference_path_is_the_closed_form_and_satisfies_everything(problem_a: osl.Problem) -> None:
    cs = ConstraintSet(problem_a, 0.0)
    x = corridor_path(cs, np.zeros(problem_a.N))
    ref, _, _ = osl.minjerk.rest_to_rest(problem_a.x0, problem_a.xf, 2.0, problem_a.grid.t)
    assert np.max(np.abs(x - ref)) < 1e-8  # metres: round-off of 200 replans
    v = violations(cs, x)
    assert max(v.values()) < 1e-6, v


def test_put_down_is_the_arrival_axis_from_the_vertical(problem_a: osl.Problem) -> None:
    """The put-down family: at rest after arrival the glass must stand upright, so its value is
    the final axis's angle from the world's z beyond the tilt tolerance (computed here from
    the rotation itself). The same 1 deg turn one sample earlier is a tilt breach only."""
    prob = problem_a
    cs = ConstraintSet(prob, 0.3, acceleration_bounds=False)
    x_ok = corridor_path(cs, np.full(prob.N, 0.5))
    R_ok = tilted_rotations(prob, x_ok)
    c, s = np.cos(np.radians(1.0)), np.sin(np.radians(1.0))
    turn = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])  # 1 deg about x
    for k, put_down in ((prob.N, True), (prob.N - 1, False)):
        R = R_ok.copy()
        R[k] = turn @ R_ok[k]
        v = violations(cs, x_ok, R)
        from_vertical = np.degrees(np.arccos(np.clip(R[-1][2, 2], -1.0, 1.0)))
        expected = max(0.0, from_vertical - prob.options["tilt_tolerance_deg"])
        assert v["put_down"] == pytest.approx(expected, abs=1e-9)
        assert (v["put_down"] > 0.4) == put_down and v["tilt"] > 0.4


def test_each_family_is_flagged_separately(problem_a: osl.Problem) -> None:
    prob = problem_a
    N, n = prob.N, prob.robot.nq
    cs = ConstraintSet(prob, 0.3, acceleration_bounds=False)
    x_ok = corridor_path(cs, np.full(N, 0.5))
    R_ok = tilted_rotations(prob, x_ok)

    def flagged(v: dict[str, float]) -> set[str]:
        return {k for k, val in v.items() if val > 0}

    for joint, side, excess in ((3, 1, 0.01), (2, -1, 0.02)):  # past the upper / lower limit
        q = np.tile(prob.q0, (N + 1, 1))
        limit = prob.robot.upper if side > 0 else prob.robot.lower
        q[50, joint] = limit[joint] + side * excess
        v = violations(cs, x_ok, R_ok, q=q)
        assert flagged(v) == {"joint_position"} and v["joint_position"] == pytest.approx(excess)

    for sign in (1, -1):  # either direction of motion
        u = np.zeros((N, n))
        u[10, 5] = sign * 1.2 * prob.robot.velocity_limit[5]
        v = violations(cs, x_ok, R_ok, u=u)
        assert flagged(v) == {"joint_velocity"}
        assert v["joint_velocity"] == pytest.approx(0.2 * prob.robot.velocity_limit[5])

    x_fast = corridor_path(cs, np.full(N, 1.5))  # 50 % outside the velocity corridor
    assert flagged(violations(cs, x_fast)) == {"velocity_corridor"}

    cs_acc = ConstraintSet(prob, 0.3, acceleration_bounds=True)
    # zigzag on the velocity corridor's edges to the end: the last replans (two steps left)
    # then ask for accelerations that the previous step's acceleration corridor excludes
    zigzag = corridor_path(cs_acc, 0.9 * (-1.0) ** np.arange(N), settle=0)
    assert flagged(violations(cs_acc, zigzag)) == {"acceleration_corridor"}

    c, s = np.cos(np.radians(1.0)), np.sin(np.radians(1.0))
    R_tilt = R_ok.copy()
    R_tilt[80] = np.array([[1, 0, 0], [0, c, -s], [0, s, c]]) @ R_ok[80]  # 1 deg about x
    v = violations(cs, x_ok, R_tilt)
    assert flagged(v) == {"tilt"} and v["tilt"] == pytest.approx(0.5, abs=0.1)

    R_yaw = R_ok.copy()
    R_yaw[120] = R_ok[120] @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])  # 1 deg about axis
    v = violations(cs, x_ok, R_yaw)
    assert flagged(v) == {"yaw"} and v["yaw"] == pytest.approx(0.5, abs=1e-6)
    free = ConstraintSet(prob, 0.3, acceleration_bounds=False, free_yaw=True)
    assert flagged(violations(free, x_ok, R_yaw)) == set()


def test_stage_windows_line_up_with_the_padding(problem_a: osl.Problem) -> None:
    x = np.arange(3 * (problem_a.N + 1), dtype=float).reshape(-1, 3)
    xp = np.vstack([padded_history(x), x[-1:]]).T
    W = ConstraintSet.stage_windows(xp, problem_a.N + 1)
    k = 7
    assert np.allclose(W[:, 5 * k : 5 * k + 5], x[k - 2 : k + 3].T)
    assert np.allclose(W[:, 0:5], np.column_stack([x[0], x[0], x[0], x[1], x[2]]))


def test_zeta_and_tilt_options_are_checked(problem_a: osl.Problem) -> None:
    # a string or a bool is no zeta: float() took '0.3' and True (as 1 m) before
    for bad in (-0.1, "0.3", True, float("nan")):
        with pytest.raises(ValueError, match="zeta must be a finite number >= 0"):
            ConstraintSet(problem_a, bad)
    # a flag's truth would turn the string "no" on: every solver's flags go through here
    for name in ("free_yaw", "acceleration_bounds"):
        with pytest.raises(ValueError, match=f"{name} must be True or False, got 'no'"):
            ConstraintSet(problem_a, 0.1, **{name: "no"})
    assert ConstraintSet(problem_a, np.float64(0.1), free_yaw=np.bool_(True)).free_yaw is True
    with pytest.raises(ValueError, match="tilt must be True, False or one of"):
        ConstraintSet(problem_a, 0.1, tilt="sideways")


def _quintic(x0, v0, a0, xf, D, t):
    """DESIGN.md's minimum-jerk quintic from (x0, v0, a0) to xf at rest after D, at time t."""
    tau = t / D
    return (
        x0
        + (xf - x0) * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
        + v0 * D * (tau - 6 * tau**3 + 8 * tau**4 - 3 * tau**5)
        + a0 * D**2 / 2 * (tau**2 - 3 * tau**3 + 3 * tau**4 - tau**5)
    )


def test_the_shared_state_corridor_is_eq_13(problem_a: osl.Problem) -> None:
    """corridor_state='shared': the bounds are the replans from one state (x, v, a) towards
    x_f -/+ zeta alpha (eq. 13), here from the closed-form quintic at an arbitrary state (the
    bounds' spread does not depend on it); the default's per-target states are wider."""
    zeta, rng = 0.3, np.random.default_rng(3)
    shared = ConstraintSet(problem_a.with_options(corridor_state="shared"), zeta)
    default = ConstraintSet(problem_a, zeta)
    grid, dt = problem_a.grid, problem_a.dt
    for k in (2, 20, 100, 150, 190):
        D = grid.remaining(k)
        width = zeta * float(scaling(k * dt, grid.t_f))
        x0, v0, a0, xf = rng.normal(size=4)
        ends = []
        for target in (xf - width, xf + width):
            x1, x2 = (_quintic(x0, v0, a0, target, D, j * dt) for j in (1, 2))
            ends.append(((x1 - x0) / dt, (x2 - 2 * x1 + x0) / dt**2))
        step = shared._step_data(k)
        assert step.half_velocity == pytest.approx((ends[1][0] - ends[0][0]) / 2, rel=1e-9)
        assert step.half_acceleration == pytest.approx(abs(ends[1][1] - ends[0][1]) / 2, rel=1e-7)
        assert default._step_data(k).half_velocity > 3.9 * step.half_velocity
    with pytest.raises(ValueError, match="options.corridor_state must be one of"):
        problem_a.with_options(corridor_state="shared-ish")


def test_a_corridor_wider_than_any_bound_is_no_bound(problem_a: osl.Problem) -> None:
    """zeta = 1e308 m overflowed into inf half-widths with a warning per stage and made the
    offline solvers' sums overflow: its bands are unbounded now, and the greedy rollout is the
    one with a finite but inactive corridor (zeta = 1e4 m)."""
    import warnings  # noqa: PLC0415

    from ocp_slosh.solvers import run_receding  # noqa: PLC0415

    coarse = problem_a.with_steps(20)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the runs' status on 20 steps
        warnings.simplefilter("error", RuntimeWarning)  # numpy's overflow
        cs = ConstraintSet(coarse, 1e308)
        huge, wide = run_receding(coarse, 1e308), run_receding(coarse, 1e4)
    lo, hi = cs.stage_bounds
    active = np.array([s.velocity_active for s in cs.steps])
    assert np.all(np.isinf(hi[0:3, active])) and np.all(np.isinf(lo[0:3, active]))
    assert np.all(lo[0:3, active] < 0)
    assert np.all(np.isfinite(ConstraintSet(coarse, 1e4).stage_bounds[1][0:3, active]))
    np.testing.assert_allclose(huge.q, wide.q, atol=1e-9)
