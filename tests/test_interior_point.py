"""The condensed interior point on small NLPs, against closed-form optima and Ipopt."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from ocp_slosh.solvers.interior_point import CondensedInteriorPoint


def _solver(x: ca.MX, f: ca.MX, g: ca.MX, **options) -> CondensedInteriorPoint:
    """The solver from CasADi's own derivatives of (f, g)."""
    p, lam_f, lam_g = ca.MX.sym("p", 0), ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g.numel())
    grad_f = ca.Function("grad_f", [x, p], [f, ca.gradient(f, x)])
    jac_g = ca.Function("jac_g", [x, p], [g, ca.jacobian(g, x)])
    hess = ca.triu(ca.hessian(lam_f * f + ca.dot(lam_g, g), x)[0])
    hess_lag = ca.Function("hess_lag", [x, p, lam_f, lam_g], [hess])
    fg = ca.Function("fg", [x], [f, g])
    return CondensedInteriorPoint.from_derivatives(x, fg, grad_f, jac_g, hess_lag, **options)


def test_nonconvex_objective_reaches_the_closed_form_optimum() -> None:
    """max x0 x1 on the unit disc, x in [0, 2]^2: the optimum is x0 = x1 = 1/sqrt(2). The
    objective's Hessian is indefinite, so the first steps need the inertia correction."""
    x = ca.MX.sym("x", 2)
    ip = _solver(x, -x[0] * x[1], ca.sumsqr(x))
    sol, stats = ip.solve(np.array([0.3, 0.1]), np.zeros(2), np.full(2, 2.0), [-np.inf], [1.0])
    assert stats["success"], stats["return_status"]
    assert np.allclose(sol, np.sqrt(0.5), atol=1e-7)
    assert stats["lam_g"][0] == pytest.approx(0.5, rel=1e-6)  # d(-x0 x1)/dx + 2 y x = 0
    assert any(row[6] > 0 for row in stats["log"].rows)  # an inertia correction was needed


def test_random_convex_qp_matches_ipopt() -> None:
    """A strictly convex QP with two-sided rows and boxes, many active: the same point as
    Ipopt's to 1e-7 (the KKT point is unique)."""
    rng = np.random.default_rng(3)
    n, m = 30, 45
    Q = rng.normal(size=(n, n))
    Q = Q @ Q.T / n + 0.1 * np.eye(n)
    c = rng.normal(size=n)
    A = rng.normal(size=(m, n)) * (rng.random((m, n)) < 0.2)
    lo, hi = -rng.random(m) * 0.5, rng.random(m) * 0.5
    lo[::5] = -np.inf  # one-sided rows too
    x = ca.MX.sym("x", n)
    f = 0.5 * ca.bilin(ca.DM(Q), x, x) + ca.dot(ca.DM(c), x)
    g = ca.mtimes(ca.DM(A), x)
    ip = _solver(x, f, g)
    lbx, ubx = -np.ones(n), np.ones(n)
    sol, stats = ip.solve(np.zeros(n), lbx, ubx, lo, hi)
    ipopt = ca.nlpsol(
        "ipopt",
        "ipopt",
        {"x": x, "f": f, "g": g},
        {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes", "tol": 1e-10}},
    )
    ref = np.array(ipopt(x0=np.zeros(n), lbx=lbx, ubx=ubx, lbg=lo, ubg=hi)["x"]).ravel()
    assert stats["success"], stats["return_status"]
    assert np.allclose(sol, ref, atol=1e-7)
    active = np.sum(np.isclose(A @ ref, lo, atol=1e-6) | np.isclose(A @ ref, hi, atol=1e-6))
    assert active >= 5  # the test exercises active rows, not an unconstrained minimum


def test_bad_bounds_are_named() -> None:
    x = ca.MX.sym("x", 2)
    ip = _solver(x, x[0] ** 2 + (x[1] - 3) ** 2, x[0] + x[1])
    with pytest.raises(ValueError, match=r"row 0 has \[1.0, 1.0\]"):
        ip.solve(np.zeros(2), -np.ones(2), np.ones(2), [1.0], [1.0])  # an equality row
    with pytest.raises(ValueError, match=r"row 0 has \[-inf, inf\]"):
        ip.solve(np.zeros(2), -np.ones(2), np.ones(2), [-np.inf], [np.inf])
    with pytest.raises(ValueError, match=r"x\[1\] has \[1.0, -1.0\]"):
        ip.solve(np.zeros(2), [-1.0, 1.0], [1.0, -1.0], [0.0], [1.0])
    # a free variable is fine: min x0^2 + (x1 - 3)^2, x0 + x1 <= 1, x1 unbounded: the row
    # is active with multiplier 2, x0 = x1 - 3
    sol, stats = ip.solve(np.zeros(2), [-2.0, -np.inf], [2.0, np.inf], [-np.inf], [1.0])
    assert stats["success"] and np.allclose(sol, [-1.0, 2.0], atol=1e-7)
    assert stats["lam_g"][0] == pytest.approx(2.0, rel=1e-6)


def test_a_start_with_an_undefined_gradient_fails_with_ipopts_status() -> None:
    """|x| = sqrt(x'x) has no gradient at 0 (CasADi evaluates 0/0): the condensed solver
    stops before its first iteration with Ipopt's status for it, as Ipopt does on the same
    NLP, instead of raising."""
    x = ca.MX.sym("x", 2)
    f, g = ca.sqrt(ca.sumsqr(x)), x[0] + x[1]
    ip = _solver(x, f, g)
    sol, stats = ip.solve(np.zeros(2), -np.ones(2), np.ones(2), [-np.inf], [1.0])
    ipopt = ca.nlpsol(
        "s",
        "ipopt",
        {"x": x, "f": f, "g": g},
        {"print_time": False, "error_on_fail": False, "ipopt": {"print_level": 0, "sb": "yes"}},
    )
    ipopt(x0=np.zeros(2), lbx=-np.ones(2), ubx=np.ones(2), lbg=-np.inf, ubg=1.0)
    assert ipopt.stats()["return_status"] == "Invalid_Number_Detected"
    assert stats["return_status"] == "Invalid_Number_Detected" and not stats["success"]
    assert stats["iter_count"] == 0 and np.all(np.isfinite(sol))


@pytest.mark.parametrize(
    "stiff_rows, corrector", [(False, False), (True, False), (False, True), (True, True)]
)
def test_the_stiff_rows_band_reaches_the_same_points(stiff_rows: bool, corrector: bool) -> None:
    """With the stiff rows in the augmented band (solvers.band_ldl), and with Mehrotra's
    corrector, the solver reaches the closed-form optimum of the nonconvex problem and Ipopt's
    point of a convex QP, as the condensed form does; the band is used (rows with barrier
    weights above STIFF_WEIGHT), and so is the corrector."""
    options = {"stiff_rows": stiff_rows, "corrector": corrector}
    x = ca.MX.sym("x", 2)
    ip = _solver(x, -x[0] * x[1], ca.sumsqr(x), **options)
    sol, stats = ip.solve(np.array([0.3, 0.1]), np.zeros(2), np.full(2, 2.0), [-np.inf], [1.0])
    assert stats["success"], stats["return_status"]
    assert np.allclose(sol, np.sqrt(0.5), atol=1e-7)
    assert (stats["stiff_rows_max"] > 0) == stiff_rows
    rng = np.random.default_rng(5)
    n, m = 40, 30
    Q = rng.normal(size=(n, n))
    Q = Q @ Q.T / n + 0.1 * np.eye(n)
    band = np.abs(np.subtract.outer(np.arange(m), np.arange(n) * m / n)) < 4  # stage-like rows
    A = rng.normal(size=(m, n)) * band
    lo, hi = -rng.random(m) * 0.2, rng.random(m) * 0.2
    xq = ca.MX.sym("x", n)
    f = 0.5 * ca.bilin(ca.DM(Q), xq, xq) + ca.dot(ca.DM(rng.normal(size=n)), xq)
    g = ca.mtimes(ca.DM(A), xq)
    ip = _solver(xq, f, g, **options)
    sol, stats = ip.solve(np.zeros(n), -np.ones(n), np.ones(n), lo, hi)
    ipopt = ca.nlpsol(
        "ipopt",
        "ipopt",
        {"x": xq, "f": f, "g": g},
        {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes", "tol": 1e-10}},
    )
    ref = np.array(ipopt(x0=np.zeros(n), lbx=-np.ones(n), ubx=np.ones(n), lbg=lo, ubg=hi)["x"])
    assert stats["success"], stats["return_status"]
    assert np.allclose(sol, ref.ravel(), atol=1e-7)
    assert (stats["stiff_rows_max"] > 0) == stiff_rows
    assert (stats["corrector_steps"] > 0) == corrector


def test_a_scaled_objective_reaches_the_same_point_and_multipliers() -> None:
    """obj_scale (Ipopt's obj_scaling_factor) changes the path, not the KKT point: the same x
    and, in f's units, the same row multipliers as without it, for both factorizations."""
    x = ca.MX.sym("x", 2)
    for stiff_rows in (False, True):
        ip = _solver(x, -x[0] * x[1], ca.sumsqr(x), stiff_rows=stiff_rows)
        start = (np.array([0.3, 0.1]), np.zeros(2), np.full(2, 2.0), [-np.inf], [1.0])
        sol, stats = ip.solve(*start, obj_scale=3.0)
        assert stats["success"], stats["return_status"]
        assert np.allclose(sol, np.sqrt(0.5), atol=1e-7)
        assert stats["lam_g"][0] == pytest.approx(0.5, rel=1e-6)
    with pytest.raises(ValueError, match="obj_scale must be a positive number, got -1"):
        ip.solve(*start, obj_scale=-1.0)
