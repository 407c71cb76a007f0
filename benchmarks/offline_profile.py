"""The profile section of ``bench_offline.py``: one N = 200 warm-started exact-Hessian solve
with CasADi's per-Function timers, bare calls of those Functions and Ipopt's own timing
statistics (captured from C stdout), and its report."""

from __future__ import annotations

import argparse
import re
import sys
import time
from typing import Any

import casadi as ca
import numpy as np
from common import capture_c_stdout, columns_table, load_text
from offline_sections import FUNCTIONS, build, solve_once, starts

from ocp_slosh import problems
from ocp_slosh.report import fmt
from ocp_slosh.solvers import HorizonNLP

_TIMING_LINE = re.compile(
    r"^\s*([A-Za-z][\w ]*?)\.{2,}:\s*([-\d.eE+]+)\s*\(sys:\s*([-\d.eE+]+)\s*wall:\s*([-\d.eE+]+)\)"
)
_TOTAL_LINE = re.compile(
    r"^Total seconds in (IPOPT \(w/o function evaluations\)|NLP function evaluations)"
    r"\s*=\s*([-\d.eE+]+)"
)


def parse_ipopt_timing(text: str) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    for line in text.splitlines():
        m = _TIMING_LINE.match(line)
        if m:
            out[m.group(1).strip()] = {
                "cpu": float(m.group(2)),
                "sys": float(m.group(3)),
                "wall": float(m.group(4)),
            }
            continue
        m = _TOTAL_LINE.match(line.strip())
        if m:
            out["total " + m.group(1)] = {"cpu": float(m.group(2))}
    return out


def bare_calls(nlp: HorizonNLP, x: np.ndarray, reps: int = 15) -> dict[str, float]:
    """Median wall time [ms] of one plain call of each NLP Function at ``x`` (multipliers 1)."""
    out = {}
    for name in FUNCTIONS:
        try:
            f = nlp._solver.get_function(name)
        except RuntimeError:
            continue
        ins = []
        for i in range(f.n_in()):
            if f.name_in(i) == "x":
                ins.append(ca.DM(x))
            elif f.nnz_in(i):
                ins.append(ca.DM.ones(f.sparsity_in(i)))
            else:
                ins.append(ca.DM(*f.size_in(i)))
        f(*ins)
        ts = []
        for _ in range(reps):
            t0 = time.perf_counter()
            f(*ins)
            ts.append(time.perf_counter() - t0)
        out[name] = 1e3 * float(np.median(ts))
    return out


def _linear_solver(text: str) -> str | None:
    m = re.search(r"running with linear solver ([^\n]*?)\.?\s*$", text, re.MULTILINE)
    return m.group(1) if m else None


def bench_profile(args: argparse.Namespace, extra: dict[str, Any], res: dict[str, Any]) -> None:
    """One N = 200 warm-started exact-Hessian solve with Ipopt's timing statistics."""
    problem = problems.load(args.profile_scenario)
    zeta = args.profile_zeta
    nlp, t_build = build(
        problem,
        zeta,
        "exact",
        extra,
        print_level=3,
        ipopt_options={"ipopt.print_timing_statistics": "yes"},
    )
    st = starts(problem, zeta, nlp)
    with capture_c_stdout() as captured:
        run = solve_once(nlp, st["warm"])
    text = "".join(captured)
    x = run.pop("x")
    run.update(
        scenario=args.profile_scenario,
        zeta=zeta,
        N=problem.N,
        build_s=t_build,
        ipopt_timing=parse_ipopt_timing(text),
        bare_call_ms=bare_calls(nlp, x),
        linear_solver=_linear_solver(text)
        or str(extra.get("ipopt.linear_solver", "mumps (Ipopt's default in CasADi)")),
    )
    if not run["ipopt_timing"]:
        run["ipopt_output_tail"] = text[-2000:]
    res["profile"] = run
    print(
        f"# profile {args.profile_scenario} zeta={zeta:g}: {run['status']}, "
        f"{run['iterations']} it, {run['solve_s']:.2f} s",
        file=sys.stderr,
    )


IPOPT_TIMERS = (
    ("OverallAlgorithm", "whole Ipopt run"),
    ("Function Evaluations", "all NLP Function evaluations"),
    ("Lagrangian Hessian", "  Hessian of the Lagrangian"),
    ("Inequality constraint Jacobian", "  constraint Jacobian"),
    ("Objective function gradient", "  objective gradient"),
    ("Inequality constraints", "  constraints"),
    ("Objective function", "  objective"),
    ("PDSystemSolverTotal", "KKT linear algebra (MUMPS factorize + solve)"),
    ("LinearSystemSymbolicFactorization", "  symbolic factorization"),
    ("LinearSystemBackSolve", "  back solves"),
    ("ComputeResiduals", "  residuals"),
)


def casadi_timers_table(p: dict[str, Any]) -> str:
    """Wall and CPU time per NLP Function over the solve, per call, a bare call, the rest."""
    solve, it = p["solve_s"], max(p["iterations"], 1)
    w = p["t_wall"]
    rows = [
        [
            f,
            p["calls"][f],
            w[f],
            p["t_proc"][f],
            w[f] / max(p["calls"][f], 1),
            p["bare_call_ms"].get(f),
        ]
        for f in FUNCTIONS
    ]
    rest = solve - sum(w[f] for f in FUNCTIONS)
    rows.append(["Ipopt itself (solve time - the above)", "-", rest, None, None, None])
    rows.append(["solve time", f"{it} it", solve, None, solve / it, None])
    cols = [
        ("function", lambda r: r[0]),
        ("calls", lambda r: r[1]),
        ("wall s", lambda r: fmt(r[2])),
        ("CPU s", lambda r: fmt(r[3])),
        ("ms/call", lambda r: fmt(r[4] and 1e3 * r[4], 1)),
        ("bare call ms", lambda r: fmt(r[5], 1)),
        ("% of solve", lambda r: fmt(100 * r[2] / solve, 0)),
    ]
    return columns_table(cols, rows)


def ipopt_timers_table(t: dict[str, dict[str, float]]) -> str:
    """Ipopt's own timers (wall, CPU, share of the whole run) and what is left over."""
    overall = t.get("OverallAlgorithm", {}).get("wall", float("nan"))
    rows = [(label, key, t[key]["wall"], t[key]["cpu"]) for key, label in IPOPT_TIMERS if key in t]
    fe = t.get("Function Evaluations", {}).get("wall", 0.0)
    kkt = t.get("PDSystemSolverTotal", {}).get("wall", 0.0)
    rows.append(("everything else (line search, updates, output)", "-", overall - fe - kkt, None))
    cols = [
        ("part", lambda r: r[0]),
        ("Ipopt timer", lambda r: r[1]),
        ("wall s", lambda r: fmt(r[2], 3)),
        ("CPU s", lambda r: fmt(r[3], 3)),
        ("% of overall", lambda r: fmt(100 * r[2] / overall, 0)),
    ]
    return columns_table(cols, rows)


def profile_report(p: dict[str, Any]) -> str:
    parts = [
        f"## Profile: {p['scenario']}, zeta {p['zeta']:g}, N {p['N']}, warm start, exact "
        f"Hessian ({p['status']}, {p['iterations']} iterations, {p['solve_s']:.2f} s, CPU "
        f"{p['cpu_s_solve_call']:.2f} s, linear solver {p.get('linear_solver') or '?'}, load "
        f"{load_text(p['load'])})",
        "",
        "CasADi's timers (`nlp._solver.stats()`): wall time per NLP Function over the solve; "
        "bare call: the same Function called alone at the solution (median).",
        "",
        casadi_timers_table(p),
    ]
    if p["ipopt_timing"]:
        parts += [
            "",
            "Ipopt's own timing statistics (`print_timing_statistics`), wall seconds; MUMPS' "
            "numeric factorization is not reported separately (LinearSystemFactorization "
            "stays 0 with MUMPS): it is inside PDSystemSolverTotal.",
            "",
            ipopt_timers_table(p["ipopt_timing"]),
        ]
    elif p.get("ipopt_output_tail"):
        parts.append("\n(Ipopt's timing statistics could not be parsed.)")
    return "\n".join(parts)
