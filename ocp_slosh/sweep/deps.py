"""The optional dependencies of sweeps (the ``sweep`` extra), imported only when used."""

from __future__ import annotations

import importlib
from types import ModuleType

EXTRA = 'pip install "ocp-slosh[sweep]"'


def require(module: str, purpose: str) -> ModuleType:
    """Import ``module``; ImportError naming the extra that installs it when it is missing."""
    try:
        return importlib.import_module(module)
    except ImportError as err:
        top = module.split(".")[0]
        raise ImportError(
            f"{purpose} needs the package {top!r}, which is not installed: {EXTRA}"
        ) from err
