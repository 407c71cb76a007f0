"""Where a long horizon's solve time grows faster than N (issue 13's slope point).

The default path beyond 300 steps is Ipopt's fine solve from the coarse start
(``StagewiseNLP(solver="ipopt")``, ``warm_start="coarse"``). Its time is iterations times the
cost of an iteration, so this script measures the two apart, per case and N, with Ipopt's
corrector step fixed (``affine`` or ``none``; ``default``: the planner's own choice, the
corrector up to ``stagewise.CORRECTOR_MAX_N`` steps), which the default switches off beyond
1000 steps:

* the timed solve (the second of a planner; each (case, N, corrector) in its own process):
  wall time of Ipopt's solve (``info["wall_time"] - info["start_time"]``), iterations, and
  how many of them needed an inertia correction (Ipopt's journal, column ``lg(rg)``);
  milliseconds per iteration, split into the derivatives and f, g (CasADi's
  ``t_wall_nlp_*``) and the rest (Ipopt and MUMPS);
* MUMPS's own figures (``mumps_print_level=2`` on a four-iteration solve of its own):
  entries in the factor and operations of one factorization (its analysis), and the median
  elapsed time of a factorization and of a solve;
* the corridor rows' multipliers at the solution (``active_rows.solve_with_multipliers``):
  per family, the sum of |y|, the largest |y| and the share of the sum within the first and
  last 5 % of the steps.

The child processes run with one OpenBLAS thread, so that its spin-waiting second thread
does not count as CPU time (the wall time is the same within noise; docs/performance_history.md,
"what session 14 measured"). The log-log slopes between consecutive N close the report.

    python benchmarks/slope_anatomy.py                     # A and B, N = 1000, 2000, 4000
    python benchmarks/slope_anatomy.py --tasks A --N 1000,2000 --correctors none --out ''
    python benchmarks/slope_anatomy.py --N 1000,2000 --corridor-state shared   # eq. 13's corridor
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from active_rows import STAGE_ROWS, solve_with_multipliers  # noqa: E402
from common import (  # noqa: E402
    RESULTS,
    capture_c_stdout,
    case_zeta,
    comma_list,
    finish,
    header,
    loglog_slope,
    new_results,
    task_problem,
)

from ocp_slosh.solvers.stagewise import DEFAULT_COARSE_N, StagewiseNLP  # noqa: E402

CORRECTORS = ("affine", "none", "default")
#: row families (indices into active_rows.STAGE_ROWS) whose multipliers are reported
FAMILIES = {
    family: tuple(i for i, row in enumerate(STAGE_ROWS) if row.startswith(prefix))
    for family, prefix in (
        ("velocity corridor", "velocity"),
        ("acceleration corridor", "acceleration"),
        ("tilt", "tilt"),
    )
}
#: an iteration line of Ipopt's journal: iter, objective, inf_pr, inf_du, lg(mu), ||d||, lg(rg)
#: the line with which each solve's part of the journal starts
SOLVE_STARTS = "Number of nonzeros in equality constraint Jacobian"
ITERATION = re.compile(r"^\s*\d+r?\s+\S+\s+\S+\s+\S+\s+\S+\s+\S+\s+(\S+)\s")


#: the problem option ``corridor_state`` the tasks are solved with (``--corridor-state``)
CORRIDOR_STATE = {"value": "per-target"}


def planner(name: str, N: int, corrector: str, **options: Any) -> StagewiseNLP:
    """The stage-wise Ipopt planner of task ``name`` on N steps, with the corrector step fixed
    (unless ``default``) and further Ipopt options."""
    if corrector != "default":
        options["corrector_type"] = corrector
    return StagewiseNLP(
        task_problem(name).with_options(corridor_state=CORRIDOR_STATE["value"]).with_steps(N),
        case_zeta(name),
        solver="ipopt",
        solver_options=options,
    )


def timed_solve(plan_nlp: StagewiseNLP, journal: Path) -> dict[str, Any]:
    """The second solve of a planner whose Ipopt writes ``journal`` (its ``output_file``):
    Ipopt's time, iterations, inertia corrections and the derivatives' share."""
    plan_nlp.solve(warn=False)
    plan = plan_nlp.solve(warn=False)
    # the journal holds both solves (Ipopt opens it once per solver): the last one's lines
    lines = journal.read_text().rsplit(SOLVE_STARTS, 1)[-1].splitlines()
    corrected = sum(1 for line in lines if (m := ITERATION.match(line)) and m.group(1) != "-")
    if corrected > plan.info["iterations"] + 1:
        raise RuntimeError(
            f"journal parse: {corrected} corrected lines in {plan.info['iterations']} iterations"
        )
    stats = plan_nlp._near_solver().stats()
    derivatives = sum(v for k, v in stats.items() if k.startswith("t_wall_nlp_"))
    solve_time = plan.info["wall_time"] - plan.info["start_time"]
    iterations = plan.info["iterations"]
    return {
        "solve_time": solve_time,
        "iterations": iterations,
        "inertia_corrected": corrected,
        "solver_status": plan.info["solver_status"],
        "objective": plan.info["objective"],
        "ms_per_iteration": 1e3 * solve_time / max(iterations, 1),
        "derivatives_ms_per_iteration": 1e3 * derivatives / max(iterations, 1),
    }


def _fortran_number(text: str) -> float:
    return float(text.replace("D", "E"))


def mumps_figures(name: str, N: int, corrector: str) -> dict[str, Any]:
    """MUMPS's analysis (factor entries, operations) and its median factorization and solve
    times over a four-iteration solve."""
    probe = planner(name, N, corrector, mumps_print_level=2, max_iter=4)
    with capture_c_stdout() as out:
        probe.solve(warn=False)
    text = out[0]

    def values(pattern: str) -> list[float]:
        return [_fortran_number(v) for v in re.findall(pattern, text)]

    return {
        "factor_entries": int(values(r"INFOG \(29\) Number of entries in factors\s*=\s*(\S+)")[0]),
        "operations": values(r"RINFOG\(1\) Operations during elimination \(estim\)\s*=\s*(\S+)")[0],
        "factorization_ms": 1e3
        * statistics.median(values(r"Elapsed time for factorization\s*=\s*(\S+)")),
        "solve_ms": 1e3 * statistics.median(values(r"Elapsed time in solve driver\s*=\s*(\S+)")),
    }


def corridor_multipliers(nlp: StagewiseNLP) -> dict[str, Any]:
    """Per row family: the sum and largest |y| at the planner's solution (solved once more),
    and the share of the sum within the first and last 5 % of the steps."""
    sol, _ = solve_with_multipliers(nlp, None)
    steps, kinds = np.nonzero(nlp.keep.T)
    share = steps / (nlp.K - 1)
    out = {}
    for family, members in FAMILIES.items():
        rows = np.flatnonzero(np.isin(kinds, members))
        y = np.abs(sol["lam_g"][rows])
        ends = (share[rows] < 0.05) | (share[rows] > 0.95)
        total = float(y.sum())
        out[family] = {
            "sum": total,
            "max": float(y.max()),
            "ends_share": float(y[ends].sum() / total) if total > 0 else None,
        }
    return out


def measure(name: str, N: int, corrector: str) -> dict[str, Any]:
    """One record: the timed solve, MUMPS's figures and the multipliers (the last from the
    timed planner, after its journal is read)."""
    with warnings.catch_warnings(), tempfile.TemporaryDirectory() as tmp:
        warnings.simplefilter("ignore")
        journal = Path(tmp) / "ipopt.txt"
        plan_nlp = planner(name, N, corrector, output_file=str(journal), file_print_level=5)
        timed = timed_solve(plan_nlp, journal)
        return {
            **timed,
            "mumps": mumps_figures(name, N, corrector),
            "multipliers": corridor_multipliers(plan_nlp),
        }


def report(res: dict[str, Any]) -> str:
    text = header("Anatomy of the solve time's growth in N", "slope_anatomy.py", res)
    text += [
        "",
        "Ipopt's fine solve from the coarse start; ms/it: Ipopt's solve time per iteration, of "
        "it the derivatives (and f, g); corrected: iterations with an inertia correction. "
        "MUMPS: factor entries, operations per factorization, median ms per factorization / "
        "solve. Multipliers: sum |y| / largest |y| / share of the sum in the first and last "
        "5 % of the steps.",
        "",
        "| case | corrector | N | time [s] | it | corrected | ms/it | derivatives ms/it | "
        "MUMPS entries | MUMPS ops | MUMPS fact / solve ms | " + " | ".join(FAMILIES) + " |",
        "|---|---|---|---|---|---|---|---|---|---|---|" + "---|" * len(FAMILIES),
    ]
    for r in res["rows"]:
        m = r["mumps"]
        fam = [
            f"{v['sum']:.3g} / {v['max']:.3g} / {v['ends_share']:.2f}"
            if v["ends_share"] is not None
            else "0"
            for v in r["multipliers"].values()
        ]
        text.append(
            f"| {r['case']} | {r['corrector']} | {r['N']} | {r['solve_time']:.2f} | "
            f"{r['iterations']} | {r['inertia_corrected']} | {r['ms_per_iteration']:.1f} | "
            f"{r['derivatives_ms_per_iteration']:.1f} | {m['factor_entries']:,} | "
            f"{m['operations']:.3g} | {m['factorization_ms']:.1f} / {m['solve_ms']:.1f} | "
            + " | ".join(fam)
            + " |"
        )
    text += [
        "",
        "Log-log slopes between consecutive N (1: linear):",
        "",
        "| case | corrector | N | time | iterations | ms/it | MUMPS ops | MUMPS fact ms | "
        "MUMPS solve ms |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    rows = res["rows"]
    for a, b in zip(rows, rows[1:], strict=False):
        if (a["case"], a["corrector"]) != (b["case"], b["corrector"]):
            continue
        n_a, n_b = a["N"], b["N"]
        cells = [
            loglog_slope([n_a, n_b], [a[k], b[k]])
            for k in ("solve_time", "iterations", "ms_per_iteration")
        ]
        cells += [
            loglog_slope([n_a, n_b], [a["mumps"][k], b["mumps"][k]])
            for k in ("operations", "factorization_ms", "solve_ms")
        ]
        text.append(
            f"| {a['case']} | {a['corrector']} | {n_a} → {n_b} | "
            + " | ".join(f"{c:.2f}" for c in cells)
            + " |"
        )
    return "\n".join(text)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--tasks", type=comma_list(), default="A,B", help="A, B, gen0..gen11, comma-separated"
    )
    parser.add_argument(
        "--N",
        type=comma_list(int),
        default="1000,2000,4000",
        help="horizon lengths, comma-separated",
    )
    parser.add_argument(
        "--correctors", type=comma_list(), default="affine,none", help=",".join(CORRECTORS)
    )
    parser.add_argument("--out", default=None, help="'' for none")
    parser.add_argument(
        "--one", nargs=3, metavar=("CASE", "N", "CORRECTOR"), help=argparse.SUPPRESS
    )
    parser.add_argument(
        "--corridor-state",
        choices=("per-target", "shared"),
        default="per-target",
        help="the problems' option corridor_state (shared: eq. 13's bounds from one state)",
    )
    args = parser.parse_args(argv)
    CORRIDOR_STATE["value"] = args.corridor_state
    if args.one:  # the child process: one record as JSON on the last line
        name, N, corrector = args.one
        print(json.dumps(measure(name, int(N), corrector)))
        return
    correctors = args.correctors
    if not set(correctors) <= set(CORRECTORS):
        parser.error(
            f"--correctors must be among {', '.join(CORRECTORS)}, got {','.join(correctors)!r}"
        )
    Ns = sorted(args.N)
    if Ns and Ns[0] <= DEFAULT_COARSE_N:  # shorter horizons are not solved from a coarse plan
        parser.error(
            f"--N must exceed {DEFAULT_COARSE_N} (the coarse start's threshold), got {Ns[0]}"
        )
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    res = new_results(argv)  # the machine (and its load) before the runs
    rows = res["rows"] = []
    for name in args.tasks:
        for corrector in correctors:
            for N in Ns:
                cmd = [sys.executable, __file__, "--one", name, str(N), corrector]
                cmd += ["--corridor-state", args.corridor_state]
                done = subprocess.run(cmd, capture_output=True, text=True, check=True, env=env)
                row = {"case": name, "corrector": corrector, "N": N}
                row.update(json.loads(done.stdout.strip().splitlines()[-1]))
                rows.append(row)
                print(
                    name,
                    corrector,
                    N,
                    f"{row['solve_time']:.2f} s",
                    row["iterations"],
                    "it",
                    file=sys.stderr,
                )
    out = RESULTS / "slope_anatomy" if args.out is None else Path(args.out) if args.out else None
    finish(res, report, out)


if __name__ == "__main__":
    main()
