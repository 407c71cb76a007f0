"""The upright cylindrical container with its liquid: geometry, liquid, and the parameters of
the liquid's first sloshing mode (natural frequency, equivalent pendulum length, damping) that
the equivalent pendulum of :mod:`ocp_slosh.liquid` takes."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

XI_1 = 1.8412  # first zero of J1': first antisymmetric mode of an upright cylinder
DEFAULT_FREEBOARD = 0.04  # [m] rim above the liquid at rest when no height is given


def _check_number(owner: str, name: str, value: object, allow_zero: bool = False) -> float:
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    if ok:
        v = float(value)
        ok = math.isfinite(v) and (v > 0 or (allow_zero and v == 0))
    if not ok:
        kind = "non-negative" if allow_zero else "positive"
        raise ValueError(f"{owner}.{name} must be a {kind} finite number, got {value!r}")
    return float(value)


def check_damping_ratio(owner: str, value: object) -> float:
    """A first mode's damping ratio [-]: a number in [0, 1), an underdamped mode (the
    pendulum and its boundary-layer formula assume light damping); a ValueError naming
    ``owner``.damping_ratio otherwise."""
    ratio = _check_number(owner, "damping_ratio", value, allow_zero=True)
    if not ratio < 1:
        raise ValueError(f"{owner}.damping_ratio must lie in [0, 1), got {value!r}")
    return ratio


@dataclass(frozen=True)
class Container:
    """Upright cylindrical container with liquid.

    Args:
        radius: inner radius R [m].
        fill_height: liquid depth h [m].
        kinematic_viscosity: nu [m^2/s] (water 1e-6).
        damping_ratio: zeta [-] of the first mode; None -> Mikishev/Abramson formula.
        g: gravity [m/s^2].
        height: inner height of the container from its bottom to the rim [m]; the freeboard
            height - fill_height is what the wall elevation may use before the liquid spills.
            None (default): the rim ``DEFAULT_FREEBOARD`` (40 mm) above the liquid, i.e. 0.09 m
            for the default glass.
        glass_mass: mass of the empty glass [kg] (a wine glass, 0.15 kg).
        liquid_density: rho [kg/m^3] (water 1000).

    ``payload_mass`` (glass plus liquid, 0.342 kg for the default) is what the arm carries at
    the container frame for the joint torques of :mod:`ocp_slosh.dynamics`; the liquid's moving
    part is not coupled back into the arm's dynamics (it is far lighter than the arm).
    """

    radius: float = 0.035
    fill_height: float = 0.05
    kinematic_viscosity: float = 1.0e-6
    damping_ratio: float | None = None
    g: float = 9.81
    height: float | None = None
    glass_mass: float = 0.15
    liquid_density: float = 1000.0

    def __post_init__(self) -> None:
        for name in ("radius", "fill_height", "kinematic_viscosity", "g"):
            _check_number("Container", name, getattr(self, name))
        if self.damping_ratio is not None:
            check_damping_ratio("Container", self.damping_ratio)
        elif not self.damping < 1:  # the boundary-layer formula holds for light damping only
            raise ValueError(
                f"Container.kinematic_viscosity = {self.kinematic_viscosity!r} m^2/s gives a "
                f"damping ratio of {self.damping:.3g} by the boundary-layer formula, which "
                "holds for light damping (< 1) only: so viscous a liquid is not a lightly "
                "damped pendulum"
            )
        _check_number("Container", "glass_mass", self.glass_mass, allow_zero=True)
        _check_number("Container", "liquid_density", self.liquid_density)
        if self.height is None:
            object.__setattr__(self, "height", self.fill_height + DEFAULT_FREEBOARD)
        _check_number("Container", "height", self.height)
        if self.height <= self.fill_height:
            raise ValueError(
                f"Container.height must exceed fill_height = {self.fill_height!r} m (the liquid "
                f"must fit below the rim), got {self.height!r}"
            )

    @property
    def freeboard(self) -> float:
        """Rim height above the free surface at rest [m]: height - fill_height."""
        return self.height - self.fill_height

    @property
    def liquid_mass(self) -> float:
        """rho pi R^2 h [kg] (0.192 kg of water for the default glass)."""
        return self.liquid_density * math.pi * self.radius**2 * self.fill_height

    @property
    def payload_mass(self) -> float:
        """glass_mass + liquid_mass [kg]: the payload at the container frame."""
        return self.glass_mass + self.liquid_mass

    @property
    def natural_frequency(self) -> float:
        """omega1 [rad/s]: omega1^2 = (g xi / R) tanh(xi h / R), xi = 1.8412."""
        R, h = self.radius, self.fill_height
        return math.sqrt(self.g * XI_1 / R * math.tanh(XI_1 * h / R))

    @property
    def natural_frequency_hz(self) -> float:
        """omega1 / (2 pi) [Hz]."""
        return self.natural_frequency / (2.0 * math.pi)

    @property
    def pendulum_length(self) -> float:
        """l = g / omega1^2 [m]."""
        return self.g / self.natural_frequency**2

    @property
    def damping(self) -> float:
        """Damping ratio zeta [-] of the first mode.

        The given ``damping_ratio``, else the empirical formula for a flat-bottomed upright
        cylinder (Mikishev & Dorozhkin 1961, as given in H. N. Abramson (ed.), "The Dynamic
        Behavior of Liquids in Moving Containers", NASA SP-106, 1966, ch. 4; there as the
        logarithmic decrement 4.98 sqrt(nu) ..., divided here by 2 pi), with k = 1.84 h/R:
        zeta = 0.79 sqrt(nu) R^(-3/4) g^(-1/4) [1 + 0.318/sinh(k) (1 + (1 - h/R)/cosh(k))]
        """
        if self.damping_ratio is not None:
            return float(self.damping_ratio)
        R, hr = self.radius, self.fill_height / self.radius
        k = 1.0 + 0.318 / math.sinh(1.84 * hr) * (1.0 + (1.0 - hr) / math.cosh(1.84 * hr))
        return 0.79 * math.sqrt(self.kinematic_viscosity) * R**-0.75 * self.g**-0.25 * k

    @property
    def first_mode_lever(self) -> float:
        """L_1 = (2R/xi) tanh(xi h/(2R)) [m]: the lever arm of the first mode's forcing by the
        container's angular acceleration (Stokes-Zhukovsky potential of the rotating cylinder,
        projected on the mode; see :mod:`ocp_slosh.liquid_modes`)."""
        R, h = self.radius, self.fill_height
        return 2.0 * R / XI_1 * math.tanh(XI_1 * h / (2.0 * R))

    @property
    def pivot_offset(self) -> float:
        """Height of the equivalent pendulum's pivot above the free-surface centre [m]:
        l - L_1 (negative: below; -13.7 mm for the default glass). Pivoted there, the pendulum's
        response to the container's tilting equals the first mode's (linear potential flow);
        pivoted at the surface centre it would not feel rotation about that point at all."""
        return self.pendulum_length - self.first_mode_lever

    @property
    def pendulum_params(self) -> np.ndarray:
        """(l [m], zeta [-], omega1 [rad/s]): the ``params`` input of the pendulum functions."""
        return np.array([self.pendulum_length, self.damping, self.natural_frequency])
