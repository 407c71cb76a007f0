"""The objective shared by both solvers and the metrics.

J = mean_{k=1..N} m(q_k)/m_max - w_u mean_{k=0..N-1} ||u_k||^2, to be maximized
(w_u: the problem option ``regularization`` [1/(rad/s)^2]). The online QP maximizes the
step-k term m(q_{k+1})/m_max - w_u ||u_k||^2 greedily; the offline NLP maximizes J.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .problem import Problem


def normalized_manipulability(problem: Problem, q: np.ndarray) -> np.ndarray:
    """m(q_k)/m_max for joint positions (n_samples, nq)."""
    m = problem.robot.kinematics.manipulability.map(len(q))(np.asarray(q).T)
    return np.asarray(m).ravel() / problem.m_max


def shared_objective(problem: Problem, q: np.ndarray, u: np.ndarray) -> float:
    """J of a discrete trajectory (q: (N+1, nq), u: (N, nq)); higher is better."""
    w_u = problem.options["regularization"]
    return float(
        np.mean(normalized_manipulability(problem, q[1:]))
        - w_u * np.mean(np.sum(np.asarray(u) ** 2, axis=1))
    )
