"""The markdown report of ``bench_receding.py``: one function per section (times in us)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from common import columns_table, header, sections_report
from receding_sections import TARGET

from ocp_slosh.report import fmt

Column = tuple[str, Callable[[dict[str, Any]], Any]]


def us(x: Any) -> str:
    return fmt(x, 1)


def key_columns(gradient: bool = True) -> list[Column]:
    cols: list[Column] = [
        ("scen", lambda r: r["scenario"]),
        ("zeta", lambda r: us(r["zeta"])),
        ("plugin", lambda r: r["solver"]),
    ]
    return cols + [("grad", lambda r: r["gradient"])] if gradient else cols


def stat_columns(key: str, label: str, stats: tuple[str, ...]) -> list[Column]:
    short = {"median": "med"}
    return [(f"{label} {short.get(s, s)}", lambda r, s=s: us(r[key][s])) for s in stats]


def _intro(res: dict[str, Any]) -> list[str]:
    cfg = res["config"]
    return [
        *header("Online receding QP", "bench_receding.py", res),
        "p99 and max include preemption by other processes.",
        f"Mode: {cfg['mode']}, {cfg['reps']} timed rollouts of {cfg['steps_per_rollout']} "
        "steps per configuration (after one warm-up), through `ocp_slosh.simulate`; wall "
        f"time of the run {cfg.get('wall_s', 0):.0f} s.",
    ]


def vm_section(res: dict[str, Any]) -> list[str]:
    cols = key_columns() + stat_columns("step", "step", ("median", "p99", "max"))
    cols += stat_columns("fused", "fused", ("median", "p99", "max"))
    cols += [
        ("QP fails", lambda r: r["qp_failures"]),
        ("max slack", lambda r: f"{r['slack_max']:.1e}"),
    ]
    return [
        "## RecedingQP on the CasADi VM (us per control step)",
        "step(): the whole call a user's loop makes; fused: the bare `fused_step` call, "
        "replayed on the inputs step() gave it; QP fails: steps whose `last['success']` is "
        "False.",
        "",
        columns_table(cols, res["vm"]),
    ]


def profile_section(res: dict[str, Any]) -> list[str]:
    names = ["step()", "fused call", "fused buffer", "qp_data", "SX instr", "QP", "stats()"]
    keys = ["step", "fused_call", "fused_buffer", "qp_data_buffer", None, "qp_buffer"]
    keys += ["stats_call", "python_in_step", "conversions_in_call"]
    names += ["Python in step()", "conversions"]
    cols = key_columns() + [
        (nm, lambda r, k=k: us(r[k]) if k else r["qp_data_instructions"])
        for nm, k in zip(names, keys, strict=True)
    ]
    p = res["profile"][0]
    return [
        "## Profile of one step (medians, us)",
        "fused buffer: the same Function evaluated through `Function.buffer` (no argument "
        "conversion); qp_data: the SX data Function alone; QP: the conic alone (buffer); "
        "Python in step(): step() minus the fused call; conversions: fused call minus fused "
        "buffer.",
        "",
        columns_table(cols, res["profile"]),
        "",
        f"One numpy->DM conversion ({p['p_size']} numbers): {us(p['dm_from_numpy'])} us; one "
        f"DM->numpy ({p['z_size']}): {us(p['numpy_from_dm'])} us.",
    ]


def baseline_section(res: dict[str, Any]) -> list[str]:
    cols = key_columns() + stat_columns("step", "step", ("median", "p99"))
    cols += [
        ("of which QP call", lambda r: us(r["qp_call"]["median"])),
        ("ratio", lambda r: fmt(r["ratio"], 2)),
        ("max abs dq vs RecedingQP", lambda r: f"{r['max_dq_vs_receding']:.1e}"),
        ("QP fails", lambda r: r["qp_failures"]),
    ]
    return [
        "## Plain baseline (`common.PlainReceding`: the project's `qp_data` and `qp` called "
        "separately per step, state in Python)",
        "ratio = baseline step() / RecedingQP step() (medians), same configuration; max abs "
        "dq: joint positions of its rollout against RecedingQP's [rad].",
        "",
        columns_table(cols, res["baseline"]),
    ]


def _notes(c: dict[str, Any]) -> str:
    notes = []
    if c.get("call_errors"):
        notes.append(f"{c['call_errors']} bare calls raised")
    if c.get("buffer_nonzero_returns"):
        notes.append(f"{c['buffer_nonzero_returns']} buffer evaluations returned nonzero")
    return "; ".join(notes)


def compiled_section(res: dict[str, Any]) -> list[str]:
    ok = [c for c in res["compiled"] if "error" not in c]
    cols = key_columns() + [("compile/load s", lambda r: fmt(r["compile_s"], 2))]
    cols += stat_columns("step", "step", ("median", "p99", "max"))
    cols += stat_columns("fused_call", "call", ("median",))
    cols += stat_columns("fused_buffer", "buffer", ("median", "p99"))
    cols += [
        ("max abs dq vs VM", lambda r: f"{r['max_dq_vs_vm']:.1e}"),
        ("max abs out diff", lambda r: f"{r['max_output_diff_vs_vm']:.1e}"),
        ("notes", _notes),
    ]
    parts = [
        "## Fused step compiled to C (`ctl.fused_step = compile_function(...)`)",
        "step(): `RecedingQP.step()` calling the compiled Function; call: the bare compiled "
        "call; buffer: the compiled Function through `Function.buffer`. compile/load: "
        "`compile_function` wall time (about 0.02 s when the library is cached). max abs dq: "
        "joint positions of the rollout vs the VM rollout; max abs out diff: outputs on the "
        "recorded inputs.",
        "",
        columns_table(cols, ok),
    ]
    errors = [c for c in res["compiled"] if "error" in c]
    parts += [f"\n{c['scenario']} {c['zeta']:g} {c['solver']}: {c['error']}" for c in errors]
    if ok:
        c0 = ok[0]
        parts.append(
            f"\n`stats()` of the compiled (external) Function: `{c0['stats_of_external']}`; "
            f"step() reports statuses {c0['step_statuses']} and counts {c0['steps_failed']} of "
            f"{res['config']['steps_per_rollout']} steps as failed."
        )
    return parts


def target_section(res: dict[str, Any]) -> list[str]:
    cols: list[Column] = [
        ("path", lambda t: t["path"]),
        ("configs", lambda t: t["configs"]),
        ("median range", lambda t: f"{us(t['median_min'])}-{us(t['median_max'])}"),
        ("worst p99", lambda t: us(t["p99_max"])),
        ("speedup", lambda t: f"{us(t['speedup_min'])}-{us(t['speedup_max'])}"),
        ("meet target", lambda t: f"{t['meets']}/{t['configs']}"),
    ]
    return [
        f"## Against the target (median <= {TARGET['median']:g} us, p99 <= "
        f"{TARGET['p99']:g} us, >= {TARGET['speedup']:g}x faster than the baseline)",
        "speedup = plain baseline step() median / this path's median, same scenario, zeta, "
        "plugin and gradient.",
        "",
        columns_table(cols, res["target"]),
    ]


SECTIONS = {
    "vm": vm_section,
    "profile": profile_section,
    "baseline": baseline_section,
    "compiled": compiled_section,
    "target": target_section,
}


def report(res: dict[str, Any]) -> str:
    return sections_report(_intro(res), SECTIONS, res)
