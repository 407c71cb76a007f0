"""A CasADi Function evaluated in place on numpy arrays: no argument conversion, no output
allocation (``Function.buffer``). Used by the controllers, whose step is one such call."""

from __future__ import annotations

import casadi as ca
import numpy as np


class BufferedCall:
    """``function`` bound to numpy arrays it owns: ``args[i]`` are its inputs, ``out[i]`` its
    outputs (flat, column-major), written by :meth:`evaluate`.

    ``vm``: the same Function on CasADi's VM, evaluated instead when a compiled ``function``
    fails (a compiled QP that fails returns early, without its outputs).
    """

    def __init__(self, function: ca.Function, vm: ca.Function | None = None) -> None:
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

    def outcome(self) -> tuple[bool, str]:
        """(success, status) of the last evaluation, from the solver's stats (the VM) or the
        return code (compiled: on failure the step is redone on the VM and its stats read)."""
        code = self._buf.ret()
        if not self.compiled:
            stats = self._buf.stats()
            return bool(stats.get("success", True)) and code == 0, str(
                stats.get("return_status", "unknown")
            )
        if code == 0:
            return True, "success (compiled)"
        for a, v in zip(self.out, self.vm(*self.args), strict=True):
            a[:] = np.asarray(v).ravel(order="F")
        stats = self.vm.stats()
        return bool(stats.get("success", False)), str(stats.get("return_status", f"code {code}"))
