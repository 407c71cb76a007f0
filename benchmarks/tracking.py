"""Tracking on a physics engine (issue 16): plans and controllers on MuJoCo against the ideal plant.

For problems A and B at zeta = 0.3: the greedy receding QP as the controller in the loop, its
rollout replayed as a plan (``ocp-slosh track``), the offline plan replayed (the paper's set,
and with a joint-acceleration limit of 10 rad/s^2, from and to rest) and the MPC in the loop
(both sets; on MuJoCo's ramped drive told its half-step lag, ``command_lag=0.5``); each on
the ideal plant and on MuJoCo (the iiwa 7 with the glass's payload under the 1 kHz tracker,
the command ramped over its step; also held), without and with measurement noise 1e-3 rad
plus one step of latency. Reported: status, arrival [mm], peak / residual slosh [deg]
against the plan's own (ideal plant, no noise), max |q - q_plan| [rad], peak |tau|/tau_max
per joint (MuJoCo: applied; ideal plant: RNEA) and the substeps that saturated. Then the
saturation case: A's motion in 0.5 s (docs/scenario_a_0.5s.toml; greedy plan, which RNEA
flags) tracked on MuJoCo. Writes benchmarks/results/tracking.md/.json and
docs/tracking_A_offline_mujoco.png, docs/tracking_saturation_A_0.5s.png. Run:
``python benchmarks/tracking.py`` (about 6 min: the MPC's windows build for a minute each).
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import numpy as np  # noqa: E402
from common import RESULTS, machine_info, machine_text, script_parser  # noqa: E402

import ocp_slosh as osl  # noqa: E402
from ocp_slosh.plot_tracking import plot_tracking, tracking_data  # noqa: E402
from ocp_slosh.problems import load  # noqa: E402
from ocp_slosh.report import fmt, markdown_table, write_json, write_markdown  # noqa: E402
from ocp_slosh.solvers.replay import PlanReplay  # noqa: E402

ZETA = 0.3
ACCELERATION_LIMIT = 10.0  # rad/s^2, the problems' joint_acceleration_limit of the smooth runs
LIMITED = f"{ACCELERATION_LIMIT:g} rad/s^2"
LOOPS = {  # label -> simulate() keywords
    "ideal": {},
    "mujoco": {"plant": "mujoco"},
    "mujoco, held command": {"plant": "mujoco", "plant_options": {"reference": "hold"}},
    "ideal, noise+latency": {"noise": 1e-3, "latency": 1},
    "mujoco, noise+latency": {"plant": "mujoco", "noise": 1e-3, "latency": 1},
}
DOCS = Path(__file__).resolve().parents[1] / "docs"


def row(problem: osl.Problem, traj: osl.Trajectory, plan: osl.Trajectory, ref: osl.Metrics) -> dict:
    """The figures of one closed-loop run against its plan's metrics ``ref``."""
    m = osl.evaluate(traj, problem)
    data = tracking_data(traj, problem)
    ratio = np.max(np.abs(data.torque), axis=0) / problem.robot.effort_limit
    return {
        "status": m.status,
        "arrival_mm": m.arrival_error_mm,
        "peak_deg": m.max_slosh_deg,
        "residual_deg": m.residual_slosh_deg,
        "peak_vs_plan_deg": m.max_slosh_deg - ref.max_slosh_deg,
        "residual_vs_plan_deg": m.residual_slosh_deg - ref.residual_slosh_deg,
        "max_dq_rad": float(np.max(np.abs(traj.q - plan.q))),
        "torque_ratio": ratio.tolist(),
        "torque_source": data.torque_source,
        "saturated_substeps": [int(v) for v in traj.info.get("plant_saturated_substeps", [])],
    }


def study(name: str) -> dict:
    problem = load(name)
    smooth = problem.with_options(joint_acceleration_limit=ACCELERATION_LIMIT)
    greedy = osl.run_receding(problem, ZETA)
    offline = osl.plan_offline(problem, ZETA, warm_start=greedy)
    limited = osl.plan_offline(smooth, ZETA, warm_start=greedy)
    out: dict = {}
    plans = (("greedy plan", problem, greedy), ("offline plan", problem, offline),
             (LIMITED + " offline plan", smooth, limited))  # fmt: skip
    for label, prob, plan in plans:
        ref = osl.evaluate(plan, prob)
        out[label] = {k: row(prob, PlanReplay(prob, plan).run(**kw), plan, ref)
                      for k, kw in LOOPS.items()}  # fmt: skip
        if label.startswith(LIMITED) and name == "A":
            traj = PlanReplay(prob, plan).run(plant="mujoco")
            plot_tracking(traj, prob, DOCS / "tracking_A_offline_mujoco.png")
    ref = osl.evaluate(greedy, problem)
    out["greedy controller"] = {
        k: row(problem, osl.run_receding(problem, ZETA, **kw), greedy, ref)
        for k, kw in LOOPS.items()
    }
    for label, prob in (("MPC", problem), (LIMITED + " MPC", smooth)):
        mpc = osl.solvers.MPC(prob, ZETA)
        ideal = mpc.run(warn=False)
        ref = osl.evaluate(ideal, prob)
        out[label] = {}
        for k, kw in LOOPS.items():  # the MPC is told the ramped drive's half-step lag
            ramped = kw.get("plant") == "mujoco" and "plant_options" not in kw
            mpc.command_lag = 0.5 if ramped else 0.0
            out[label][k] = row(prob, mpc.run(warn=False, **kw), ideal, ref)
    return out


def saturation() -> dict:
    """A's motion in 0.5 s: the greedy plan (its RNEA torques) and its replay on MuJoCo."""
    fast = load(DOCS / "scenario_a_0.5s.toml")  # problem A in 0.5 s
    plan = osl.run_receding(fast, ZETA)
    ref = osl.evaluate(plan, fast)
    tracked = PlanReplay(fast, plan).run(plant="mujoco")
    plot_tracking(tracked, fast, DOCS / "tracking_saturation_A_0.5s.png")
    return {
        "plan_status": ref.status,
        "plan_torque_ratio": ref.peak_torque_ratio,
        "plan_worst_violation": ref.worst_violation,
        "plan_arrival_mm": ref.arrival_error_mm,
        "tracked": row(fast, tracked, plan, ref),
        "tracked_message": tracked.info["status_message"],
        "substeps": tracked.info["plant_substeps"],
    }


def meets(r: dict) -> bool:
    """Issue 16's criterion for one MuJoCo run (see the report)."""
    close = True
    for k in ("peak", "residual"):
        ideal = r[f"{k}_deg"] - r[f"{k}_vs_plan_deg"]
        close = close and abs(r[f"{k}_vs_plan_deg"]) <= max(0.1, 0.1 * ideal)
    return close and r["arrival_mm"] <= 2.0 and max(r["torque_ratio"]) <= 1.0


def _ratios(values: list[float]) -> str:
    return " ".join(f"{v:.2f}" for v in values)


def _counts(values: list[int]) -> str:
    return " ".join(str(int(v)) for v in values) or "-"


def report(res: dict) -> str:
    lines = ["# Tracking on MuJoCo: `python benchmarks/tracking.py`", "", "## Machine",
             machine_text(res["machine"]), "",
             f"## A and B at zeta = {ZETA}: closed loops against the plan (ideal plant, no noise)",
             "", "Noise: 1e-3 rad on every measured joint; latency: one control step. Torque "
             "ratios: MuJoCo's applied torques (peak per step) or, on the ideal plant, RNEA "
             "of the trajectory (payload included).", ""]  # fmt: skip
    head = ["problem", "run", "loop", "status", "arrival [mm]", "peak / residual slosh [deg]",
            "vs plan [deg]", "max abs(q - q_plan) [rad]", "peak abs(tau)/tau_max per joint",
            "saturated substeps"]  # fmt: skip
    body = []
    for name in ("A", "B"):
        for run, loops in res[name].items():
            for loop, r in loops.items():
                body.append([name, run, loop, r["status"], fmt(r["arrival_mm"], 3),
                             f"{fmt(r['peak_deg'])} / {fmt(r['residual_deg'])}",
                             f"{r['peak_vs_plan_deg']:+.2f} / {r['residual_vs_plan_deg']:+.2f}",
                             f"{r['max_dq_rad']:.2e}", _ratios(r["torque_ratio"]),
                             _counts(r["saturated_substeps"])])  # fmt: skip
    lines += [markdown_table(head, body), "", "![A offline on MuJoCo]"
              "(../../docs/tracking_A_offline_mujoco.png)", ""]  # fmt: skip
    lines += [
        "## Issue 16's criterion on MuJoCo (no noise): arrival <= 2 mm, peak and residual "
        "slosh within 0.1 deg or 10 % of the ideal rollout, torques within limits",
        "",
    ]
    body = []
    for name in ("A", "B"):
        for run, loops in res[name].items():
            r = loops["mujoco"]
            body.append([name, run, fmt(r["arrival_mm"], 3),
                         f"{r['peak_vs_plan_deg']:+.2f} / {r['residual_vs_plan_deg']:+.2f}",
                         f"{max(r['torque_ratio']):.2f}", "yes" if meets(r) else "no"])  # fmt: skip
    lines += [markdown_table(["problem", "run", "arrival [mm]", "slosh vs ideal [deg]",
                              "max tau/tau_max", "meets"], body), ""]  # fmt: skip
    s = res["saturation"]
    t = s["tracked"]
    lines += ["## Saturation: A's motion in 0.5 s (greedy plan, zeta = 0.3)", "",
              f"Plan (RNEA): status `{s['plan_status']}` by {s['plan_worst_violation']:.0f} Nm, "
              f"peak abs(tau)/tau_max {_ratios(s['plan_torque_ratio'])}, arrival "
              f"{s['plan_arrival_mm']:.1f} mm.", "",
              f"Tracked on MuJoCo: status `{t['status']}` ({s['tracked_message']}); applied "
              f"peak ratios {_ratios(t['torque_ratio'])}; saturated substeps per joint "
              f"{_counts(t['saturated_substeps'])} of {s['substeps']}; "
              f"arrival {t['arrival_mm']:.1f} mm; slosh {t['peak_deg']:.1f} / "
              f"{t['residual_deg']:.1f} deg.", "",
              "![A in 0.5 s on MuJoCo](../../docs/tracking_saturation_A_0.5s.png)"]  # fmt: skip
    return "\n".join(lines)


def main() -> int:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = {"machine": machine_info(), "A": study("A"), "B": study("B")}
        res["saturation"] = saturation()
    text = report(res)
    print(text)
    write_json(RESULTS / "tracking.json", res)
    write_markdown(RESULTS / "tracking.md", text)
    print(f"\nwritten {RESULTS / 'tracking.md'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    script_parser(__doc__).parse_args()
    raise SystemExit(main())
