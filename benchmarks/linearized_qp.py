"""Is the fine solve's iteration growth (issue 13's slope point) in the interior point itself or
in the NLP's curvature? Two probes of the stage-wise NLP (``StagewiseNLP(solver="ipopt")``) on
A at zeta = 0.3 (and B at 0.1), from the coarse start that the default uses beyond 300 steps:

* ``qp``: the NLP replaced by its QP at Ipopt's solution x* (the exact Lagrangian Hessian at
  x* and its multipliers, the rows linearized at x*), solved by Ipopt from the same coarse
  start, shifted by -x*, once with the planner's own Ipopt options ("plain") and once with
  the fine solve's options for a near start (``stagewise.near_start_options``: small mu_init,
  the corrector up to 1000 steps, the objective scaled beyond 1000 steps). Its iterations per
  N against the NLP's own (near-start options) show whether the growth survives without
  curvature.
* ``steps``: the NLP's fine solve itself (the default path from the coarse start) with Ipopt's
  journal: per iteration the primal step length alpha_pr and the line search's trials (ls), so
  whether a step shorter than 1 was cut by the fraction to the boundary (ls = 1: the first
  trial, at the largest step that keeps the variables and slacks inside, was accepted) or by
  the filter's backtracking (ls > 1).
* ``split``: the two halves of the QP probe apart, each solved by Ipopt with the fine solve's
  near-start options from the coarse start: the rows linearized at x* with the exact
  objective ("linear rows"), and the exact rows with the objective's quadratic model at x*
  (its own Hessian there, no rows' curvature in it: "quadratic objective"). Whichever keeps
  the NLP's growth holds the curvature that causes it.
* ``damped``: the NLP with rho R'R added to the Hessian that Ipopt gets (R: the first, second
  or third difference of the joints over the steps, rho in physical units: rho sum
  |R q / dt^order|^2 dt), the objective, gradient and rows exact, so the same KKT point.
  It asks whether damping the rough step components, in which the rows' curvature grows as
  the grid refines, shortens the barrier path (``--damping ORDER:RHO,...``).
* ``sqp``: an SQP outer loop on the NLP (the exact Lagrangian Hessian at the multipliers of
  the last accepted QP, from zero (the objective's Hessian) or, with ``--sqp-multipliers
  solution``, from Ipopt's multipliers at x*; each QP solved by Ipopt within an infinity-norm
  trust region on the joints,
  an l1 merit with weight 10 x the largest multiplier at x*, steps accepted at a ratio of
  actual to predicted decrease above 0.1, the radius quartered on rejection and
  doubled on a good full step). Its first iterations at one N show the radius the
  linearized corridor rows allow.

    python benchmarks/linearized_qp.py --out benchmarks/results/linearized_qp_session23
    python benchmarks/linearized_qp.py --parts qp --tasks A --N 1000,2000 --out ''
    python benchmarks/linearized_qp.py --parts split --out benchmarks/results/linearized_qp_split
    python benchmarks/linearized_qp.py --parts damped --tasks A --N 1000,2000 \
        --damping 3:1e-6,3:1e-4,2:1e-4,2:1e-2 --out benchmarks/results/linearized_qp_damped
"""

from __future__ import annotations

import re
import sys
import time
import warnings
from functools import partial
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from active_rows import solve_with_multipliers  # noqa: E402
from common import (  # noqa: E402
    RESULTS,
    capture_c_stdout,
    case_zeta,
    comma_list,
    finish,
    header,
    new_results,
    script_parser,
    task_problem,
)

from ocp_slosh.report import markdown_table  # noqa: E402
from ocp_slosh.solvers.stagewise import StagewiseNLP, near_start_options  # noqa: E402

CONSTANT_QP = {"hessian_constant": "yes", "jac_c_constant": "yes", "jac_d_constant": "yes"}


def coarse_start(planner: StagewiseNLP) -> np.ndarray:
    """The fine solve's start x (the coarse plan on the corridor centre, inside the joint box),
    as ``solve_with_multipliers`` gives it to Ipopt."""
    prob = planner.problem
    q_init, _, _ = planner.initial_guess("coarse")
    return np.clip(q_init[1:], prob.robot.lower, prob.robot.upper).ravel()


def local_qp(planner: StagewiseNLP, x: np.ndarray, lam: np.ndarray) -> dict[str, Any]:
    """The QP of the NLP at (x, lam) in the step dx: Ipopt's problem dict and its row bounds."""
    d = planner.derivatives
    _, grad = d["grad_f"](x, [])
    g, jac = d["jac_g"](x, [])
    upper = d["hess_lag"](x, [], 1.0, lam)
    hess = ca.DM(ca.triu(upper) + ca.triu(upper, False).T)
    dx = ca.MX.sym("dx", len(x))
    g = np.asarray(g).ravel()
    return {
        "nlp": {
            "x": dx,
            "f": 0.5 * ca.bilin(hess, dx, dx) + ca.dot(ca.DM(grad), dx),
            "g": ca.densify(ca.DM(jac) @ dx),
        },
        "lbg": planner._lbg - g,
        "ubg": planner._ubg - g,
        "grad": np.asarray(grad).ravel(),
        "hess": hess,
        "jac": ca.DM(jac),
        "g": g,
    }


def qp_solver(planner: StagewiseNLP, qp: dict[str, Any], extra: dict[str, Any]) -> Any:
    ipopt = {**planner._ipopt_options()["ipopt"], **CONSTANT_QP, **extra}
    return ca.nlpsol("local_qp", "ipopt", qp["nlp"], {"ipopt": ipopt, "print_time": False})


def solved_nlp(name: str, N: int) -> tuple[StagewiseNLP, dict[str, Any], dict[str, Any]]:
    """The default fine solve of task ``name`` on N steps from the coarse start (after a
    first solve that compiles and builds the near-start solver): the planner, Ipopt's solution
    with its multipliers, and the result row (task, N, the NLP's status, iterations, wall time)."""
    problem = task_problem(name).with_steps(N)
    planner = StagewiseNLP(problem, case_zeta(name), solver="ipopt")
    planner.solve("coarse", warn=False)
    tic = time.perf_counter()
    sol, status = solve_with_multipliers(planner, "coarse")
    row: dict[str, Any] = {"task": name, "N": N, "nlp_status": status}
    row["nlp_iterations"] = planner._near_solver().stats()["iter_count"]
    row["nlp_wall"] = time.perf_counter() - tic
    return planner, sol, row


def qp_probe(name: str, N: int) -> dict[str, Any]:
    """Iterations of the NLP and of its QP at the solution, from the coarse start."""
    planner, sol, row = solved_nlp(name, N)
    x, start = sol["x"], coarse_start(planner)
    qp = local_qp(planner, x, sol["lam_g"])
    for label, extra in (("plain", {}), ("near", near_start_options(N, planner.tol))):
        solver = qp_solver(planner, qp, extra)
        tic = time.perf_counter()
        r = solver(
            x0=start - x,
            lbx=planner._lbx - x,
            ubx=planner._ubx - x,
            lbg=qp["lbg"],
            ubg=qp["ubg"],
        )
        stats = solver.stats()
        row[label] = {
            "status": stats["return_status"],
            "iterations": stats["iter_count"],
            "wall": time.perf_counter() - tic,
            "max_dx": float(np.abs(np.asarray(r["x"])).max()),
        }
    return row


def _ipopt_functions(x: Any, f: Any, grad: Any, g: Any, jac: Any, hess: Any) -> dict[str, Any]:
    """Ipopt's derivative options (as StagewiseNLP gives them) from expressions in x; ``hess``
    is a function of (lam_f, lam_g) giving the upper triangle of the Lagrangian's Hessian."""
    p = ca.MX.sym("p", 0)
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g.size1())
    return {
        "grad_f": ca.Function("grad_f", [x, p], [f, grad], ["x", "p"], ["f", "grad_f_x"]),
        "jac_g": ca.Function("jac_g", [x, p], [g, jac], ["x", "p"], ["g", "jac_g_x"]),
        "hess_lag": ca.Function(
            "hess_lag",
            [x, p, lam_f, lam_g],
            [hess(lam_f, lam_g)],
            ["x", "p", "lam_f", "lam_g"],
            ["triu_hess_gamma_x_x"],
        ),
    }


def split_probe(name: str, N: int) -> dict[str, Any]:
    """Iterations of the NLP, of the NLP with its rows linearized at x* (the exact objective),
    and of the NLP with the objective's quadratic model at x* (the exact rows), each from the
    coarse start with the fine solve's near-start options."""
    planner, sol, row = solved_nlp(name, N)
    d, xs = planner.derivatives, sol["x"]
    n_g = len(planner._lbg)
    no_rows = ca.DM.zeros(n_g)
    f_star, grad_star = (np.asarray(v).ravel() for v in d["grad_f"](xs, []))
    g_star, jac_star = d["jac_g"](xs, [])
    hess_f = ca.DM(d["hess_lag"](xs, [], 1.0, no_rows))  # upper triangle, the objective's
    hess_f_full = ca.triu(hess_f) + ca.triu(hess_f, False).T
    x = ca.MX.sym("x", len(xs))
    dx = x - ca.DM(xs)
    f, grad = d["grad_f"](x, [])
    g_lin = ca.DM(g_star) + ca.mtimes(ca.DM(jac_star), dx)
    f_quad = float(f_star[0]) + ca.dot(ca.DM(grad_star), dx) + 0.5 * ca.bilin(hess_f_full, dx, dx)
    g, jac = d["jac_g"](x, [])
    variants = {
        "linear_rows": (
            {"x": x, "f": f, "g": g_lin},
            _ipopt_functions(
                x, f, grad, g_lin, ca.DM(jac_star),
                lambda lam_f, lam_g: lam_f * d["hess_lag"](x, [], 1.0, no_rows),
            ),
        ),
        "quadratic_objective": (
            {"x": x, "f": f_quad, "g": g},
            _ipopt_functions(
                x, f_quad, ca.DM(grad_star) + ca.mtimes(hess_f_full, dx), g, jac,
                lambda lam_f, lam_g: lam_f * hess_f + d["hess_lag"](x, [], 0.0, lam_g),
            ),
        ),
    }  # fmt: skip
    nlp, options = planner._ipopt_problem
    ipopt = {**options["ipopt"], **near_start_options(N, planner.tol)}
    start = coarse_start(planner)
    for label, (problem_dict, functions) in variants.items():
        solver = ca.nlpsol(label, "ipopt", problem_dict, {**options, **functions, "ipopt": ipopt})
        tic = time.perf_counter()
        r = solver(x0=start, lbx=planner._lbx, ubx=planner._ubx, lbg=planner._lbg, ubg=planner._ubg)
        stats = solver.stats()
        row[label] = {
            "status": stats["return_status"],
            "iterations": stats["iter_count"],
            "wall": time.perf_counter() - tic,
            "objective_gap": float(r["f"]) - float(f_star[0]),  # f = -J: > 0 is a lower J
            "max_dx": float(np.abs(np.asarray(r["x"]).ravel() - xs).max()),
        }
    return row


def difference_operator(n: int, N: int, order: int) -> ca.DM:
    """The ``order``-th difference (1-3) over the steps of x = [q_1; ..; q_N] (n joints per
    step), joint by joint: (n (N - order)) x (n N)."""
    coefficients = {1: [-1.0, 1.0], 2: [1.0, -2.0, 1.0], 3: [-1.0, 3.0, -3.0, 1.0]}[order]
    rows, cols, values = [], [], []
    for k in range(N - order):
        for j in range(n):
            for i, c in enumerate(coefficients):
                rows.append(k * n + j)
                cols.append((k + i) * n + j)
                values.append(c)
    return ca.DM.triplet(rows, cols, ca.DM(values), n * (N - order), n * N)


def damped_probe(name: str, N: int, damping: list[tuple[int, float]]) -> dict[str, Any]:
    """Iterations of the NLP and of the NLP with rho R'R added to Ipopt's Hessian (for each
    (order, rho) of ``damping``), each from the coarse start with the near-start options."""
    planner, sol, row = solved_nlp(name, N)
    d, xs = planner.derivatives, sol["x"]
    f_star = float(d["grad_f"](xs, [])[0])
    nlp, options = planner._ipopt_problem
    x, prob = nlp["x"], planner.problem
    f, grad = d["grad_f"](x, [])
    g, jac = d["jac_g"](x, [])
    ipopt = {**options["ipopt"], **near_start_options(N, planner.tol)}
    start = coarse_start(planner)
    row["damped"] = []
    for order, rho in damping:
        R = difference_operator(prob.robot.nq, N, order)
        M = ca.triu(rho * prob.dt ** (1 - 2 * order) * (R.T @ R))
        functions = _ipopt_functions(
            x,
            f,
            grad,
            g,
            jac,
            lambda lam_f, lam_g, M=M: d["hess_lag"](x, [], lam_f, lam_g) + lam_f * M,
        )
        solver = ca.nlpsol(f"damped{order}", "ipopt", nlp, {**options, **functions, "ipopt": ipopt})
        tic = time.perf_counter()
        r = solver(x0=start, lbx=planner._lbx, ubx=planner._ubx, lbg=planner._lbg, ubg=planner._ubg)
        stats = solver.stats()
        row["damped"].append({
            "order": order, "rho": rho, "status": stats["return_status"],
            "iterations": stats["iter_count"], "wall": time.perf_counter() - tic,
            "objective_gap": float(r["f"]) - f_star,
        })  # fmt: skip
    return row


def sqp_probe(
    name: str, N: int, iterations: int, radius: float, multipliers: str
) -> dict[str, Any]:
    """The first ``iterations`` of a trust-region SQP from the coarse start, its first
    Hessian at zero multipliers or at the solution's (``multipliers``)."""
    problem = task_problem(name).with_steps(N)
    planner = StagewiseNLP(problem, case_zeta(name), solver="ipopt")
    sol, _ = solve_with_multipliers(planner, "coarse")
    d = planner.derivatives
    f_star = float(d["grad_f"](sol["x"], [])[0])
    weight = 10.0 * float(np.abs(sol["lam_g"]).max())

    def excess(g: np.ndarray) -> np.ndarray:
        return np.maximum(planner._lbg - g, 0.0) + np.maximum(g - planner._ubg, 0.0)

    def merit(x: np.ndarray) -> tuple[float, float, float]:
        f = float(d["grad_f"](x, [])[0])
        v = excess(np.asarray(d["jac_g"](x, [])[0]).ravel())
        return f + weight * v.sum(), f, float(v.max())

    x = coarse_start(planner)
    lam = sol["lam_g"].copy() if multipliers == "solution" else np.zeros(len(planner._lbg))
    phi, f, viol = merit(x)
    steps = []
    for _ in range(iterations):
        qp = local_qp(planner, x, lam)
        solver = qp_solver(planner, qp, {"max_iter": 200})
        r = solver(
            x0=np.zeros(len(x)),
            lbx=np.maximum(planner._lbx - x, -radius),
            ubx=np.minimum(planner._ubx - x, radius),
            lbg=qp["lbg"],
            ubg=qp["ubg"],
        )
        dx = np.asarray(r["x"]).ravel()
        model = float(qp["grad"] @ dx + 0.5 * dx @ np.asarray(qp["hess"] @ dx).ravel())
        linear = qp["g"] + np.asarray(qp["jac"] @ dx).ravel()
        predicted = phi - (f + model + weight * excess(linear).sum())
        phi_new, f_new, viol_new = merit(x + dx)
        ratio = (phi - phi_new) / predicted if predicted > 0 else float("-inf")
        accepted = ratio > 0.1 and solver.stats()["success"]
        steps.append({
            "radius": radius, "qp_status": solver.stats()["return_status"],
            "qp_iterations": solver.stats()["iter_count"], "max_dx": float(np.abs(dx).max()),
            "ratio": ratio, "accepted": bool(accepted), "objective_gap": f - f_star,
            "violation": viol,
        })  # fmt: skip
        print(name, N, steps[-1], file=sys.stderr, flush=True)
        if accepted:
            x, lam = x + dx, np.asarray(r["lam_g"]).ravel()
            phi, f, viol = phi_new, f_new, viol_new
            if ratio > 0.75 and np.abs(dx).max() > 0.9 * radius:
                radius *= 2.0
        else:
            radius /= 4.0
    return {
        "task": name,
        "N": N,
        "multipliers": multipliers,
        "objective_at_solution": f_star,
        "steps": steps,
    }


#: an iteration line of Ipopt's journal: iter (r: restoration), objective, inf_pr, inf_du,
#: lg(mu), ||d||, lg(rg), alpha_du, alpha_pr (with its one-letter tag), ls
JOURNAL_ROW = re.compile(
    r"^\s*(\d+)r?\s+\S+\s+\S+\s+\S+\s+\S+\s+\S+\s+\S+\s+\S+\s+([0-9.eE+-]+)[a-zA-Z]?\s+(\d+)\s*$",
    re.M,
)


def step_lengths(name: str, N: int) -> dict[str, Any]:
    """alpha_pr and ls of each iteration of the default fine solve (the last journal)."""
    problem = task_problem(name).with_steps(N)
    planner = StagewiseNLP(problem, case_zeta(name), solver="ipopt", print_level=5)
    with capture_c_stdout() as out:
        traj = planner.solve("coarse", warn=False)
    journal = "".join(out).split("This is Ipopt")[-1]
    rows = [(float(a), int(ls)) for _, a, ls in JOURNAL_ROW.findall(journal)][1:]
    cut = [(a, ls) for a, ls in rows if a < 0.99]
    return {
        "task": name,
        "N": N,
        "iterations": traj.info["iterations"],
        "steps": rows,
        "cut": len(cut),
        "cut_at_first_trial": sum(ls == 1 for _, ls in cut),
        "cut_below_0.1": sum(a < 0.1 for a, _ in cut),
    }


def report(res: dict[str, Any]) -> str:
    lines = header("The NLP's linearization: iterations against N", "linearized_qp.py", res)
    if res.get("qp"):
        lines += ["", "## The QP at the solution, from the coarse start", ""]
        heads = ["task", "N", "NLP it (near options)", "NLP s"]
        heads += ["QP plain: status, it, s", "QP near: status, it, s", "QP max |dx| plain / near"]

        def qp_cell(r: dict[str, Any]) -> str:
            return f"{r['status']}, {r['iterations']}, {r['wall']:.2f}"

        rows = [
            [r["task"], str(r["N"]), str(r["nlp_iterations"]), f"{r['nlp_wall']:.2f}",
             qp_cell(r["plain"]), qp_cell(r["near"]),
             f"{r['plain']['max_dx']:.2g} / {r['near']['max_dx']:.2g}"]
            for r in res["qp"]
        ]  # fmt: skip
        lines.append(markdown_table(heads, rows))
    if res.get("split"):
        lines += ["", "## The rows' curvature and the objective's apart, from the coarse start", ""]
        lines += ["f - f*: the variant's optimum against the NLP's (f = -J); max |dx| from x*.", ""]
        heads = ["task", "N", "NLP it", "linear rows: status, it, f - f*, max |dx|"]
        heads += ["quadratic objective: status, it, f - f*, max |dx|"]

        def split_cell(r: dict[str, Any]) -> str:
            return f"{r['status']}, {r['iterations']}, {r['objective_gap']:.1e}, {r['max_dx']:.1e}"

        rows = [
            [r["task"], str(r["N"]), str(r["nlp_iterations"]), split_cell(r["linear_rows"]),
             split_cell(r["quadratic_objective"])]
            for r in res["split"]
        ]  # fmt: skip
        lines.append(markdown_table(heads, rows))
    if res.get("damped"):
        lines += ["", "## The Hessian damped by rho R'R (R: a difference of the joints)", ""]
        lines += ["f - f*: where Ipopt stopped against the NLP's optimum (f = -J).", ""]
        heads = ["task", "N", "NLP it", "order", "rho", "status", "it", "s", "f - f*"]
        rows = [
            [r["task"], str(r["N"]), str(r["nlp_iterations"]), str(v["order"]), f"{v['rho']:g}",
             v["status"], str(v["iterations"]), f"{v['wall']:.1f}", f"{v['objective_gap']:.1e}"]
            for r in res["damped"] for v in r["damped"]
        ]  # fmt: skip
        lines.append(markdown_table(heads, rows))
    if res.get("steps"):
        lines += ["", "## The NLP's step lengths (the default fine solve, Ipopt's journal)", ""]
        heads = [
            "task",
            "N",
            "iterations",
            "alpha_pr < 0.99",
            "of them at ls = 1",
            "alpha_pr < 0.1",
        ]
        rows = [
            [r["task"], str(r["N"]), str(r["iterations"]), str(r["cut"]),
             str(r["cut_at_first_trial"]), str(r["cut_below_0.1"])]
            for r in res["steps"]
        ]  # fmt: skip
        lines.append(markdown_table(heads, rows))
    for run in res.get("sqp", []):
        first = run.get("multipliers", "zero")
        title = f"## Trust-region SQP, {run['task']} at N = {run['N']}, first multipliers {first}"
        lines += ["", title, "", "J* - J: the gap before the step.", ""]
        heads = ["SQP it", "radius [rad]", "QP status, it", "max |dx|", "ratio", "step"]
        heads += ["J* - J", "max violation"]
        rows = [
            [str(k), f"{s['radius']:.3g}", f"{s['qp_status']}, {s['qp_iterations']}",
             f"{s['max_dx']:.3g}", f"{s['ratio']:.3g}", "accepted" if s["accepted"] else "rejected",
             f"{s['objective_gap']:.3e}", f"{s['violation']:.2e}"]
            for k, s in enumerate(run["steps"])
        ]  # fmt: skip
        lines.append(markdown_table(heads, rows))
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    p = script_parser(__doc__)
    p.add_argument("--parts", type=comma_list(), default="qp,sqp")
    p.add_argument("--tasks", type=comma_list(), default="A,B")
    p.add_argument("--N", type=comma_list(int), default="1000,2000,4000")
    p.add_argument("--sqp-task", default="A")
    p.add_argument("--sqp-N", type=int, default=1000)
    p.add_argument("--sqp-iterations", type=int, default=12)
    p.add_argument("--radius", type=float, default=0.05, help="first trust radius [rad]")
    p.add_argument("--sqp-multipliers", choices=["zero", "solution"], default="zero")
    p.add_argument(
        "--damping",
        type=comma_list(),
        default="3:1e-6,2:1e-4",
        help="ORDER:RHO,... of the damped part (difference order 1-3, rho in physical units)",
    )
    p.add_argument("--out", default=str(RESULTS / "linearized_qp"), help="'' for no files")
    args = p.parse_args(argv)
    res = new_results(argv)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        damping = [(int(o), float(r)) for o, r in (item.split(":") for item in args.damping)]
        damped = partial(damped_probe, damping=damping)
        for part, probe in (("qp", qp_probe), ("split", split_probe), ("damped", damped)):
            if part in args.parts:
                res[part] = []
                for name in args.tasks:
                    for N in args.N:
                        res[part].append(probe(name, N))
                        print(res[part][-1], file=sys.stderr, flush=True)
        if "sqp" in args.parts:
            res["sqp"] = [
                sqp_probe(
                    args.sqp_task, args.sqp_N, args.sqp_iterations, args.radius,
                    args.sqp_multipliers,
                )
            ]  # fmt: skip
        if "steps" in args.parts:
            res["steps"] = [step_lengths(name, N) for name in args.tasks for N in args.N]
    finish(res, report, args.out)


if __name__ == "__main__":
    main()
