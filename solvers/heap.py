"""Keep freed memory on the C heap while a solver runs (glibc only; elsewhere a no-op).

MUMPS, inside Ipopt, allocates its factorization's workspace (tens of MB at N = 1000) anew
in every iteration. glibc serves blocks that large by ``mmap`` and returns them to the
kernel when freed, so every iteration faults the same pages in again and the kernel zeroes
them: on A at N = 1000 from the coarse start, 80,000 minor page faults per solve (1.6-1.9 s;
1.4 s of system time, the rest of it OpenBLAS's spin-waiting second thread). Inside
:func:`kept_heap` glibc takes large blocks from the heap (``M_MMAP_MAX = 0``) and keeps what
is freed (``M_TRIM_THRESHOLD`` at its maximum), so the second and later factorizations reuse
the pages of the first: about 6,000 page faults, the same iterates, 4-20 % less wall time on
A, B and generated tasks 0-3 (benchmarks/results/heap_n1000.md). On leaving the outermost
block glibc's defaults come back and ``malloc_trim(0)`` returns the kept memory to the
kernel. Planners' ``solve`` methods run inside it (:func:`solved_in_kept_heap`).

The settings are the process's, so nested and concurrent blocks are counted: the first to
enter sets them, the last to leave restores them. One side effect stays: glibc stops
adapting its mmap threshold once it has been set by ``mallopt``, so afterwards blocks above
128 kB are mapped as in a fresh process.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import platform
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

Solve = TypeVar("Solve", bound=Callable[..., Any])

#: solvers run inside :func:`kept_heap` (False: glibc's defaults throughout, to measure)
KEEP_HEAP = True

# glibc's mallopt parameters and the defaults they are restored to
_M_TRIM_THRESHOLD, _M_MMAP_MAX = -1, -4
_DEFAULT_TRIM_THRESHOLD, _DEFAULT_MMAP_MAX = 128 * 1024, 65536
_KEPT_TRIM_THRESHOLD = 2**31 - 1

_lock = threading.Lock()
_depth = 0


def _glibc() -> ctypes.CDLL | None:
    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        return libc if hasattr(libc, "mallopt") and hasattr(libc, "malloc_trim") else None
    except OSError:
        return None


_LIBC = _glibc()


def heap_is_kept() -> bool:
    """True inside a :func:`kept_heap` block that changed glibc's settings."""
    return _depth > 0 and _LIBC is not None


@contextmanager
def kept_heap(enabled: bool | None = None) -> Iterator[None]:
    """Within the block, glibc keeps large and freed blocks on the heap (see the module);
    ``enabled=None`` follows :data:`KEEP_HEAP`. Without glibc it does nothing."""
    global _depth
    if not (KEEP_HEAP if enabled is None else enabled) or _LIBC is None:
        yield
        return
    with _lock:
        if _depth == 0:
            _LIBC.mallopt(_M_MMAP_MAX, 0)
            _LIBC.mallopt(_M_TRIM_THRESHOLD, _KEPT_TRIM_THRESHOLD)
        _depth += 1
    try:
        yield
    finally:
        with _lock:
            _depth -= 1
            if _depth == 0:
                _LIBC.mallopt(_M_MMAP_MAX, _DEFAULT_MMAP_MAX)
                _LIBC.mallopt(_M_TRIM_THRESHOLD, _DEFAULT_TRIM_THRESHOLD)
                _LIBC.malloc_trim(0)


def solved_in_kept_heap(solve: Solve) -> Solve:
    """Decorator of a planner's ``solve(...) -> Trajectory``: it runs inside :func:`kept_heap`
    and its plan's ``info["kept_heap"]`` says whether the heap was kept."""

    @functools.wraps(solve)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with kept_heap():
            traj = solve(*args, **kwargs)
            traj.info["kept_heap"] = heap_is_kept()
        return traj

    return wrapper  # type: ignore[return-value]
