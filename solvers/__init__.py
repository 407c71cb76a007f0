"""Solvers of ocp-slosh: the online receding QP, the offline horizon NLP (reference, Ipopt)
and its fast stage-wise backend (with its condensed interior point), the receding-horizon MPC
(``solvers.mpc``) and the replay of a plan as a controller (``PlanReplay``)."""

from .horizon import HorizonNLP, SolverError, plan_offline
from .interior_point import CondensedInteriorPoint
from .mpc import MPC, run_mpc
from .receding import QP_PLUGINS, RecedingQP, run_receding
from .replay import PlanReplay
from .stagewise import StagewiseNLP

__all__ = [
    "QP_PLUGINS",
    "CondensedInteriorPoint",
    "HorizonNLP",
    "MPC",
    "PlanReplay",
    "RecedingQP",
    "SolverError",
    "StagewiseNLP",
    "plan_offline",
    "run_receding",
    "run_mpc",
]
