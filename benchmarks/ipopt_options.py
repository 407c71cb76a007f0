"""Ipopt option sets of the stage-wise backend at one horizon length, on A, B and generated tasks.

Issue 13's N = 1000 point: does an Ipopt option change the iterations or the time of
``StagewiseNLP(solver="ipopt")``? Every case (A zeta 0.3, B zeta 0.1, the first four tasks
of ``generate(6, seed=21)`` at zeta 0.3, each over its own duration on N steps) is solved
from the online rollout ("warm") and from the coarse start ("coarse"; its coarse plan is in
the solve time) once per option set, the sets interleaved and their order alternating from
row to row, so that the load of the shared machine falls on all alike. An option set is
passed as ``solver_options`` (Ipopt's names), so from the coarse start it replaces
``NEAR_START_IPOPT`` where it names the same options. Reported per row: solve time,
iterations, the objective's relative difference to the first set, Ipopt's status. The
first set is the backend before session 12 (Ipopt checks each step's residual), the second
the backend since.

    python benchmarks/ipopt_options.py                 # N = 1000, about 10 minutes
    python benchmarks/ipopt_options.py --N 400 --out ''
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from common import (  # noqa: E402
    RESULTS,
    header,
    loadavg,
    machine_info,
    task_problem,
    write_results,
)

import ocp_slosh as osl  # noqa: E402
from ocp_slosh.solvers import RecedingQP  # noqa: E402
from ocp_slosh.solvers.stagewise import StagewiseNLP  # noqa: E402

#: name -> Ipopt options over the backend's own; the first is the reference of each row
VARIANTS: dict[str, dict[str, Any]] = {
    "checked": {"fast_step_computation": "no"},  # the backend before session 12
    "fast": {"fast_step_computation": "yes"},  # the backend since (STEP_IPOPT)
    "fast_mu5": {"fast_step_computation": "yes", "mu_init": 1e-5, "mu_max": 1e-4},
}


def cases() -> list[tuple[str, osl.Problem, float]]:
    """(name, problem, zeta): A, B and generated tasks 0-3 (common.task_problem)."""
    zetas = {"A": 0.3, "B": 0.1, "gen0": 0.3, "gen1": 0.3, "gen2": 0.3, "gen3": 0.3}
    return [(name, task_problem(name), zeta) for name, zeta in zetas.items()]


def run(N: int) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    for name, base, zeta in cases():
        problem = base.with_steps(N)
        online = RecedingQP(problem, zeta).run(warn=False)
        planners = {
            k: StagewiseNLP(problem, zeta, solver="ipopt", solver_options=v or None)
            for k, v in VARIANTS.items()
        }
        planners["fast"].solve("coarse", warn=False)  # compiles the coarse grid once
        for start in ("warm", "coarse"):
            order = list(planners) if len(rows) % 2 == 0 else list(planners)[::-1]
            row: dict[str, Any] = {"case": name, "start": start, "N": N}
            for k in order:
                traj = planners[k].solve(online if start == "warm" else "coarse", warn=False)
                row[k] = {
                    "solve_time": traj.info["solve_time"],
                    "iterations": traj.info["iterations"],
                    "objective": traj.info["objective"],
                    "solver_status": traj.info["solver_status"],
                }
            rows.append(row)
            print(line(row), flush=True)
    return rows


def line(row: dict[str, Any]) -> str:
    ref = row[next(iter(VARIANTS))]["objective"]
    cells = [
        f"{row[k]['solve_time']:.2f} s, {row[k]['iterations']} it, "
        f"dJ {(row[k]['objective'] - ref) / abs(ref):+.1e}, {row[k]['solver_status']}"
        for k in VARIANTS
    ]
    return f"| {row['case']} | {row['start']} | " + " | ".join(cells) + " |"


def report(res: dict[str, Any]) -> str:
    rows = res["rows"]
    head = "| case | start | " + " | ".join(VARIANTS) + " |"
    sep = "|---|---|" + "---|" * len(VARIANTS)
    sets = "; ".join(f"{k}: {v}" for k, v in VARIANTS.items())
    title = f"Ipopt option sets, stage-wise backend, N = {rows[0]['N']}"
    return "\n".join(
        [
            *header(title, "ipopt_options.py", res),
            "",
            f"Option sets: {sets}. One solve per cell. dJ: relative to the first set's objective.",
            *([res["note"]] if res.get("note") else []),
            "",
            head,
            sep,
            *(line(r) for r in rows),
            "",
        ]
    )


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--N", type=int, default=1000)
    p.add_argument("--out", default=str(RESULTS / "ipopt_options_n1000"), help="'' for none")
    args = p.parse_args(argv)
    warnings.simplefilter("ignore")
    res: dict[str, Any] = {"machine": machine_info(), "config": {"argv": argv or sys.argv[1:]}}
    res["rows"] = run(args.N)
    res["machine"]["loadavg_at_end"] = loadavg()
    write_results(res, report(res), Path(args.out) if args.out else None)


if __name__ == "__main__":
    main()
