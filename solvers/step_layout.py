"""The receding QP step's parameter vector ``p`` by name: the controller's state (measured q,
previous command, container position history, liquid observer, previous rotation) and the
step's numbers from the shared constraint set, as CasADi symbols, as parts of an MX vector
and as numpy views into the controller's buffer. Units: SI; world frame, z up."""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import casadi as ca
import numpy as np

from ocp_slosh.constraints import ConstraintSet

#: the step numbers of :func:`step_numbers`, in ``p``'s order
STEP_NUMBERS = ("w1", "w1_prev", "w2_prev", "w2", "bounds")


@dataclass
class StepParameters:
    """The parts of the step's parameter vector ``p``, in its order.

    Each field holds the same kind of object: CasADi symbols (building), MX parts of ``p``
    (the fused step) or numpy views into the controller's ``p`` (the control loop, where
    writing a field writes ``p``). Matrices are column-major, as CasADi stores them.
    """

    q: Any  #: measured joint positions at t_k [rad], (n,)
    u_prev: Any  #: previous command u_{k-1} [rad/s], (n,)
    history: Any  #: container positions x_{k-3}, x_{k-2}, x_{k-1}, x_k [m], columns of (3, 4)
    measured: Any  #: 1: x_k from fk(q) (measured history); 0: x_k from the history
    w1: Any  #: step k's replan weights (velocity corridor), (4,)
    w1_prev: Any  #: step k-1's replan weights, (4,)
    w2_prev: Any  #: step k-1's two-step weights (its acceleration corridor), (4,)
    w2: Any  #: step k's two-step weights (the predicted a_{k+1}), (4,)
    bounds: Any  #: velocity half-width_k [m/s], acceleration half-width_{k-1} [m/s^2],
    #: 1 if step k-1's acceleration corridor is active, 1 at the last step (put-down)
    observer: Any  #: pendulum observer state at t_{k-1} (r [-], r' [1/s]), (6,)
    R_prev: Any  #: container rotation at t_{k-1}, (3, 3)

    @staticmethod
    def shapes(n: int) -> dict[str, tuple[int, int]]:
        """Shape of each part for a robot with ``n`` joints."""
        return {
            "q": (n, 1),
            "u_prev": (n, 1),
            "history": (3, 4),
            "measured": (1, 1),
            "w1": (4, 1),
            "w1_prev": (4, 1),
            "w2_prev": (4, 1),
            "w2": (4, 1),
            "bounds": (4, 1),
            "observer": (6, 1),
            "R_prev": (3, 3),
        }

    def parts(self) -> list[Any]:
        return [getattr(self, f.name) for f in fields(self)]


@dataclass(frozen=True)
class StepLayout:
    """Where each :class:`StepParameters` part sits in the flat vector ``p``."""

    shapes: dict[str, tuple[int, int]]
    slices: dict[str, slice]
    size: int

    @classmethod
    def for_joints(cls, n: int) -> StepLayout:
        shapes = StepParameters.shapes(n)
        slices, start = {}, 0
        for name, (rows, cols) in shapes.items():
            slices[name] = slice(start, start + rows * cols)
            start += rows * cols
        return cls(shapes, slices, start)

    @property
    def numbers(self) -> slice:
        """The step numbers (w1 .. bounds): one row of ``RecedingQP``'s per-step table."""
        return slice(self.slices[STEP_NUMBERS[0]].start, self.slices[STEP_NUMBERS[-1]].stop)

    def symbols(self) -> StepParameters:
        return StepParameters(**{k: ca.SX.sym(k, *s) for k, s in self.shapes.items()})

    def split(self, p: ca.MX) -> StepParameters:
        """The parts of an MX vector ``p``, reshaped (one vertsplit node)."""
        offsets = [0] + [s.stop for s in self.slices.values()]
        parts = ca.vertsplit(p, offsets)
        return StepParameters(
            **{k: ca.reshape(v, *s) for (k, s), v in zip(self.shapes.items(), parts, strict=True)}
        )

    def views(self, p: np.ndarray) -> StepParameters:
        """Numpy views into ``p`` (matrices as column-major views)."""
        return StepParameters(
            **{
                k: p[self.slices[k]].reshape(s, order="F") if s[1] > 1 else p[self.slices[k]]
                for k, s in self.shapes.items()
            }
        )


def step_numbers(cs: ConstraintSet, k: int) -> tuple:
    """The numbers step k of the receding QP needs from the shared constraint set:
    (w1_k, w1_{k-1}, w2_{k-1}, w2_k, velocity half-width_k, acceleration half-width_{k-1},
    1 if step k-1's acceleration corridor is active else 0, 1 at the last step else 0)."""
    steps = cs.steps
    prev = steps[k - 1] if k >= 1 else None
    if prev is not None and prev.acceleration_active:
        w1p, w2p, half_a, active = prev.w1, prev.w2, prev.half_acceleration, 1.0
    else:
        w1p, w2p, half_a, active = np.zeros(4), np.zeros(4), 1e9, 0.0
    put_down = 1.0 if k == cs.grid.N - 1 else 0.0  # the last step ends at rest
    return steps[k].w1, w1p, w2p, steps[k].w2, steps[k].half_velocity, half_a, active, put_down


def step_number_table(cs: ConstraintSet) -> np.ndarray:
    """:func:`step_numbers` of every step k = 0..N-1, flat in ``p``'s order: (N, 20)."""
    rows = [
        np.concatenate([a if np.ndim(a) else [a] for a in step_numbers(cs, k)])
        for k in range(cs.grid.N)
    ]
    return np.array(rows)
