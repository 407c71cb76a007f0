"""Exact vs Gauss-Newton Hessian of the slosh-aware NLP (``slosh_hessian``) on a short task:
iterations, wall time and the plan's objective, from the quasi-static plan and from the exact
plan itself. ``python benchmarks/slosh_hessian.py [--out benchmarks/results/slosh_hessian]``."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from common import columns_table, finish, header, new_results, quiet_stdout

import ocp_slosh as osl

OPTIONS = {"slosh_model": True, "slosh_bound_deg": 1.0, "residual_bound_deg": 0.5,
           "on_failure": "return", "max_iter": 1500, "max_wall_time": 900.0}  # fmt: skip


def solve(problem: osl.Problem, label: str, start: object, hessian: str) -> dict:
    tic = time.perf_counter()
    with quiet_stdout():
        plan = osl.plan_offline(problem, 0.1, warm_start=start, slosh_hessian=hessian, **OPTIONS)
    return {
        "case": label,
        "hessian": hessian,
        "status": osl.evaluate(plan, problem).status,
        "iterations": plan.info["iterations"],
        "seconds": time.perf_counter() - tic,
        "objective": plan.info["objective"],
        "plan": plan,
    }


def report(res: dict[str, Any]) -> str:
    """The results as markdown: one row per solve."""
    rows = res["rows"]
    cols = [(k, lambda r, k=k: f"{r[k]:.10g}" if isinstance(r[k], float) else r[k])
            for k in rows[0]]  # fmt: skip
    return "\n".join(
        [*header("slosh_hessian, A's start, 0.1 m in 1 s, zeta 0.1", "slosh_hessian.py", res),
         "", columns_table(cols, rows)]
    )  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    res = new_results(argv)
    a = osl.problems.load("A")
    task = osl.Problem(a.robot, a.q0, [0.0, 0.1, 0.0], t_f=1.0, dt=0.02)
    quasi = osl.plan_offline(task, 0.1)
    rows = [solve(task, "from the quasi-static plan", quasi, h) for h in ("exact", "gauss-newton")]
    rows.append(solve(task, "from the exact plan", rows[0]["plan"], "gauss-newton"))
    for r in rows:
        r.pop("plan")
    res["rows"] = rows
    finish(res, report, args.out)


if __name__ == "__main__":
    main()
