"""``ocp-slosh compare``: the online receding QP and the offline horizon NLP over several
zetas, with figures, ``report.md``, ``metrics.json`` and the tables printed."""

from __future__ import annotations

import argparse
import shlex
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from ocp_slosh.report import fmt, markdown_table, metrics_table, write_json, write_markdown

from .common import (
    Stopwatch,
    comma_items,
    number_tag,
    one_line,
    prepare_out,
    progress,
    rollout_options_given,
    safe_name,
    scalar_info,
)
from .runs import (
    MPC_NAMED,
    check_greedy_problem,
    check_mpc,
    check_offline_set,
    iterations_text,
    mpc_options,
    offline_failed,
    offline_options,
    online_options,
    problem_from_args,
    problem_label,
    problem_tag,
    run_mpc,
    run_offline,
    run_online,
    start_run,
)


def _label(kind: str, zeta: float, suffix: str = "") -> str:
    return f"{kind} ζ={number_tag(zeta)}{suffix}"


def _step_times_ms(traj: Any) -> np.ndarray:
    return 1e3 * np.asarray(traj.info.get("step_times", [np.nan]), dtype=float)


def compute_table(
    zetas: list[float],
    online: dict[float, Any],
    offline: dict[float, Any],
    mpc: dict[float, Any] | None = None,
) -> str:
    """Markdown: per-step compute time of the online QP per zeta (the paper's Table 1), of the
    MPC when it ran (its steps and its pre-motion ``reset_time``) and the offline solve."""
    headers = ["ζ [m]"]
    if online:
        headers += ["online step mean [ms]", "online step max [ms]", "online steps"]
    if mpc:
        headers += ["mpc step mean [ms]", "mpc step max [ms]", "mpc reset [s]", "mpc status"]
    if offline:
        headers += ["offline solve [s]", "offline iterations", "offline status"]
    rows = []
    for z in zetas:
        row: list[Any] = [f"{z:g}"]
        if online:
            st = _step_times_ms(online[z])
            row += [fmt(st.mean(), 3), fmt(st.max(), 3), st.size]
        if mpc:
            st, info = _step_times_ms(mpc[z]), mpc[z].info
            row += [fmt(st.mean(), 3), fmt(st.max(), 3), fmt(float(info.get("reset_time", 0.0)))]
            row.append(info.get("status", "-"))
        if offline:
            info = offline[z].info if z in offline else {}
            solve = float(info.get("solve_time", np.nan))
            row += [fmt(solve), info.get("iterations", "-"), info.get("status", "-")]
        rows.append(row)
    return markdown_table(headers, rows)


def gap_table(
    zetas: list[float],
    online: dict[float, Any],
    offline: dict[float, Any],
    unconverged: dict[float, str] | None = None,
    head: str = "offline − online",
) -> str:
    """Markdown: ``offline`` minus ``online`` for every scalar metric, one column per zeta
    (``head`` names the difference, e.g. ``"mpc − online"``).

    ``unconverged`` maps the zetas whose offline plan did not succeed to its status: their
    columns are marked with a dagger and a note follows the table.
    """
    from ocp_slosh.metrics import Metrics

    unconverged = unconverged or {}
    zs = [z for z in zetas if z in offline]
    heads = [f"ζ={number_tag(z)}" + (" †" if z in unconverged else "") for z in zs]
    rows = []
    for attr, label, f in Metrics.FIELDS:
        signed = f.replace("{:", "{:+")
        rows.append(
            [label]
            + [signed.format(getattr(offline[z], attr) - getattr(online[z], attr)) for z in zs]
        )
    table = markdown_table([head, *heads], rows)
    if unconverged:
        which = ", ".join(f"ζ={number_tag(z)}: {status}" for z, status in unconverged.items())
        table += (
            f"\n\n† the offline plan did not succeed ({which}); the column compares its result."
        )
    return table


@dataclass
class Runs:
    """The runs of one comparison in order, with their metrics; a progress line each."""

    problem: Any
    runs_dir: Path
    total: int
    problem_tag: str  # recorded in each saved run (``track`` replays it on that problem)
    label: str  # the problem as messages name it (``problem_label``)
    start: float = field(default_factory=time.perf_counter)
    trajs: dict[str, Any] = field(default_factory=dict)
    metrics: dict[str, Any] = field(default_factory=dict)
    online: dict[float, Any] = field(default_factory=dict)
    offline: dict[float, Any] = field(default_factory=dict)
    mpc: dict[float, Any] = field(default_factory=dict)
    online_m: dict[float, Any] = field(default_factory=dict)
    offline_m: dict[float, Any] = field(default_factory=dict)
    mpc_m: dict[float, Any] = field(default_factory=dict)
    count: int = 0
    saved: list[Path] = field(default_factory=list)  # the trajectory files of these runs

    def add(self, label: str, solve: Callable[[], Any]) -> tuple[Any, Any]:
        """Run ``solve()``, evaluate and save its trajectory, report it; (trajectory, metrics)."""
        from ocp_slosh.metrics import evaluate

        watch = Stopwatch()
        traj = solve()
        self.count += 1
        m = evaluate(traj, self.problem)
        self.trajs[label], self.metrics[label] = traj, m
        traj.info["problem"] = self.problem_tag
        self.saved.append(self.runs_dir / f"{safe_name(label.replace('ζ=', 'zeta'))}.npz")
        traj.save(self.saved[-1])
        info = traj.info
        detail = f"status {info.get('status', '?')}"
        if "iterations" in info:
            detail += f", {iterations_text(info)}"
        note = watch.compile_note()
        progress(
            f"[{self.count}/{self.total}] {label}: {detail}, mean m/m_max "
            f"{m.mean_manipulability:.3f}, max slosh {m.max_slosh_deg:.2f} deg, "
            f"{watch.elapsed():.2f} s ({note + '; ' if note else ''}"
            f"elapsed {time.perf_counter() - self.start:.1f} s)"
        )
        return traj, m


DEFAULT_METHODS = ("greedy", "offline")  # compare's methods without --methods


def compare_methods(args: argparse.Namespace) -> list[str]:
    """The methods of ``--methods`` (default greedy and offline) without offline under
    ``--online-only``."""
    given = getattr(args, "methods", None)
    if given and args.online_only and "offline" in given:
        # it dropped the offline plan that --methods asked for without a word
        raise ValueError(
            f"--online-only skips the offline plan, which --methods {','.join(given)} asks "
            "for: drop one of the two"
        )
    methods = list(given or DEFAULT_METHODS)
    return [m for m in methods if not (m == "offline" and args.online_only)]


def _given(args: argparse.Namespace, names: tuple[str, ...]) -> list[str]:
    """The options among ``names`` given on the command line, as typed (``--horizon 50``)."""
    given = []
    for name in names:
        value = getattr(args, name, None)
        if value is None or value is False:
            continue
        flag = "--" + name.replace("_", "-")
        given.append(flag if value is True else f"{flag} {value}")
    return given


def check_options_used(args: argparse.Namespace, methods: list[str]) -> None:
    """An option of a method that the comparison does not run would be ignored without a word
    (``--horizon 50`` without ``mpc`` in ``--methods``, ``--slosh-model`` with
    ``--online-only``): a ValueError naming the option and the methods that do run."""
    which = f"--methods {','.join(methods)}" + (" after --online-only" if args.online_only else "")
    mpc_given = _given(args, MPC_NAMED)
    if mpc_given and "mpc" not in methods:
        raise ValueError(
            f"{mpc_given[0]} is an option of the MPC, which {which} does not run "
            "(add mpc to --methods)"
        )
    rollout = {"solver": "the greedy step and the MPC", "gradient": "the greedy step"}
    for name, users in rollout.items():
        ignored = rollout_options_given(args, (name,))
        runs_it = "greedy" in methods or (name == "solver" and "mpc" in methods)
        if ignored and not runs_it:
            raise ValueError(f"{ignored[0]} is an option of {users}, which {which} does not run")
    offline_given = _given(args, ("slosh_model",))
    if getattr(args, "backend", "auto") != "auto":
        offline_given.append(f"--backend {args.backend}")
    if offline_given and "offline" not in methods:
        raise ValueError(
            f"{offline_given[0]} is an option of the offline plan, which {which} does not run"
        )


def check_before_running(args: argparse.Namespace, problem: Any) -> None:
    """The bad inputs a comparison of ``problem`` would meet only after some of its runs,
    found before the first: the MPC's options (``MPC.check``, with ``--methods mpc``), and the
    offline set's own checks (``--tilt dynamic`` is an online law)."""
    methods = compare_methods(args)
    check_options_used(args, methods)
    if "greedy" in methods:
        check_greedy_problem(problem, "compare it with --methods offline or --methods mpc,offline")
    if "mpc" in methods:  # the MPC's own checks (window, mode, init, ...) without its build
        check_mpc(problem, args.zetas[0], args)
    if "offline" in methods:
        check_offline_set(args, problem, args.zetas[0])


def _run_all(args: argparse.Namespace, problem: Any, runs_dir: Path) -> Runs:
    """Per zeta the ``--methods`` (greedy online, MPC, offline warm-started from the greedy
    run when there is one), then greedy without tilting at the largest zeta (with greedy,
    unless --tilt none)."""
    zetas, methods = args.zetas, compare_methods(args)
    no_tilt = args.tilt != "none" and "greedy" in methods
    total = len(zetas) * len(methods) + (1 if no_tilt else 0)
    runs = Runs(problem, runs_dir, total, problem_tag(problem, args), problem_label(problem, args))
    on_opts, off_opts = online_options(args), offline_options(args)
    progress(
        f"compare: problem {runs.label}, zetas {', '.join(f'{z:g}' for z in zetas)}, {total} runs"
    )
    for z in zetas:
        if "greedy" in methods:
            online = partial(run_online, problem, z, **on_opts)
            runs.online[z], runs.online_m[z] = runs.add(_label("online", z), online)
        if "mpc" in methods:
            mpc = partial(run_mpc, problem, z, **mpc_options(args))
            runs.mpc[z], runs.mpc_m[z] = runs.add(_label("mpc", z), mpc)
        if "offline" in methods:
            warm = {"warm_start": runs.online[z]} if z in runs.online else {}
            offline = partial(run_offline, problem, z, **warm, **off_opts)
            runs.offline[z], runs.offline_m[z] = runs.add(_label("offline", z), offline)
    if no_tilt:
        zmax = zetas[-1]
        upright = partial(run_online, problem, zmax, **{**on_opts, "tilt": False})
        runs.add(_label("online", zmax, " no tilt"), upright)
    return runs


def _figures(runs: Runs, problem: Any, out: Path) -> dict[str, Path]:
    """paths.png and manipulability.png (the runs with tilting) and tilt_slosh.png (all)."""
    from ocp_slosh import plotting

    tilted = {lab: t for lab, t in runs.trajs.items() if not lab.endswith("no tilt")}
    return {
        "paths": plotting.plot_paths(tilted, problem, out / "paths.png"),
        "manipulability": plotting.plot_manipulability(tilted, problem, out / "manipulability.png"),
        "tilt_slosh": plotting.plot_tilt_and_slosh(
            runs.trajs,
            problem,
            out / "tilt_slosh.png",
            title=f"Tilt and slosh, problem {runs.label}: with tilting (solid "
            "online, dashed offline) and without (dotted)",
        ),
    }


COMPUTE_TEXT = (
    "Online: wall time of one receding step (one fused CasADi call: kinematics, corridor, "
    "tilt target and QP) per ζ, the paper's Table 1. Offline: solve of the whole-horizon "
    "NLP, warm-started from the online run (the default backend's condensed interior point "
    "up to 300 steps with inequality rows, Ipopt beyond them and at ζ = 0; `compute.solver` "
    "in metrics.json names it)."
)
GAP_TEXT = (
    "Offline minus online for every metric of `evaluate` (objective and "
    "manipulability: higher is better; errors, slosh, violations: lower is better)."
)
MPC_COMPUTE_TEXT = (
    " MPC: wall time of one MPC step (its QPs over the window), and its pre-motion reset "
    "(the plan of its `init`)."
)
MPC_GAP_TEXT = (
    "MPC (receding-horizon NMPC, experimental) minus the online greedy QP for every metric of "
    "`evaluate`; the MPC's compute time per step and its pre-motion reset are in the compute "
    "table."
)
CAPTIONS = {
    "paths": "Container paths (3D and top view)",
    "manipulability": "Normalized manipulability over time",
    "tilt_slosh": "Container tilt and liquid surface angle, with and without tilting",
}


def _report_head(args: argparse.Namespace, problem: Any, elapsed: float) -> list[str]:
    """Title, problem description and the command with the versions used."""
    import casadi as ca

    import ocp_slosh as osl

    if getattr(args, "argv", None) is not None:  # the command line as it was given
        cmd = shlex.join(["ocp-slosh", *args.argv])
    else:  # called without the command line: the options that define the comparison
        zetas = ",".join(number_tag(z) for z in args.zetas)
        cmd = f"ocp-slosh compare --problem {args.problem} --zetas {zetas}"
        if getattr(args, "steps", None) is not None:
            cmd += f" --steps {args.steps}"
        methods = compare_methods(args)
        if methods != ["greedy", "offline"]:
            cmd += f" --methods {','.join(methods)}"
    return [
        f"# Online vs offline, problem {problem_label(problem, args)}",
        "",
        one_line(problem.description) or f"Problem {problem.name}.",
        "",
        f"Command: `{cmd}` (ocp-slosh {osl.__version__}, CasADi {ca.__version__}, QP solver "
        f"{args.solver}, tilt {args.tilt}; {elapsed:.1f} s).",
        "",
    ]


def report_text(
    args: argparse.Namespace,
    problem: Any,
    trajs: dict[str, Any],
    tables: dict[str, str],
    figures: dict[str, Path],
    elapsed: float,
) -> str:
    """report.md: compute time, online/offline gap, all metrics, run statuses, figures."""
    lines = _report_head(args, problem, elapsed)
    text = COMPUTE_TEXT + (MPC_COMPUTE_TEXT if "mpc step" in tables["compute"] else "")
    lines += ["## Compute time", "", text, "", tables["compute"], ""]
    if tables["gaps"]:
        lines += ["## Online/offline gap", "", GAP_TEXT, "", tables["gaps"], ""]
    if tables.get("mpc_gaps"):
        lines += ["## MPC/online gap", "", MPC_GAP_TEXT, "", tables["mpc_gaps"], ""]
    lines += ["## All metrics", "", tables["all"], "", "## Runs", ""]
    for label, traj in trajs.items():
        info = traj.info
        msg = one_line(info["message"]) if info.get("message") else ""
        lines.append(f"- {label}: status `{info.get('status', '?')}`" + (f", {msg}" if msg else ""))
    lines += ["", "## Figures", ""]
    for key, path in figures.items():
        lines += [f"![{CAPTIONS[key]}]({Path(path).name})", ""]
    return "\n".join(lines)


def _print_tables(runs: Runs, tables: dict[str, str], written: list[Any]) -> None:
    """The compute table and the gap on stdout, then the files written."""
    names = {
        "online": "online receding QP",
        "mpc": "receding-horizon NMPC",
        "offline": "offline horizon NLP",
    }  # the header said "vs offline" also with --online-only
    ran = [name for key, name in names.items() if getattr(runs, key)]
    print(
        f"Problem {runs.label}: {' vs '.join(ran)} "
        f"({runs.total} runs in {time.perf_counter() - runs.start:.1f} s)\n"
    )
    print("Per-step compute time (online) and offline solve:\n")
    print(tables["compute"])
    if tables["gaps"]:
        print("\nOnline/offline gap (offline minus online):\n")
        print(tables["gaps"])
    if tables.get("mpc_gaps"):
        print("\nMPC/online gap (MPC minus online):\n")
        print(tables["mpc_gaps"])
    print("\nwrote " + ", ".join(str(p) for p in written))


def cmd_compare(args: argparse.Namespace) -> int:
    """One comparison of ``--problem`` over ``--zetas`` into ``--out``."""
    out, problem = start_run(args)
    check_before_running(args, problem)
    runs_dir = prepare_out(out / "runs")
    runs = _run_all(args, problem, runs_dir)
    figures = _figures(runs, problem, out)
    unconverged = {
        z: str(t.info.get("status")) for z, t in runs.offline.items() if offline_failed(t)
    }
    both = runs.online and runs.offline
    gaps = gap_table(args.zetas, runs.online_m, runs.offline_m, unconverged) if both else ""
    mpc_gaps = ""
    if runs.online and runs.mpc:
        mpc_gaps = gap_table(args.zetas, runs.online_m, runs.mpc_m, head="mpc − online")
    tables = {
        "compute": compute_table(args.zetas, runs.online, runs.offline, runs.mpc),
        "gaps": gaps,
        "mpc_gaps": mpc_gaps,
        "all": metrics_table(runs.metrics),
    }
    elapsed = time.perf_counter() - runs.start
    report = write_markdown(
        out / "report.md", report_text(args, problem, runs.trajs, tables, figures, elapsed)
    )
    info = {
        lab: {"metrics": m.as_dict(), "info": scalar_info(runs.trajs[lab].info)}
        for lab, m in runs.metrics.items()
    }
    metrics = write_json(out / "metrics.json", info)
    _print_tables(runs, tables, [report, metrics, *figures.values(), f"{runs_dir}/*.npz"])
    earlier = sorted(set(runs_dir.glob("*.npz")) - set(runs.saved))
    if earlier:  # they read as this comparison's runs
        names = ", ".join(p.name for p in earlier[:4]) + (", ..." if len(earlier) > 4 else "")
        print(f"note: {runs_dir} also holds {len(earlier)} runs of an earlier comparison: {names}")
    return 0


def cmd_compare_problems(args: argparse.Namespace) -> int:
    """``--problem A,B``: one comparison per problem, each in its own sub-folder of --out."""
    names = comma_items(args.problem, "problems (--problem)")
    if len(names) <= 1:
        return cmd_compare(args)
    subs = [argparse.Namespace(**{**vars(args), "problem": name}) for name in names]
    problems = [problem_from_args(sub) for sub in subs]
    # each in the sub-folder of its file tag (A, B, A-slow_a for a copy of A in slow_a.toml)
    folders = [problem_tag(problem, sub) for problem, sub in zip(problems, subs, strict=True)]
    twice = next((n for n, f in zip(names, folders, strict=True) if folders.count(f) > 1), None)
    if twice is not None:
        raise ValueError(
            f"--problem {args.problem} names {twice} twice, or two problems of one name (one "
            "comparison per problem, each in its own sub-folder of --out)"
        )
    for sub, folder in zip(subs, folders, strict=True):
        sub.out = str(Path(args.out) / folder)
    for sub, problem in zip(subs, problems, strict=True):  # all checked before the first runs
        check_before_running(sub, problem)
    status = 0
    for sub in subs:
        status = max(status, cmd_compare(sub))
    return status
