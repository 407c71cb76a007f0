"""The narrow velocity-corridor rows pinned at their centre: do they drive the slope? (issue 13)

The velocity corridor's rows are narrowest where the multipliers crowd: at the ends of the
motion, with half-widths that shrink as dt^2 (2.3e-6 m/s at the row that cuts the first step
at N = 2000; docs/performance_history.md, sessions 17 and 19). This probe turns every
velocity-corridor row whose half-width is below ``delta`` [m/s] into an equality at the
centre of its bounds (Ipopt reads lower = upper as an equality: no slack, no fraction to the
boundary), solves the default fine solve (``StagewiseNLP(solver="ipopt")`` from the coarse
start) and reports, per case, N and delta: the rows pinned, Ipopt's iterations and status,
the objective and its relative loss against delta = 0 (the default NLP; J is maximized) and
the contract's status of the plan on the exact set. A pinned row is a restriction of the
same set, so the plan stays feasible for it; what it costs is the objective.

The second solve of each planner is the one reported (the first builds, compiles and plans
the coarse start). Times are wall times of that solve, for orientation only: the iterations
are the result.

    python benchmarks/pinned_rows.py                                   # A, N = 1000 and 2000
    python benchmarks/pinned_rows.py --tasks A,B --N 2000 --deltas 0,1e-6 --out ''
"""

from __future__ import annotations

import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from common import (  # noqa: E402
    RESULTS,
    case_zeta,
    comma_list,
    finish,
    header,
    new_results,
    script_parser,
    task_problem,
)

from ocp_slosh.report import markdown_table  # noqa: E402
from solvers import StagewiseNLP  # noqa: E402

#: the stage rows of the velocity corridor (x, y, z) in StagewiseNLP's row layout
VELOCITY_ROWS = (0, 1, 2)


def pin_narrow_rows(nlp: StagewiseNLP, delta: float) -> int:
    """Set lower = upper = the centre on every velocity-corridor row of ``nlp`` whose
    half-width is below ``delta`` [m/s] (in place, on the bounds Ipopt is called with): the
    number of rows pinned."""
    _, rows = np.nonzero(nlp.keep.T)  # stage by stage, as the NLP's rows
    lo, hi = nlp._lbg[: nlp.n_rows], nlp._ubg[: nlp.n_rows]
    half = (hi - lo) / 2 / nlp.scale[rows]  # the velocity rows' scale is 1 (m/s)
    pin = np.isin(rows, VELOCITY_ROWS) & np.isfinite(half) & (half < delta)
    centre = (lo[pin] + hi[pin]) / 2
    lo[pin], hi[pin] = centre, centre
    return int(pin.sum())


def measure(name: str, N: int, delta: float) -> dict[str, Any]:
    """One (case, N, delta): the second solve of the pinned planner."""
    nlp = StagewiseNLP(task_problem(name).with_steps(N), case_zeta(name), solver="ipopt")
    pinned = pin_narrow_rows(nlp, delta)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        nlp.solve(warn=False)
        tic = time.perf_counter()
        plan = nlp.solve(warn=False)
    info = plan.info
    return {
        "case": name,
        "N": N,
        "delta": delta,
        "pinned": pinned,
        "iterations": info["iterations"],
        "solver_status": info["solver_status"],
        "objective": info["objective"],
        "status": info["status"],
        "solve_time": time.perf_counter() - tic,
    }


def report(res: dict[str, Any]) -> str:
    base = {(r["case"], r["N"]): r["objective"] for r in res["rows"] if r["delta"] == 0}
    rows = []
    for r in res["rows"]:
        j0 = base.get((r["case"], r["N"]))
        loss = f"{(j0 - r['objective']) / abs(j0):.1e}" if j0 else "-"
        rows.append(
            [r["case"], str(r["N"]), f"{r['delta']:g}", str(r["pinned"]), str(r["iterations"])]
            + [r["solver_status"], f"{r['objective']:.8f}", loss, r["status"]]
            + [f"{r['solve_time']:.2f}"]
        )
    headers = ["case", "N", "delta [m/s]", "rows pinned", "iterations", "Ipopt"]
    headers += ["objective", "rel. loss vs delta 0", "contract status", "solve [s]"]
    lines = header("Narrow velocity rows pinned at their centre", "pinned_rows.py", res)
    return "\n".join([*lines, "", markdown_table(headers, rows)])


def main(argv: list[str] | None = None) -> None:
    parser = script_parser(__doc__)
    parser.add_argument("--tasks", type=comma_list(), default=["A"], help="cases (default A)")
    parser.add_argument("--N", type=comma_list(int), default=[1000, 2000], help="steps")
    parser.add_argument(
        "--deltas",
        type=comma_list(float),
        default=[0.0, 1e-6, 3e-6, 1e-5, 1e-4],
        help="half-widths [m/s] below which a row is pinned (0: the default NLP)",
    )
    parser.add_argument("--out", default=str(RESULTS / "pinned_rows"), help="'' to print only")
    args = parser.parse_args(argv)
    res = new_results(argv)
    res["rows"] = []
    for name in args.tasks:
        for N in args.N:
            for delta in args.deltas:
                res["rows"].append(measure(name, N, delta))
                print(res["rows"][-1], file=sys.stderr, flush=True)
    finish(res, report, args.out)


if __name__ == "__main__":
    main()
