"""The markdown report of ``bench_offline.py``: one function per section."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from common import columns_table, header, load_text, sections_report
from offline_profile import profile_report
from offline_sections import LINEAR_BAND, MAX_ITER, MAX_WALL_TIME

from ocp_slosh.report import fmt

Column = tuple[str, Callable[[dict[str, Any]], Any]]


def col(header: str, key: str, digits: int | None = None) -> Column:
    """A column of ``row[key]``, as it is or with ``digits`` decimals."""
    return (header, (lambda r: r[key]) if digits is None else (lambda r: fmt(r[key], digits)))


FIRST_LOAD: Column = ("load", lambda r: load_text(r["load"][:1]))


def _intro(res: dict[str, Any]) -> list[str]:
    cfg = res["config"]
    return [
        *header("Offline horizon NLP", "bench_offline.py", res),
        f"Mode: {cfg['mode']}; up to {cfg['reps']} solves per configuration (median; one when "
        f"the first takes more than {cfg['repeat_budget']:g} s); Ipopt max_iter {MAX_ITER}, "
        f"max_wall_time {MAX_WALL_TIME:g} s; extra options {cfg['ipopt'] or 'none'}; "
        f"wall time of the run {cfg.get('wall_s', 0):.0f} s.",
        "Times are wall clock on a shared machine: with the load average near or above the "
        "2 cores, other processes take CPU from the solve (compare `CPU s` with `time s`).",
    ]


def grid_section(res: dict[str, Any]) -> list[str]:
    grid = res["grid"]
    cols = [col("scen", "scenario"), col("zeta", "zeta", 1), col("Hessian", "hessian")]
    cols += [col("start", "start"), col("status", "status")]
    cols += [
        ("iter", lambda r: f"{r['iterations']}{'' if r['same_iterations'] else '*'}"),
        col("time s", "solve_s", 2),
        col("n", "reps"),
        col("ms/iter", "per_iter_ms", 1),
        col("CPU s", "cpu_s_solve_call", 2),
        ("objective", lambda r: f"{r['objective']:.6f}"),
        ("start obj", lambda r: f"{r['start_objective']:.6f}"),
        col("build s", "build_s", 2),
        FIRST_LOAD,
    ]
    parts = [
        "## Offline solve (HorizonNLP, Ipopt + MUMPS)",
        "warm: from the online rollout `run_receding(problem, zeta)`; cold: from the "
        'reference rollout (`warm_start="reference"`). time: `info["solve_time"]` (the '
        "Ipopt call), median of `n`; CPU s: process time of one `solve()` call; objective: "
        "the shared objective (higher is better); start / online: the objective of the start.",
        "",
        columns_table(cols, grid),
    ]
    if any(not r["same_iterations"] for r in grid):
        parts.append("\n`*`: the iteration count differed between repeats (first shown).")
    return [*parts, _objective_notes(grid)]


def horizon_section(res: dict[str, Any]) -> list[str]:
    fit, h0 = res["horizon_fit"], res["horizon"][0]
    cols = [col("N", "N"), col("dt", "dt", 3), col("vars", "n_variables")]
    cols += [col("constraints", "n_constraints"), col("build s", "build_s", 2)]
    cols += [col("online s", "online_rollout_s", 2), col("status", "status")]
    cols += [col("iter", "iterations"), col("time s", "solve_s", 2)]
    cols += [col("ms/iter", "per_iter_ms", 1), col("Hessian ms/call", "hess_ms_per_call", 1)]
    cols += [col("Jacobian ms/call", "jac_ms_per_call", 1)]
    cols += [col("Ipopt own ms/iter", "ipopt_internal_ms_per_iter", 1), FIRST_LOAD]
    lin = abs(fit["per_iter_ms"] - 1) <= LINEAR_BAND
    return [
        f"## Horizon: {h0['scenario']}, zeta {h0['zeta']:g}, warm start, exact Hessian, t_f fixed",
        "ms/iter: solve time / iterations; Hessian, Jacobian: CasADi's timers per call; "
        "Ipopt own: (solve time - all function evaluations) / iterations, first solve "
        "(MUMPS and Ipopt's bookkeeping).",
        "",
        columns_table(cols, res["horizon"]),
        "",
        "Log-log slope p (cost ~ N^p): time per iteration "
        f"**{fmt(fit['per_iter_ms'])}** ({'close to' if lin else 'not close to'} linear, "
        f"band 1 +- {LINEAR_BAND:g}); Hessian per call {fmt(fit['hess_ms_per_call'])}, "
        f"Jacobian per call {fmt(fit['jac_ms_per_call'])}, Ipopt's own work per iteration "
        f"{fmt(fit['ipopt_internal_ms_per_iter'])}; whole solve {fmt(fit['solve_s'])} "
        f"(iteration counts included); build {fmt(fit['build_s'])}.",
    ]


def builds_section(res: dict[str, Any]) -> list[str]:
    rows = res["builds"] + [r for r in res["horizon"] if r["N"] != 200]
    cols = [col("scen", "scenario"), col("N", "N"), col("zeta", "zeta", 1)]
    cols += [("Hessian", lambda r: r.get("hessian", "exact")), col("vars", "n_variables")]
    cols += [col("constraints", "n_constraints"), col("build s", "build_s", 2)]
    return ["## NLP build time (once per planner)", "", columns_table(cols, rows)]


def target_section(res: dict[str, Any]) -> list[str]:
    cols = [col("target", "target"), col("measured", "value")]
    cols.append(("met", lambda t: "yes" if t["met"] else "**MISSED**"))
    return ["## Against the issue-7 targets", "", columns_table(cols, res["target"])]


SECTIONS = {
    "grid": grid_section,
    "horizon": horizon_section,
    "builds": builds_section,
    "profile": lambda res: [profile_report(res["profile"])],
    "target": target_section,
}


def report(res: dict[str, Any]) -> str:
    return sections_report(_intro(res), SECTIONS, res)


def _objective_notes(grid: list[dict[str, Any]]) -> str:
    lines = []
    keys = sorted({(r["scenario"], r["zeta"]) for r in grid})
    for key in keys:
        rs = [r for r in grid if (r["scenario"], r["zeta"]) == key]
        best = max(r["objective"] for r in rs)
        worst = min(r["objective"] for r in rs)
        online = rs[0]["online_objective"]
        lines.append(
            f"{key[0]} zeta {key[1]:g}: objectives {worst:.6f}..{best:.6f} (spread "
            f"{best - worst:.1e}); online rollout {online:.6f} ({rs[0]['online_rollout_s']:.2f} s)"
        )
    return "\n" + "; ".join(lines) + "."
