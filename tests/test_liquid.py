"""Tests of ocp_slosh.liquid against closed-form physics of the equivalent pendulum.

Notation: omega = omega1 [rad/s], l = g/omega^2 [m], A = j0/(g omega) [rad] the slosh amplitude a
jerk step j0 [m/s^3] leaves behind when the container follows the quasi-static tilt law.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from ocp_slosh.liquid import (
    Container,
    SloshResult,
    pendulum_rhs,
    pendulum_step_function,
    simulate_slosh,
    surface_angle,
)
from ocp_slosh.liquid_modes import simulate_modes

G = 9.81
XI = 1.8412  # first zero of the derivative of the Bessel function J1


def omega_formula(R: float, h: float, g: float = G) -> float:
    return math.sqrt(g * XI / R * math.tanh(XI * h / R))


def at_rest(duration: float, n: int = 11) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.linspace(0.0, duration, n)
    return t, np.zeros((n, 3)), np.tile(np.eye(3), (n, 1, 1))


def zero_crossing_frequency(t: np.ndarray, y: np.ndarray) -> float:
    """Angular frequency [rad/s] from linearly interpolated zero crossings of y(t)."""
    i = np.nonzero(np.sign(y[:-1]) * np.sign(y[1:]) < 0)[0]
    tc = t[i] - y[i] * (t[i + 1] - t[i]) / (y[i + 1] - y[i])
    assert tc.size >= 10, "need several periods"
    half_period = (tc[-1] - tc[0]) / (tc.size - 1)
    return math.pi / half_period


def rotation_taking_ez_to(n: np.ndarray) -> np.ndarray:
    """Minimal rotation taking e_z onto the unit vector n (Rodrigues)."""
    c = np.cross([0.0, 0.0, 1.0], n)
    K = np.array([[0, -c[2], c[1]], [c[2], 0, -c[0]], [-c[1], c[0], 0]])
    return np.eye(3) + K + K @ K / (1.0 + n[2])


# --- container properties -------------------------------------------------------------------


@pytest.mark.parametrize(("R", "h"), [(0.035, 0.05), (0.04, 0.02), (0.1, 0.3)])
def test_natural_frequency_and_pendulum_length(R: float, h: float) -> None:
    c = Container(radius=R, fill_height=h)
    omega = omega_formula(R, h)
    assert c.natural_frequency == pytest.approx(omega, rel=1e-12)
    assert c.natural_frequency_hz == pytest.approx(omega / (2 * math.pi), rel=1e-12)
    assert c.pendulum_length == pytest.approx(G / omega**2, rel=1e-12)


def test_default_glass_numbers() -> None:
    c = Container()
    assert c.natural_frequency == pytest.approx(22.6, abs=0.1)  # about 3.6 Hz
    assert c.natural_frequency_hz == pytest.approx(3.6, abs=0.05)
    assert 0.004 < c.damping < 0.008  # ~0.006 for water in a 7 cm glass


def test_damping_formula() -> None:
    R, h, nu = 0.035, 0.05, 1.0e-6
    hr = h / R
    bracket = 1 + 0.318 / math.sinh(1.84 * hr) * (1 + (1 - hr) / math.cosh(1.84 * hr))
    zeta = 0.79 * math.sqrt(nu) * R ** (-0.75) * G ** (-0.25) * bracket
    c = Container(radius=R, fill_height=h, kinematic_viscosity=nu)
    assert c.damping == pytest.approx(zeta, rel=1e-12)
    assert 0 < c.damping < 0.02
    # viscous boundary-layer damping scales with sqrt(nu)
    c4 = Container(radius=R, fill_height=h, kinematic_viscosity=4 * nu)
    assert c4.damping == pytest.approx(2 * c.damping, rel=1e-12)
    assert Container(damping_ratio=0.1).damping == 0.1
    assert Container(damping_ratio=0.0).damping == 0.0
    l, zeta_p, omega = Container().pendulum_params
    assert (l, zeta_p, omega) == (c.pendulum_length, c.damping, c.natural_frequency)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"radius": 0.0}, "radius"),
        ({"radius": -0.01}, "radius"),
        ({"fill_height": float("nan")}, "fill_height"),
        ({"kinematic_viscosity": float("inf")}, "kinematic_viscosity"),
        ({"g": 0.0}, "g"),
        ({"damping_ratio": -0.1}, "damping_ratio"),
        ({"damping_ratio": 1.0}, "damping_ratio"),  # [0, 1), as LiquidModel's
        ({"kinematic_viscosity": 0.1}, "kinematic_viscosity"),  # formula: 1.82, past its range
        ({"radius": "big"}, "radius"),
    ],
)
def test_container_validation(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field) as err:
        Container(**kwargs)
    assert repr(next(iter(kwargs.values()))) in str(err.value)


# --- pendulum functions ---------------------------------------------------------------------


def test_step_function_numeric_and_symbolic() -> None:
    F = pendulum_step_function()
    assert F is pendulum_step_function()  # built once
    assert isinstance(F, ca.Function) and isinstance(pendulum_rhs(), ca.Function)
    assert [F.size1_in(i) for i in range(5)] == [6, 3, 3, 3, 1]
    assert F.size1_out(0) == 6
    # symbolic use: embeds in SX and MX graphs
    s, a, w, p, h = (ca.SX.sym(n, k) for n, k in (("s", 6), ("a", 3), ("w", 3), ("p", 3), ("h", 1)))
    assert isinstance(F(s, a, w, p, h), ca.SX)
    assert isinstance(F(ca.MX.sym("s", 6), ca.MX.sym("a", 3), np.zeros(3), [1, 0, 1], 0.1), ca.MX)
    # numeric use from numpy: r stays unit, rdot stays tangent
    state = np.array([0.3, 0.0, -1.0, 0.0, 1.0, 0.2])
    a_p, params = np.array([1.0, 2.0, 0.0]), Container().pendulum_params
    out = np.asarray(F(state, a_p, np.zeros(3), params, 1e-3)).ravel()
    assert np.linalg.norm(out[:3]) == pytest.approx(1.0, abs=1e-12)
    assert out[:3] @ out[3:] == pytest.approx(0.0, abs=1e-12)


def test_rhs_matches_pendulum_physics() -> None:
    """Small angle: acceleration -omega^2 theta; tilted effective gravity: r along g_vec - a_p."""
    c = Container(damping_ratio=0.0)
    l, _, omega = c.pendulum_params
    f = pendulum_rhs()
    th = 1e-4
    state = np.array([math.sin(th), 0.0, -math.cos(th), 0.0, 0.0, 0.0])
    rdd = np.asarray(f(state, np.zeros(3), np.zeros(3), c.pendulum_params)).ravel()[3:]
    assert rdd[0] == pytest.approx(-(omega**2) * th, rel=1e-6)
    a = np.array([0.0, 3.0, 0.0])
    r_eq = np.array([0.0, -a[1], -G]) / math.hypot(a[1], G)
    rdd = np.asarray(f(np.r_[r_eq, 0, 0, 0], a, np.zeros(3), [l, 0.0, omega])).ravel()[3:]
    assert np.allclose(rdd, 0.0, atol=1e-12)


def test_surface_angle_shapes() -> None:
    z = np.array([0.0, 0.0, 1.0])
    assert surface_angle(np.array([0.0, 0.0, -1.0]), z) == pytest.approx(0.0)
    ang = np.radians([0.0, 10.0, 45.0])
    r = np.stack([np.zeros(3), -np.sin(ang), -np.cos(ang)], axis=1)
    assert surface_angle(r, z).shape == (3,)
    assert np.allclose(surface_angle(r, z), ang)
    assert np.allclose(surface_angle(r, np.tile(z, (3, 1))), ang)


# --- simulations ----------------------------------------------------------------------------


def test_free_oscillation_frequency() -> None:
    """Undamped, container at rest, 2 deg initial surface angle: oscillates at omega1."""
    c = Container(damping_ratio=0.0)
    th0 = math.radians(2.0)
    t, x, R = at_rest(1.0)
    res = simulate_slosh(t, x, R, c, hold=2.0, r0=np.array([math.sin(th0), 0.0, -math.cos(th0)]))
    assert isinstance(res, SloshResult)
    omega_meas = zero_crossing_frequency(res.t, res.r[:, 0])
    err = omega_meas / c.natural_frequency - 1
    print(
        f"free oscillation: omega {omega_meas:.4f} vs {c.natural_frequency:.4f} rad/s ({err:+.2e})"
    )
    assert abs(err) < 0.01
    assert res.angle_deg.max() == pytest.approx(2.0, rel=1e-3)  # energy conserved, no damping
    assert np.allclose(res.wave_height_mm, 1e3 * c.radius * np.tan(np.radians(res.angle_deg)))


def test_free_oscillation_via_step_function() -> None:
    c = Container(damping_ratio=0.0)
    F = pendulum_step_function()
    th0, h, n = math.radians(1.0), 1e-3, 3000
    states = np.empty((n + 1, 6))
    states[0] = [math.sin(th0), 0, -math.cos(th0), 0, 0, 0]
    for k in range(n):
        states[k + 1] = np.asarray(F(states[k], np.zeros(3), np.zeros(3), c.pendulum_params, h))[
            :, 0
        ]
    omega_meas = zero_crossing_frequency(h * np.arange(n + 1), states[:, 0])
    assert omega_meas == pytest.approx(c.natural_frequency, rel=0.01)


def test_a_model_too_stiff_for_the_rate_is_refused() -> None:
    """RK4 at 1 kHz: a free oscillation with h omega = 0.4 (just inside MAX_STEP_STIFFNESS)
    still has the closed-form frequency; at 0.6, or overdamped with a fast root of that size,
    it is a ValueError naming the rate it needs (the NaN slosh of a frequency scaled by 1e6 was
    scored under 'success')."""
    t, x, R = at_rest(1.0)
    th0 = math.radians(1.0)
    r0 = np.array([math.sin(th0), 0.0, -math.cos(th0)])
    g = Container().g
    omega = 400.0
    res = simulate_slosh(t, x, R, hold=0.5, r0=r0, params=np.array([g / omega**2, 0.0, omega]))
    assert zero_crossing_frequency(res.t, res.r[:, 0]) == pytest.approx(omega, rel=0.01)
    for zeta, omega in ((0.0, 600.0), (10.0, 50.0)):  # |lambda| h = 0.6, 0.997
        with pytest.raises(ValueError, match=r"needs an integration rate of at least [0-9.]+ Hz"):
            simulate_slosh(t, x, R, r0=r0, params=np.array([g / omega**2, zeta, omega]))
    with pytest.raises(ValueError, match="the modal reference: a mode of"):
        simulate_modes(t, x, R, frequency_scale=30.0)  # the first mode at 678 rad/s


def test_damped_free_oscillation_decay() -> None:
    """Envelope decays as exp(-zeta omega t) (damping on motion relative to the container)."""
    zeta = 0.05
    c = Container(damping_ratio=zeta)
    t, x, R = at_rest(0.5)
    th0 = math.radians(1.0)
    res = simulate_slosh(t, x, R, c, hold=1.5, r0=np.array([math.sin(th0), 0, -math.cos(th0)]))
    y = res.r[:, 0]
    peaks = np.nonzero((y[1:-1] > y[:-2]) & (y[1:-1] >= y[2:]))[0] + 1
    slope = np.polyfit(res.t[peaks], np.log(y[peaks]), 1)[0]
    assert -slope == pytest.approx(zeta * c.natural_frequency, rel=0.01)


def test_rotating_container_drags_liquid_by_damping() -> None:
    """Container turning about world x at a constant rate W (axis through its origin).

    The damping acts on the liquid's motion relative to the container, so in steady state the
    surface normal (in world) lags the vertical by phi = 2 zeta W / omega, towards the turn;
    the surface angle relative to the container is the container tilt minus phi.
    """
    zeta, W, T = 0.5, 0.5, 1.0
    c = Container(damping_ratio=zeta)
    t = np.linspace(0.0, T, 101)
    R = np.stack(
        [[[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]] for a in W * t]
    )
    res = simulate_slosh(t, np.zeros((t.size, 3)), R, c, hold=0.0)
    tilt_dir = np.array([0.0, -1.0, 0.0])  # horizontal direction the axis leans towards
    phi = np.arctan2(-res.r @ tilt_dir, -res.r[:, 2])
    window = (res.t > 0.5) & (res.t < 0.9)
    expected = 2 * zeta * W / c.natural_frequency
    assert phi[window].mean() == pytest.approx(expected, rel=0.03)
    relative = np.radians(res.angle_deg[window])
    assert np.allclose(relative, W * res.t[window] - phi[window], atol=2e-3 * W)


@pytest.mark.parametrize("uniform", [True, False])
def test_constant_lateral_acceleration_settles_at_atan_a_over_g(uniform: bool) -> None:
    a, T = 2.0, 3.0
    c = Container(damping_ratio=0.2)
    if uniform:
        t = np.linspace(0.0, T, 301)
    else:  # three-point non-uniform second differences are exact for quadratics
        rng = np.random.default_rng(0)
        t = np.concatenate([[0.0], np.sort(rng.uniform(0.0, T, 250)), [T]])
    x = np.zeros((t.size, 3))
    x[:, 1] = 0.5 * a * t**2
    R = np.tile(np.eye(3), (t.size, 1, 1))
    res = simulate_slosh(t, x, R, c, hold=0.0)
    window = (res.t > T - 0.3) & (res.t < T - 0.01)
    settle = res.angle_deg[window].mean()
    expected = math.degrees(math.atan(a / G))
    print(f"settle angle {settle:.4f} deg vs atan(a/g) = {expected:.4f} deg")
    assert settle == pytest.approx(expected, rel=0.01)
    assert np.ptp(res.angle_deg[window]) < 1e-3 * expected
    # the liquid leans against the acceleration: surface normal tilted towards +y
    assert np.all(-res.r[window, 1] > 0)


def min_jerk_transport(tilted: bool, L: float = 0.5, T: float = 2.0, dt: float = 0.01):
    """0.5 m along +y in 2 s; R(t) takes e_z onto a(t) + g e_z when tilted (quasi-static law)."""
    t = np.arange(0.0, T + dt / 2, dt)
    s = t / T
    x = np.zeros((t.size, 3))
    x[:, 1] = L * (10 * s**3 - 15 * s**4 + 6 * s**5)
    a = L / T**2 * (60 * s - 180 * s**2 + 120 * s**3)
    R = np.tile(np.eye(3), (t.size, 1, 1))
    if tilted:
        for k, ak in enumerate(a):
            R[k] = rotation_taking_ez_to(np.array([0.0, ak, G]) / math.hypot(ak, G))
    return t, x, R


def tilt_angle_of_law(t: np.ndarray, L: float = 0.5, T: float = 2.0) -> np.ndarray:
    """theta_c(t) = atan(a(t)/g) [rad] of the tilt law (zero outside the motion)."""
    s = np.clip(t / T, 0.0, 1.0)
    return np.arctan2(L / T**2 * (60 * s - 180 * s**2 + 120 * s**3), G)


@pytest.mark.parametrize("offset_over_l", [0.0, 0.5, 1.0])
def test_tilt_law_leaves_jerk_step_slosh(offset_over_l: float) -> None:
    """Min-jerk transport with the quasi-static tilt law, no damping.

    Linearized, with e = phi - theta_c the surface angle relative to the container (phi the
    pendulum angle, theta_c = atan(a/g) the container tilt, d the pivot height above the
    origin):  e'' + omega^2 e = (d/l - 1) theta_c''.  theta_c' jumps by j0/g at the start
    (j0 = 60 L/T^3), an impulse in theta_c'' that leaves a free oscillation of amplitude
    |1 - d/l| A, A = j0/(g omega), on top of a slowly varying quasi-static offset
    (d/l - 1) theta_c''/omega^2 (the snap term). The physically right comparison near the start
    is therefore the oscillation amplitude, half the peak-to-peak of e over the first 0.5 s,
    not the peak |e| (which adds the offset: about +10 % here). After arrival the start and
    end jerk steps (and the snap) superpose with phases set by omega T, so the residual is not
    A but |1 - d/l| omega |int theta_c(t) exp(i omega t) dt| (Fourier transform of the tilt).
    d = l (the bob at the container origin) makes the tilt law exactly
    slosh-free in continuous time: the bob then moves with the origin x(t), and z_c parallel
    to a + g e_z is the rod direction that goes with it.
    """
    L, T = 0.5, 2.0
    c = Container(damping_ratio=0.0)
    omega, l = c.natural_frequency, c.pendulum_length
    A = 60 * L / T**3 / (G * omega)
    gain = abs(1.0 - offset_over_l)
    res = simulate_slosh(*min_jerk_transport(True), c, hold=1.0, pivot_offset=offset_over_l * l)
    phi = np.arctan2(-res.r[:, 1], -res.r[:, 2])  # surface normal angle from vertical, towards +y
    e = phi - tilt_angle_of_law(res.t)
    start = (res.t >= 0.0) & (res.t <= 0.5)
    amp_start = (e[start].max() - e[start].min()) / 2
    tq = np.linspace(0.0, T, 200_001)
    residual_pred = (
        gain * omega * abs(np.trapezoid(tilt_angle_of_law(tq) * np.exp(1j * omega * tq), tq))
    )
    after = res.t > T
    amp_after = (e[after].max() - e[after].min()) / 2
    print(
        f"d/l={offset_over_l}: start amplitude {math.degrees(amp_start):.4f} deg "
        f"(peak {math.degrees(np.abs(e[start]).max()):.4f}) vs {gain}*j0/(g w) = "
        f"{math.degrees(gain * A):.4f} deg; residual {math.degrees(amp_after):.4f} vs "
        f"{math.degrees(residual_pred):.4f} deg"
    )
    assert amp_start == pytest.approx(gain * A, abs=0.1 * A)
    assert amp_after == pytest.approx(residual_pred, abs=0.05 * A)
    assert res.max_angle_residual_deg == pytest.approx(
        math.degrees(np.abs(e[after]).max()), abs=1e-3
    )


@pytest.mark.parametrize("offset_over_l", [0.0, 0.5])
def test_tilting_beats_upright_transport(offset_over_l: float | None) -> None:
    c = Container(damping_ratio=0.0)
    d = None if offset_over_l is None else offset_over_l * c.pendulum_length
    tilted = simulate_slosh(*min_jerk_transport(True), c, pivot_offset=d)
    upright = simulate_slosh(*min_jerk_transport(False), c, pivot_offset=d)
    print(
        f"pivot_offset={d}: peak surface angle tilted {tilted.max_angle_motion_deg:.3f} deg, "
        f"upright {upright.max_angle_motion_deg:.3f} deg; residual tilted "
        f"{tilted.max_angle_residual_deg:.3f}, upright {upright.max_angle_residual_deg:.3f} deg"
    )
    # upright: quasi-static atan(a_max/g) = 4.2 deg plus the jerk-step oscillation
    a_max = 0.5 / 4.0 * 10 / math.sqrt(3)
    assert upright.max_angle_motion_deg > math.degrees(math.atan(a_max / G))
    assert tilted.max_angle_motion_deg <= 0.35 * upright.max_angle_motion_deg
    assert tilted.t_arrival == 2.0 and tilted.t[-1] == pytest.approx(3.0)


# --- input validation -----------------------------------------------------------------------


def _good() -> dict:
    t, x, R = at_rest(1.0)
    return {"t": t, "x": x, "R": R}


def _with(**changes) -> dict:
    kw = _good()
    kw.update(changes)
    return kw


def _nan_at(arr: np.ndarray, idx: tuple) -> np.ndarray:
    arr = arr.copy()
    arr[idx] = np.nan
    return arr


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (_with(t=np.zeros((11, 1))), r"t must have shape \(N\+1,\)"),
        (_with(t=np.array([0.0])), r"t must have shape"),
        (_with(x=np.zeros((11, 2))), r"x must have shape \(N\+1, 3\) = \(11, 3\)"),
        (_with(x=np.zeros((10, 3))), r"x must have shape"),
        (_with(R=np.zeros((11, 3))), r"R must have shape \(N\+1, 3, 3\)"),
        (_with(t=_nan_at(np.linspace(0, 1, 11), (3,))), r"t must be finite.*\[3\]"),
        (_with(x=_nan_at(np.zeros((11, 3)), (2, 1))), r"x must be finite.*\[2, 1\]"),
        (_with(R=_nan_at(np.tile(np.eye(3), (11, 1, 1)), (4, 0, 0))), r"R must be finite"),
        (_with(t=np.r_[np.linspace(0, 1, 10), 1.0]), r"strictly increasing.*t\[9\]"),
        (_with(t=np.linspace(1, 0, 11)), r"strictly increasing"),
        (_with(R=np.tile(2 * np.eye(3), (11, 1, 1))), r"R\[0\] is not a rotation"),
        (_with(R=np.tile(-np.eye(3), (11, 1, 1))), r"not a rotation"),
        (_with(R=np.stack(5 * [np.eye(3)] + [np.diag([-1.0, -1, 1])] + 5 * [np.eye(3)])), "3 rad"),
        (_with(rate=999.0), r"rate must be .* >= 1000 Hz, got 999.0"),
        (_with(rate=float("nan")), r"rate"),
        (_with(hold=-1.0), r"hold must be"),
        (_with(container="glass"), r"container must be"),
        (_with(r0=np.zeros(3)), r"r0 must be"),
        (_with(r0=np.ones(2)), r"r0 must be"),
        (_with(pivot_offset=float("nan")), r"pivot_offset"),
    ],
)
def test_bad_input_raises(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        simulate_slosh(**kwargs)


def test_rate_sets_steps_and_samples() -> None:
    t, x, R = at_rest(1.0)
    res = simulate_slosh(t, x, R, hold=0.5, rate=2000.0)
    # one virtual rest interval (0.1 s) before t[0], the 1 s motion, then the 0.5 s hold
    assert res.t[0] == pytest.approx(-0.1)
    assert res.t[-1] == pytest.approx(1.5)
    assert np.diff(res.t).max() <= 1 / 2000 + 1e-12
    assert res.t.size == round(1.6 * 2000) + 1
    assert res.r.shape == (res.t.size, 3)
    assert res.max_angle_motion_deg == 0.0 and res.max_wave_residual_mm == 0.0
