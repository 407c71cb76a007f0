"""The two readings of the corridor (problem option ``corridor_state``) side by side: what
eq. 13 as written ("shared") changes against the default ("per-target") for the offline plans
and for the slosh-aware planner with its default liquid bounds.

For every task (A at zeta = 0.3, B at 0.1, generated tasks at 0.3) and reading: the
quasi-static offline plan (``plan_offline`` from its default start) and the slosh-aware plan
from it (``slosh_model=True``, bounds ``--bounds``: the surface angle while moving and after
arrival [deg]), each judged by ``evaluate``. ``--extra-bounds`` adds bound pairs for the
shared reading of A only (where the default pair is not met). A solve that ends without
converging is a row with the solver's status, not an error.

    python benchmarks/corridor_state.py --out benchmarks/results/corridor_state_session22
    python benchmarks/corridor_state.py --tasks A --states shared --extra-bounds '' --out ''
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import RESULTS, case_zeta, comma_list, finish, header, new_results, task_problem  # noqa: E402

import ocp_slosh as osl  # noqa: E402
from ocp_slosh.report import markdown_table  # noqa: E402


def bound_pair(text: str) -> tuple[float, float]:
    """'0.3/0.15' -> (0.3, 0.15): the surface-angle bounds while moving / after arrival."""
    moving, _, after = text.partition("/")
    return float(moving), float(after)


bound_pair.__name__ = "moving/residual bound"


def case(name: str, state: str, bounds: tuple[float, float]) -> dict[str, Any]:
    """The quasi-static and the slosh-aware offline plan of one task, reading and bound pair."""
    problem = task_problem(name).with_options(corridor_state=state)
    zeta = case_zeta(name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        quasi = osl.plan_offline(problem, zeta, on_failure="return")
        tic = time.perf_counter()
        aware = osl.plan_offline(
            problem,
            zeta,
            warm_start=quasi,
            slosh_model=True,
            slosh_bound_deg=bounds[0],
            residual_bound_deg=bounds[1],
            on_failure="return",
        )
        wall = time.perf_counter() - tic
    mq, ma = osl.evaluate(quasi, problem), osl.evaluate(aware, problem)
    return {
        "task": name,
        "zeta": zeta,
        "corridor_state": state,
        "bounds": list(bounds),
        "quasi": {
            "status": mq.status,
            "objective": mq.objective,
            "max_slosh_deg": mq.max_slosh_deg,
            "residual_slosh_deg": mq.residual_slosh_deg,
            "path_deviation_mm": mq.path_deviation_mm,
        },
        "aware": {
            "solver_status": aware.info["solver_status"],
            "iterations": aware.info["iterations"],
            "status": ma.status,
            "max_slosh_deg": ma.max_slosh_deg,
            "residual_slosh_deg": ma.residual_slosh_deg,
            "mean_m_ratio": ma.mean_manipulability / mq.mean_manipulability,
            "path_deviation_mm": ma.path_deviation_mm,
            "wall_time": wall,
        },
    }


def report(res: dict[str, Any]) -> str:
    lines = header("Corridor readings", "corridor_state.py", res)
    lines += [
        "",
        "Quasi-static offline plan, then the slosh-aware plan from it with the bounds shown "
        "(surface angle while moving / after arrival), both judged by `evaluate`.",
        "",
    ]
    heads = [
        "task",
        "ζ [m]",
        "corridor_state",
        "bounds [deg]",
        "quasi status",
        "quasi slosh max / residual [deg]",
    ]
    heads += ["quasi path dev. [mm]", "slosh-aware solver", "it", "status"]
    heads += ["slosh max / residual [deg]", "mean m / quasi", "path dev. [mm]", "wall [s]"]
    rows = []
    for r in res["cases"]:
        q, a = r["quasi"], r["aware"]
        rows.append([
            r["task"], f"{r['zeta']:g}", r["corridor_state"], "{:g} / {:g}".format(*r["bounds"]),
            q["status"], f"{q['max_slosh_deg']:.2f} / {q['residual_slosh_deg']:.2f}",
            f"{q['path_deviation_mm']:.1f}", a["solver_status"], str(a["iterations"]), a["status"],
            f"{a['max_slosh_deg']:.3f} / {a['residual_slosh_deg']:.3f}",
            f"{a['mean_m_ratio']:.3f}", f"{a['path_deviation_mm']:.1f}", f"{a['wall_time']:.1f}",
        ])  # fmt: skip
    return "\n".join([*lines, markdown_table(heads, rows)]) + "\n"


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", type=comma_list(), default="A,B,gen0,gen1,gen2")
    p.add_argument("--states", type=comma_list(), default="per-target,shared")
    p.add_argument("--bounds", type=bound_pair, default="0.3/0.15", help="the default pair")
    p.add_argument(
        "--extra-bounds",
        type=comma_list(bound_pair),
        default="0.5/0.25,0.6/0.3,0.7/0.35",
        help="further pairs for A on the shared reading",
    )
    p.add_argument("--out", default=str(RESULTS / "corridor_state"), help="'' for no files")
    args = p.parse_args(argv)
    res = new_results(argv)
    res["cases"] = []
    for name in args.tasks:
        for state in args.states:
            pairs = [args.bounds]
            if name == "A" and state == "shared":
                pairs += args.extra_bounds
            for bounds in pairs:
                res["cases"].append(case(name, state, bounds))
                c = res["cases"][-1]
                print(name, state, bounds, c["aware"]["solver_status"], c["aware"]["status"],
                      file=sys.stderr, flush=True)  # fmt: skip
    finish(res, report, args.out)


if __name__ == "__main__":
    main()
