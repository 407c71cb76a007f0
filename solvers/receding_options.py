"""Options of the receding QP: its QP plugins and the variants (the paper's QP as written,
and the default). See :class:`ocp_slosh.solvers.receding.RecedingQP` for their meaning."""

from __future__ import annotations

from typing import Any

import casadi as ca

from ocp_slosh.validation import one_of, positive

#: QP plugins known to work here, with the options that make them exact enough
QP_PLUGINS: dict[str, dict[str, Any]] = {
    "qpoases": {"printLevel": "none", "sparse": False, "schur": False},
    "daqp": {},
    "osqp": {
        "osqp": {
            "eps_abs": 1e-10,
            "eps_rel": 1e-10,
            "max_iter": 20000,
            "polish": True,
            "verbose": False,
        },
        "warm_start_primal": True,
        "warm_start_dual": True,
    },
    "proxqp": {"proxqp": {"eps_abs": 1e-10, "max_iter": 2000, "verbose": False}},
    "qrqp": {"print_iter": False, "print_header": False, "print_info": False},
}

#: the options of ``variant="paper"``: the paper's QP as written
PAPER_VARIANT: dict[str, Any] = {
    "gradient": "fd",
    "linearize": "measured",
    "history": "measured",
    "acceleration_smoothing": 0.0,
}
#: the options of ``variant="default"``
DEFAULT_VARIANT: dict[str, Any] = {
    "gradient": "ad",
    "linearize": "predicted",
    "history": "commanded",
    "acceleration_smoothing": 1.5e-2,
}
VARIANTS = ("default", "paper")
#: the defaults of the options that both variants share
SHARED_DEFAULTS: dict[str, Any] = {"tilt_acceleration": "predicted", "cone_fraction": 0.0}


def plugin_options(solver: str, solver_options: dict[str, Any] | None) -> dict[str, Any]:
    """The conic plugin's options: the known-good ones, the user's, no error on failure
    (failures are read from the solver's stats and reported in the step's status)."""
    if solver not in QP_PLUGINS or not ca.has_conic(solver):
        available = [p for p in QP_PLUGINS if ca.has_conic(p)]
        raise ValueError(f"unknown QP solver {solver!r}; expected one of {available}")
    if solver_options is not None and not isinstance(solver_options, dict):
        raise ValueError(
            f"solver_options must be a dict of {solver!r} options, got {solver_options!r}"
        )
    return {**QP_PLUGINS[solver], **(solver_options or {}), "error_on_fail": False}


def variant_options(variant: str, **given: Any) -> dict[str, Any]:
    """The variant's options with the ones ``given`` (not None) overriding them, checked:
    gradient, linearize, history, acceleration_smoothing, tilt_acceleration, cone_fraction."""
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
    base = PAPER_VARIANT if variant == "paper" else DEFAULT_VARIANT
    opts = {**SHARED_DEFAULTS, **base, **{k: v for k, v in given.items() if v is not None}}
    one_of("gradient", opts["gradient"], ("ad", "fd"))
    one_of("linearize", opts["linearize"], ("predicted", "measured"))
    one_of("history", opts["history"], ("commanded", "measured"))
    one_of("tilt_acceleration", opts["tilt_acceleration"], ("predicted", "commanded"))
    opts["acceleration_smoothing"] = positive(
        opts["acceleration_smoothing"], "acceleration_smoothing", allow_zero=True
    )
    fraction = positive(opts["cone_fraction"], "cone_fraction", allow_zero=True)
    if fraction > 1:
        raise ValueError(f"cone_fraction must lie in [0, 1], got {opts['cone_fraction']!r}")
    opts["cone_fraction"] = fraction
    return opts
