"""ocp-slosh: slosh-free liquid transport with robot arms on CasADi and Pinocchio.

>>> import ocp_slosh as osl
>>> problem = osl.problems.load("A")
>>> traj = osl.run_receding(problem, zeta=0.3)
"""

from pathlib import Path as _Path

from . import contract, liquid, minjerk
from .constraints import ConstraintSet, constraint_violations
from .liquid import Container
from .liquid_model import LiquidModel
from .problem import Problem
from .robot import Robot
from .simulate import simulate  # eager: the submodule of the same name must not shadow it
from .trajectory import Trajectory

__version__ = "0.1.0"

# In a source checkout problems/ and solvers/ sit beside this folder (an install maps them
# into the package): let them import as ocp_slosh.problems / ocp_slosh.solvers from there too.
# The test command `python -m pytest` in a checkout needs it with a non-editable install:
# `python -m` puts the checkout first on sys.path before pytest reads any setting, so this
# folder shadows the installed package, and no pytest import mode or pythonpath setting
# removes that entry (`python -P`, Python >= 3.11 only, or the `pytest` script would). An
# editable install maps both folders itself and works without this.
_root = _Path(__file__).resolve().parent.parent
if (_root / "pyproject.toml").is_file() and (_root / "solvers" / "receding.py").is_file():
    __path__.append(str(_root))  # noqa: F821 - the package's own __path__


def __getattr__(name: str):  # lazy: solvers and problems depend on the core, not the reverse
    if name in ("problems", "solvers", "sweep"):
        import importlib

        return importlib.import_module(f"ocp_slosh.{name}")
    if name in ("run_receding", "plan_offline", "run_mpc"):
        from . import solvers

        return getattr(solvers, name)
    if name in ("evaluate", "Metrics"):
        from . import metrics

        return getattr(metrics, name)
    raise AttributeError(f"module 'ocp_slosh' has no attribute {name!r}")


__all__ = [
    "ConstraintSet",
    "Container",
    "LiquidModel",
    "contract",
    "simulate",
    "Problem",
    "Robot",
    "Trajectory",
    "constraint_violations",
    "liquid",
    "minjerk",
    "problems",
    "solvers",
    "sweep",
    "run_receding",
    "plan_offline",
    "run_mpc",
    "evaluate",
    "Metrics",
]
