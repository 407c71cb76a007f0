"""The kept heap (ocp_slosh.solvers.heap): freed large blocks are reused inside the block and
returned after it, nested and concurrent blocks are counted, and a plan does not depend on
it."""

from __future__ import annotations

import json
import platform
import subprocess
import sys
import threading

import numpy as np
import pytest

import ocp_slosh as osl
from ocp_slosh.solvers import heap
from ocp_slosh.solvers.stagewise import StagewiseNLP

glibc = pytest.mark.skipif(
    platform.libc_ver()[0] != "glibc", reason="the kept heap changes glibc's settings only"
)


#: run in a fresh interpreter: glibc's settings and heap are the process's, and earlier tests
#: leave the heap holding free blocks that would serve the arrays without new pages
FAULTS_SCRIPT = """
import json, resource
import numpy as np
from ocp_slosh.solvers import heap

def faults(times=3):
    out = []
    for _ in range(times):
        before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        block = np.ones(6_000_000)  # 48 MB, filled
        del block
        out.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
    return out

outside = faults()
with heap.kept_heap(True):
    inside = faults()
print(json.dumps({"outside": outside, "inside": inside, "after": faults()}))
"""


@glibc
def test_freed_blocks_are_reused_inside_and_returned_after() -> None:
    """Minor page faults of allocating, filling and freeing a 48 MB array three times."""
    run = subprocess.run(
        [sys.executable, "-c", FAULTS_SCRIPT], capture_output=True, text=True, check=True
    )
    faults = json.loads(run.stdout.strip().splitlines()[-1])
    outside, inside, after = faults["outside"], faults["inside"], faults["after"]
    # glibc maps a fresh block each time: every fill faults its pages in
    assert min(outside) > 100
    # kept: the second and third arrays reuse the first one's pages
    assert max(inside[1:]) < min(outside) / 10
    # after the block the memory went back to the kernel: fresh pages again
    assert min(after) > min(outside) / 2


@glibc
def test_nested_and_concurrent_blocks_are_counted() -> None:
    assert not heap.heap_is_kept()
    entered, release = threading.Event(), threading.Event()

    def other() -> None:
        with heap.kept_heap(True):
            entered.set()
            release.wait(10)

    thread = threading.Thread(target=other)
    with heap.kept_heap(True):
        with heap.kept_heap(True):
            assert heap.heap_is_kept()
        assert heap.heap_is_kept()
        thread.start()
        entered.wait(10)
    assert heap.heap_is_kept()  # the other thread is still inside its block
    release.set()
    thread.join()
    assert not heap.heap_is_kept()
    with heap.kept_heap(False):
        assert not heap.heap_is_kept()


def test_a_plan_does_not_depend_on_the_heap(problem_a) -> None:
    """The same iterates with and without the kept heap: the allocator is not in the math."""
    short = osl.Problem(problem_a.robot, problem_a.q0, [0.05, 0.1, 0.0], t_f=0.4, dt=0.01)
    planner = StagewiseNLP(short, 0.1, solver="ipopt", compiled=False)
    kept = planner.solve(None, warn=False)
    heap.KEEP_HEAP = False
    try:
        plain = planner.solve(None, warn=False)
    finally:
        heap.KEEP_HEAP = True
    assert kept.info["kept_heap"] == (platform.libc_ver()[0] == "glibc")
    assert not plain.info["kept_heap"]
    assert kept.info["iterations"] == plain.info["iterations"]
    assert np.array_equal(kept.q, plain.q)
