"""Beyond the paper: the liquid model inside the solvers (issue 8)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import ocp_slosh as osl
from ocp_slosh.liquid import simulate_slosh
from ocp_slosh.liquid_modes import ModeSet, simulate_modes
from ocp_slosh.solvers import RecedingQP


def test_observer_matches_simulate_slosh_on_the_commanded_motion(problem_a: osl.Problem):
    ctl = RecedingQP(problem_a, 0.3, tilt="dynamic")
    ctl.reset()
    q, x, R = problem_a.q0.copy(), [problem_a.x0], []
    for k in range(problem_a.N):
        u = ctl.step(q, k * problem_a.dt)
        x.append(ctl.last["x_next"])  # the container position the controller commanded
        R.append(ctl.last["R"])
        q = q + problem_a.dt * u
    R.append(problem_a.robot.fk(q)[1])
    # the observer's pendulum is pivoted at the surface centre (pivot_offset 0)
    sim = simulate_slosh(
        problem_a.grid.t, np.array(x), np.array(R), problem_a.container, hold=0.0, pivot_offset=0.0
    )
    # the observer state of step k is the pendulum at t_{k-1}; the simulation starts at rest
    # at t_0 - dt with a whole number of integration steps per interval
    observer = np.array(ctl.observer_states)
    times = (np.arange(len(observer)) - 1) * problem_a.dt
    idx = [int(np.argmin(np.abs(sim.t - t))) for t in times]
    assert np.allclose(sim.t[idx], times, atol=1e-12)
    assert np.max(np.abs(sim.r[idx] - observer[:, :3])) < 1e-9


def test_dynamic_tilt_cuts_slosh_of_its_observer_model(problem_a: osl.Problem, rollouts) -> None:
    """The dynamic law against the model its observer runs: the pendulum pivoted at the
    surface centre. (Scored by the first mode's hinge pendulum or the multimodal reference it
    is not slosh-free: the README's liquid section; its status says tilt_violated.)"""
    on_quasi, on_dynamic = (
        rollouts.get(problem_a, 0.3),
        rollouts.get(problem_a, 0.3, tilt="dynamic"),
    )
    quasi, dynamic = osl.evaluate(on_quasi, problem_a), osl.evaluate(on_dynamic, problem_a)
    c = problem_a.container
    slosh_quasi = simulate_slosh(on_quasi.t, on_quasi.x, on_quasi.R, c, pivot_offset=0.0)
    slosh_dynamic = simulate_slosh(on_dynamic.t, on_dynamic.x, on_dynamic.R, c, pivot_offset=0.0)
    print(
        f"A zeta=0.3 online, surface-pivot pendulum: max surface angle quasi-static "
        f"{slosh_quasi.max_angle_motion_deg:.3f} deg, dynamic "
        f"{slosh_dynamic.max_angle_motion_deg:.3f} deg; mean m {quasi.mean_manipulability:.4f} vs "
        f"{dynamic.mean_manipulability:.4f}; by the hinge pendulum {dynamic.max_slosh_deg:.2f} deg"
    )
    assert slosh_dynamic.max_angle_motion_deg <= 0.25 * slosh_quasi.max_angle_motion_deg
    assert dynamic.mean_manipulability >= 0.95 * quasi.mean_manipulability
    assert dynamic.arrival_error_mm <= 5.0


def test_tilt_option_names(problem_a: osl.Problem) -> None:
    assert RecedingQP(problem_a, 0.1, tilt="quasi-static").tilt == "quasi-static"
    assert RecedingQP(problem_a, 0.1, tilt=True).tilt == "quasi-static"
    assert RecedingQP(problem_a, 0.1, tilt=False).tilt == "none"
    with pytest.raises(ValueError, match="tilt must be"):
        RecedingQP(problem_a, 0.1, tilt="upright")


def test_slosh_aware_offline_cuts_motion_and_residual_slosh(problem_a: osl.Problem) -> None:
    quasi = osl.plan_offline(problem_a, 0.3)
    aware = osl.plan_offline(problem_a, 0.3, warm_start=quasi, slosh_model=True)
    assert aware.info["solver_status"] == "Solve_Succeeded" and aware.info["status"] == "success"
    mq, ma = osl.evaluate(quasi, problem_a), osl.evaluate(aware, problem_a)
    print(
        f"A zeta=0.3 offline: max surface angle {mq.max_slosh_deg:.3f} -> {ma.max_slosh_deg:.3f}"
        f" deg, residual {mq.residual_slosh_deg:.3f} -> {ma.residual_slosh_deg:.3f} deg, mean m "
        f"{mq.mean_manipulability:.4f} -> {ma.mean_manipulability:.4f}; "
        f"{aware.info['iterations']} iterations, {aware.info['solve_time']:.1f} s"
    )
    assert ma.max_slosh_deg <= 0.25 * mq.max_slosh_deg
    assert ma.residual_slosh_deg <= 0.25 * mq.residual_slosh_deg
    # the residual row bounds what evaluate measures after arrival (the surface angle relative
    # to the glass over a 1 s hold: the liquid's amplitude plus the glass's final tilt); with
    # the energy alone the glass stood 0.41 deg from upright and evaluate saw 0.56 deg
    assert ma.residual_slosh_deg <= 1.02 * 0.15  # the default residual_bound_deg
    assert ma.mean_manipulability >= 0.95 * mq.mean_manipulability
    assert ma.arrival_error_mm <= 1.0
    assert max(ma.violations.values()) <= 1e-6  # still the whole shared constraint set
    # the NLP's pendulum states are those simulate_slosh computes along the planned motion
    sim = simulate_slosh(aware.t, aware.x, aware.R, problem_a.container, hold=0.05)
    states = aware.info["pendulum_states"]  # t_0 .. t_{N+1}
    idx = [int(np.argmin(np.abs(sim.t - j * problem_a.dt))) for j in range(len(states))]
    assert np.max(np.abs(sim.r[idx] - states[:, :3])) < 1e-6
    _check_against_the_reference(problem_a, {"quasi-static": quasi, "slosh-aware": aware})


def _check_against_the_reference(problem: osl.Problem, plans: dict) -> None:
    """Issue 15: the independent multimodal reference and the planners' pendulum agree on the
    peak during the motion within 15 %, or the difference is what the higher modes add."""
    c = problem.container
    weight = ModeSet.of(c).weight[0]
    for label, traj in plans.items():
        pend = simulate_slosh(traj.t, traj.x, traj.R, c)
        ref = simulate_modes(traj.t, traj.x, traj.R, c, modes=3)
        motion, pm = ref.t <= ref.t_arrival, pend.t <= pend.t_arrival
        peak_pend = pend.angle_deg[pm].max()
        first = np.degrees(np.arctan(ref.first_mode_mm[motion].max() / 1e3 / c.radius / weight))
        higher_mm = ref.modes_mm[motion][:, 1:].max(axis=0).sum()
        higher = np.degrees(np.arctan(higher_mm / 1e3 / c.radius))
        full = ref.angle_deg[motion].max()
        print(f"{label}: pendulum {peak_pend:.3f}, reference {full:.3f} (first mode as a plane "
              f"{first:.3f}, modes 2-3 up to {higher:.3f}) deg")  # fmt: skip
        assert abs(first - peak_pend) <= 0.15 * peak_pend
        assert abs(full - peak_pend) <= 0.15 * peak_pend + higher
    quasi = plans["quasi-static"]  # where the first mode dominates: within 15 % in full
    pend = simulate_slosh(quasi.t, quasi.x, quasi.R, c).max_angle_motion_deg
    full = simulate_modes(quasi.t, quasi.x, quasi.R, c).max_angle_motion_deg
    assert abs(full - pend) <= 0.15 * pend


def _short_robust_transcription(problem_a):
    """A short three-pendulum slosh-aware transcription (frequency x0.8 / 1 / 1.2) and a random
    point x, lam_g of it."""
    from ocp_slosh.constraints import ConstraintSet
    from ocp_slosh.solvers.horizon_transcription import HorizonTranscription

    short = osl.Problem(problem_a.robot, problem_a.q0, [0.0, 0.1, 0.0], t_f=0.3, dt=0.03)
    tr = HorizonTranscription(
        short,
        ConstraintSet(short, 0.1),
        slosh_bounds_deg=(0.3, 0.15),
        frequency_scales=(0.8, 1, 1.2),
    )
    n_x, n_g = int(tr.x.numel()), int(tr.g.numel())
    rng = np.random.default_rng(3)
    nq = short.robot.nq * short.N
    q = np.tile(short.q0, short.N) + 0.05 * rng.normal(size=nq)
    x = np.concatenate([q, 0.1 * rng.normal(size=n_x - nq)])
    return tr, x, rng.normal(size=n_g)


def test_structured_hessian_with_several_pendulums_equals_casadis(problem_a):
    """The assembled Hessian of the Lagrangian of the robust slosh-aware NLP (three pendulums,
    frequency x0.8 / 1 / 1.2) against CasADi's own AD Hessian of the same expressions, at a
    random point."""
    from ocp_slosh.solvers.horizon_hessian import hessian_of_lagrangian

    tr, x, lg = _short_robust_transcription(problem_a)
    short = tr.problem
    n_x, n_g = int(tr.x.numel()), int(tr.g.numel())
    assert n_x == short.robot.nq * short.N + 3 * 6 * (short.N + 2)
    H = hessian_of_lagrangian(tr, "exact")
    lam_f, lam_g = ca.MX.sym("lf"), ca.MX.sym("lg", n_g)
    lagrangian = lam_f * (-tr.objective) + ca.dot(lam_g, tr.g)
    reference = ca.Function("ref", [tr.x, lam_f, lam_g], [ca.triu(ca.hessian(lagrangian, tr.x)[0])])
    ours = np.asarray(H(x, [], 0.7, lg)).astype(float)
    theirs = np.asarray(reference(x, 0.7, lg)).astype(float)
    assert np.max(np.abs(ours - theirs)) <= 1e-8 * max(1.0, np.max(np.abs(theirs)))


def test_gauss_newton_slosh_hessian_drops_only_the_pendulum_maps_curvature(problem_a):
    """``slosh_hessian="gauss-newton"`` against the exact Hessian (itself checked against
    CasADi's AD above): equal when the multipliers of the pendulums' interval maps (rows 0..5
    of each pendulum's 7 rows per interval) are zero; otherwise they differ by a term linear in
    those multipliers alone (the curvature of the map), whatever the other multipliers."""
    from ocp_slosh.solvers.horizon_hessian import hessian_of_lagrangian
    from ocp_slosh.solvers.horizon_transcription import SLOSH_ROWS

    tr, x, lg = _short_robust_transcription(problem_a)
    exact, gn = hessian_of_lagrangian(tr, "exact"), hessian_of_lagrangian(tr, "gauss-newton")
    rows = np.arange(len(lg)) - tr.n_base
    in_map = (rows >= 0) & (rows % SLOSH_ROWS < 6)  # the pendulums' interval-map rows
    assert in_map.sum() == 3 * 6 * (tr.problem.N + 2)

    def gap(lam_f, lam_g):
        return np.asarray(exact(x, [], lam_f, lam_g) - gn(x, [], lam_f, lam_g)).astype(float)

    scale = np.max(np.abs(np.asarray(exact(x, [], 0.7, lg))))
    assert np.max(np.abs(gap(0.7, np.where(in_map, 0.0, lg)))) <= 1e-10 * scale
    d = gap(0.7, lg)
    assert np.max(np.abs(d)) > 1e-3 * scale  # the option changes the Hessian
    others = np.where(in_map, lg, 5.0 * lg + 1.0)  # other multipliers and lam_f changed
    assert np.allclose(gap(-2.0, others), d, rtol=1e-9, atol=1e-10 * scale)
    assert np.allclose(
        gap(0.7, np.where(in_map, 2.5 * lg, lg)), 2.5 * d, rtol=1e-9, atol=1e-10 * scale
    )
