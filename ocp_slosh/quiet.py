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
    with (
        open(os.devnull, "w") as null,
        contextlib.redirect_stdout(null),
        _fd_pointed_at(1, null.fileno()),  # without fd 1 (closed): the Python level suffices
    ):
        yield


@contextlib.contextmanager
def captured_native(fd: int, required: bool = False) -> Iterator[list[str]]:
    """Capture what is written to file descriptor ``fd`` (1: standard output, 2: standard
    error) inside the block: native libraries' writes, and Python's where ``sys.stdout`` /
    ``sys.stderr`` is that descriptor (not under pytest's or Jupyter's capture). The text is
    appended to the yielded list when the block ends. Where ``fd`` cannot be duplicated
    nothing is captured and the list stays empty, or with ``required`` an OSError is raised."""
    captured: list[str] = []
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        redirected = False
        try:
            with _fd_pointed_at(fd, tmp.fileno(), required) as redirected:
                yield captured
        finally:  # read once fd is restored and C stdio flushed into the file
            if redirected:
                tmp.seek(0)
                captured.append(tmp.read().decode(errors="replace"))


@contextlib.contextmanager
def _fd_pointed_at(fd: int, target: int, required: bool = False) -> Iterator[bool]:
    """Point file descriptor ``fd`` (1 or 2) at the open descriptor ``target`` inside the block
    and restore it after, flushing the Python stream of ``fd`` and C stdio at both ends.
    Yields whether it did: where ``fd`` cannot be duplicated it does nothing and yields False
    (with ``required``: the OSError)."""
    stream = sys.stdout if fd == 1 else sys.stderr
    with contextlib.suppress(OSError, ValueError, AttributeError):
        stream.flush()
    try:
        saved: int | None = os.dup(fd)
    except (OSError, ValueError):
        if required:
            raise
        saved = None
    if saved is None:  # outside the handler: an error in the block is not chained onto it
        yield False
        return
    os.dup2(target, fd)
    try:
        yield True
    finally:
        with contextlib.suppress(OSError, ValueError, AttributeError):
            (sys.stdout if fd == 1 else sys.stderr).flush()
        _flush_c_stdio()
        os.dup2(saved, fd)
        os.close(saved)


def _flush_c_stdio() -> None:
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError, TypeError):  # pragma: no cover - non-POSIX libc
        pass
