"""Hypothesis properties of simulate_slosh: invariances that any correct liquid model has."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ocp_slosh.liquid import Container, simulate_slosh
from ocp_slosh.minjerk import rest_to_rest


def _rz(phi: float) -> np.ndarray:
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@settings(max_examples=25, deadline=None)
@given(
    dx=st.floats(-0.4, 0.4),
    dy=st.floats(-0.4, 0.4),
    duration=st.floats(0.6, 2.0),
    phi=st.floats(-np.pi, np.pi),
    offset=st.lists(st.floats(-2.0, 2.0), min_size=3, max_size=3),
)
def test_slosh_is_invariant_to_translation_and_heading(dx, dy, duration, phi, offset) -> None:
    """An upright glass carried along a minimum-jerk line: the surface angle does not depend
    on where the motion starts nor on its heading (the glass and gravity are symmetric about
    the vertical), and it is finite and >= 0."""
    t = np.linspace(0.0, duration, 101)
    x, _, _ = rest_to_rest(np.zeros(3), np.array([dx, dy, 0.0]), duration, t[:, None])
    R = np.repeat(np.eye(3)[None], len(t), axis=0)
    glass = Container()
    base = simulate_slosh(t, x, R, glass, hold=0.3)
    moved = simulate_slosh(t, x + np.asarray(offset), R, glass, hold=0.3)
    Rz = _rz(phi)
    turned = simulate_slosh(t, x @ Rz.T, np.einsum("ij,njk->nik", Rz, R), glass, hold=0.3)
    assert np.all(np.isfinite(base.angle_deg)) and np.all(base.angle_deg >= 0.0)
    assert np.allclose(moved.angle_deg, base.angle_deg, atol=1e-9)
    assert np.allclose(turned.angle_deg, base.angle_deg, atol=1e-7)
    if dx == 0.0 and dy == 0.0:
        assert base.max_angle_motion_deg < 1e-9  # no motion, no slosh
