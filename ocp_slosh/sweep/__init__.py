"""Sweeps: tasks x methods x zetas, each result one record in a resumable SQLite store, on a
local process pool or a Dask cluster.

>>> from ocp_slosh import sweep
>>> from ocp_slosh.problems.task_generator import generate
>>> summary = sweep.run(generate(20, seed=0), ["greedy", "offline"], [0.1, 0.3], "s.sqlite")
>>> frame = sweep.read("s.sqlite")        # pandas.DataFrame, one row per (task, method, zeta)

``run`` needs the ``sweep`` extra (tqdm; dask for a cluster) and ``read`` needs pandas:
``pip install "ocp-slosh[sweep]"``.
"""

from .methods import METHODS, VOLATILE, solve_record
from .runner import Summary, run
from .store import Store, read

__all__ = ["METHODS", "VOLATILE", "Store", "Summary", "read", "run", "solve_record"]
