"""A CasADi Function evaluated in place on numpy arrays: no argument conversion, no output
allocation (``Function.buffer``). Used by the controllers, whose step is one such call."""

from __future__ import annotations

import casadi as ca
import numpy as np

#: DAQP's exit flags (its constants.h), which CasADi's daqp plugin reports as the bare number
DAQP_EXIT = {
    1: "optimal",
    2: "soft optimal",
    -1: "infeasible",
    -2: "cycling",
    -3: "unbounded",
    -4: "iteration limit",
    -5: "nonconvex",
    -6: "overdetermined initial active set",
}


def status_names(solver: str) -> dict[str, str]:
    """Readable return statuses of a CasADi QP plugin whose stats give a bare code (daqp:
    "1" -> "1 (optimal)"); empty for plugins that report words."""
    if solver != "daqp":
        return {}
    return {str(code): f"{code} ({name})" for code, name in DAQP_EXIT.items()}


class BufferedCall:
    """``function`` bound to numpy arrays it owns: ``args[i]`` are its inputs, ``out[i]`` its
    outputs (flat, column-major), written by :meth:`evaluate`.

    ``vm``: the same Function on CasADi's VM, evaluated instead when a compiled ``function``
    fails (a compiled QP that fails returns early, without its outputs). ``solver``: the QP
    plugin inside, whose bare return codes :meth:`outcome` puts in words (:func:`status_names`).
    """

    def __init__(
        self, function: ca.Function, vm: ca.Function | None = None, solver: str = ""
    ) -> None:
        self.function = function
        self.vm = function if vm is None else vm
        self._buf, self.raw_evaluate = function.buffer()
        self.args = [np.zeros(function.nnz_in(i)) for i in range(function.n_in())]
        self.out = [np.zeros(function.nnz_out(i)) for i in range(function.n_out())]
        for i, a in enumerate(self.args):
            self._buf.set_arg(i, memoryview(a))
        for i, a in enumerate(self.out):
            self._buf.set_res(i, memoryview(a))
        self.compiled = function.class_name() == "External" or function is not self.vm
        self.status_names = status_names(solver)  # the QP plugin's codes -> words

    def outcome(self) -> tuple[bool, str]:
        """(success, status) of the last evaluation, from the solver's stats (the VM) or the
        return code (compiled: on failure the step is redone on the VM and its stats read)."""
        code = self._buf.ret()
        if not self.compiled:
            stats = self._buf.stats()
            status = str(stats.get("return_status", "unknown"))
            return bool(stats.get("success", True)) and code == 0, self.status_names.get(
                status, status
            )
        if code == 0:
            return True, "success (compiled)"
        for a, v in zip(self.out, self.vm(*self.args), strict=True):
            a[:] = np.asarray(v).ravel(order="F")
        stats = self.vm.stats()
        status = str(stats.get("return_status", f"code {code}"))
        return bool(stats.get("success", False)), self.status_names.get(status, status)
