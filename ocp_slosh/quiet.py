"""Silencing native libraries that print to standard output (the qpOASES licence banner), and
capturing what they print (urdfdom's parse errors on standard error)."""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
import tempfile
from collections.abc import Iterator


@contextlib.contextmanager
def quiet_stdout() -> Iterator[None]:
    """Silence standard output inside the block, at the Python and the C level.

    qpOASES prints a licence banner whenever CasADi creates one of its QP objects (at each
    QP Function's construction and first call). CasADi routes it through Python's
    ``sys.stdout``; native output that bypasses CasADi goes to file descriptor 1. Both are
    pointed at the null device here, and both are flushed before they are restored, so nothing
    leaks out of order.
    """
    for stream in {id(s): s for s in (sys.stdout, sys.__stdout__) if s is not None}.values():
        with contextlib.suppress(OSError, ValueError):
            stream.flush()
    with open(os.devnull, "w") as null, contextlib.redirect_stdout(null):
        try:
            saved = os.dup(1)
        except (OSError, ValueError):  # no fd 1 (e.g. closed): the Python level suffices
            yield
            return
        try:
            os.dup2(null.fileno(), 1)
            yield
        finally:
            sys.stdout.flush()
            _flush_c_stdio()
            os.dup2(saved, 1)
            os.close(saved)


@contextlib.contextmanager
def captured_native(fd: int, required: bool = False) -> Iterator[list[str]]:
    """Capture what is written to file descriptor ``fd`` (1: standard output, 2: standard
    error) inside the block: native libraries' writes, and Python's where ``sys.stdout`` /
    ``sys.stderr`` is that descriptor (not under pytest's or Jupyter's capture). The text is
    appended to the yielded list when the block ends. Where ``fd`` cannot be duplicated
    nothing is captured and the list stays empty, or with ``required`` an OSError is raised."""
    stream = sys.stdout if fd == 1 else sys.stderr
    captured: list[str] = []
    with contextlib.suppress(OSError, ValueError, AttributeError):
        stream.flush()
    try:
        saved: int | None = os.dup(fd)
    except (OSError, ValueError):
        if required:
            raise
        saved = None
    if saved is None:  # outside the handler: an error in the block is not chained onto it
        yield captured
        return
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        os.dup2(tmp.fileno(), fd)
        try:
            yield captured
        finally:
            with contextlib.suppress(OSError, ValueError, AttributeError):
                stream.flush()
            _flush_c_stdio()
            os.dup2(saved, fd)
            os.close(saved)
            tmp.seek(0)
            captured.append(tmp.read().decode(errors="replace"))


def _flush_c_stdio() -> None:
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError, TypeError):  # pragma: no cover - non-POSIX libc
        pass
