"""Command line of ocp-slosh: ``ocp-slosh problems | receding | plan | compare | bench``.

Run ``ocp-slosh COMMAND --help`` for the options of each command. :func:`main` returns the
exit code (0 success, 1 bad input, a failed run or any other error, 2 bad usage, 130
interrupted); every error is reported on stderr as one line, never a traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import re
import sys
import textwrap
import time
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from .jsonutil import to_json_data
from .quiet import quiet_stdout

PROG = "ocp-slosh"
TILT_CHOICES = ("quasi-static", "none", "dynamic")
DEFAULT_ZETAS = "0,0.1,0.3,0.5"


class UsageError(Exception):
    """Bad command-line usage (exit code 2)."""


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line, raised instead of printed with usage."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(f"{self.prog}: error: {message} (see --help)")


# ---------------------------------------------------------------------------- helpers
def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def _progress(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def zeta_value(text: str) -> float:
    """argparse type: a corridor width zeta >= 0 [m]."""
    try:
        z = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"zeta must be a number >= 0 [m], got {text!r}") from None
    if not math.isfinite(z) or z < 0:
        raise argparse.ArgumentTypeError(f"zeta must be a finite number >= 0 [m], got {text!r}")
    return z


def zeta_list(text: str) -> list[float]:
    """argparse type: comma-separated zetas, e.g. ``0,0.1,0.3,0.5`` (sorted, unique)."""
    items = [s.strip() for s in text.split(",") if s.strip()]
    if not items:
        raise argparse.ArgumentTypeError(f"expected comma-separated zetas [m], got {text!r}")
    return sorted({zeta_value(s) for s in items})


def positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not math.isfinite(v) or v <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return v


def positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return v


def qp_plugins() -> list[str]:
    """The CasADi conic plugins the receding QP supports that are installed."""
    import casadi as ca

    from ocp_slosh.solvers import QP_PLUGINS

    return [p for p in QP_PLUGINS if ca.has_conic(p)]


def _check_solver(name: str) -> str:
    plugins = qp_plugins()
    if name not in plugins:
        raise ValueError(f"unknown QP solver {name!r}; expected one of {plugins}")
    return name


def prepare_out(path: str | Path) -> Path:
    """Create the output folder and check that it is writable (OSError with a clear text)."""
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".ocp-slosh-write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as err:
        reason = err.strerror or type(err).__name__
        raise OSError(f"cannot write to --out {str(out)!r}: {reason}") from None
    return out


def _safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", str(text)).strip("-") or "problem"


def _scalar_info(info: dict[str, Any]) -> dict[str, Any]:
    """The scalar entries of a trajectory's info (no per-step arrays)."""
    return {
        k: v
        for k, v in info.items()
        if isinstance(v, (bool, int, float, str, np.generic)) or v is None
    }


@contextlib.contextmanager
def _reported_warnings() -> Iterator[None]:
    """Turn Python warnings raised inside the block into one stderr line each."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        yield
    for w in caught:
        _progress(f"warning: {_one_line(w.message)}")


def load_problem(spec: str) -> Any:
    from ocp_slosh import problems

    return problems.load(spec)


def _tilt_arg(tilt: str) -> bool | str:
    return {"quasi-static": True, "none": False}.get(tilt, tilt)


def online_options(args: argparse.Namespace) -> dict[str, Any]:
    """Keyword options of ``run_receding`` from the parsed arguments."""
    opts: dict[str, Any] = {
        "solver": args.solver,
        "gradient": args.gradient,
        "manipulability": not args.no_manipulability,
        "tilt": _tilt_arg(args.tilt),
    }
    if args.free_yaw is not None:
        opts["free_yaw"] = args.free_yaw
    return opts


def offline_options(args: argparse.Namespace) -> dict[str, Any]:
    """Keyword options of ``plan_offline``: only those that differ from its defaults."""
    opts: dict[str, Any] = {}
    if args.tilt != "quasi-static":
        opts["tilt"] = _tilt_arg(args.tilt)
    if args.no_manipulability:
        opts["manipulability"] = False
    if args.free_yaw is not None:
        opts["free_yaw"] = args.free_yaw
    if getattr(args, "slosh_model", False):
        opts["slosh_model"] = True
    return opts


def run_online(problem: Any, zeta: float, **opts: Any) -> Any:
    """``run_receding`` with the solver banners silenced and warnings reported on stderr."""
    import ocp_slosh as osl

    with _reported_warnings(), quiet_stdout():
        return osl.run_receding(problem, zeta, **opts)


def run_offline(problem: Any, zeta: float, warm_start: Any = None, **opts: Any) -> Any:
    """``plan_offline`` with the solver output silenced and warnings reported on stderr.

    A failed plan is returned (``on_failure="return"``), so that its status is reported with
    the rest instead of aborting the command.
    """
    import ocp_slosh as osl

    with _reported_warnings(), quiet_stdout():
        return osl.plan_offline(problem, zeta, warm_start=warm_start, on_failure="return", **opts)


def offline_failed(traj: Any) -> bool:
    """True when the offline plan's status is not success (the solver did not converge or the
    plan does not meet the contract)."""
    return traj.info.get("success", True) is False


def _stem(kind: str, problem: Any, zeta: float, args: argparse.Namespace) -> str:
    tags = [kind, _safe(problem.name), f"zeta{zeta:g}"]
    if args.tilt != "quasi-static":
        tags.append(f"tilt-{args.tilt}")
    if args.no_manipulability:
        tags.append("nomanip")
    if args.free_yaw:
        tags.append("freeyaw")
    if getattr(args, "slosh_model", False):
        tags.append("slosh")
    return "_".join(tags)


def write_run(
    traj: Any,
    problem: Any,
    out: Path,
    stem: str,
    command: str,
    args: argparse.Namespace,
    extra: dict[str, Any] | None = None,
) -> dict[str, Path]:
    """Write ``stem``.npz, .csv, .json (metrics), .png (summary figure) and, with ``--gif``,
    .gif (animation) into ``out``."""
    from ocp_slosh import plotting
    from ocp_slosh.metrics import evaluate

    metrics = evaluate(traj, problem)
    files = {
        "npz": out / f"{stem}.npz",
        "csv": out / f"{stem}.csv",
        "json": out / f"{stem}.json",
        "png": out / f"{stem}.png",
    }
    if getattr(args, "gif", False):
        files["gif"] = out / f"{stem}.gif"
    traj.save(files["npz"])
    traj.to_csv(files["csv"], rate=getattr(args, "csv_rate", None))
    record = {
        "command": command,
        "problem": problem.name,
        "problem_source": args.problem,
        "zeta": float(traj.info.get("zeta", args.zeta)),
        "options": {k: v for k, v in vars(args).items() if k not in ("func", "command")},
        "status": traj.info.get("status"),
        "message": traj.info.get("message"),
        "info": _scalar_info(traj.info),
        "metrics": metrics.as_dict(),
        "files": {k: p.name for k, p in files.items()},
        **(extra or {}),
    }
    files["json"].write_text(json.dumps(to_json_data(record), indent=2) + "\n")
    plotting.plot_summary(traj, problem, files["png"], metrics=metrics)
    if "gif" in files:
        from ocp_slosh.animation import animate

        animate(traj, problem, files["gif"])
    return {"metrics": metrics, **files}


def _print_run_summary(
    kind: str, problem: Any, traj: Any, metrics: Any, elapsed: float, files: dict[str, Path]
) -> None:
    info = traj.info
    head = (
        f"{kind}: problem {problem.name}, zeta {float(info.get('zeta', 0.0)):g} m, "
        f"tilt {info.get('tilt', '?')}"
    )
    if "solver" in info:
        head += f", solver {info['solver']}"
    print(f"{head}, {problem.N} steps, {elapsed:.2f} s")
    status = f"  status: {info.get('status', '?')}"
    message = info.get("status_message") or info.get("message")
    if message:
        status += f" ({_one_line(message)})"
    if "iterations" in info:
        status += f", {info['iterations']} iterations"
    if "solve_time" in info:
        status += f", solve time {float(info['solve_time']):.2f} s"
    print(status)
    c = metrics.compute
    if "step_time_mean_ms" in c:
        print(
            f"  step time: mean {c['step_time_mean_ms']:.3f} ms, max {c['step_time_max_ms']:.3f} ms"
        )
    print(
        f"  mean m/m_max {metrics.mean_manipulability:.3f} (min "
        f"{metrics.min_manipulability:.3f}), arrival error {metrics.arrival_error_mm:.2f} mm, "
        f"path deviation {metrics.path_deviation_mm:.1f} mm"
    )
    print(
        f"  max slosh {metrics.max_slosh_deg:.2f} deg (residual "
        f"{metrics.residual_slosh_deg:.2f} deg), max tilt {metrics.max_tilt_deg:.2f} deg, "
        + _worst(metrics)
    )
    names = ", ".join(str(files[k]) for k in ("npz", "csv", "json", "png", "gif") if k in files)
    print(f"  wrote {names}")


def _worst(metrics: Any) -> str:
    """The worst family of the shared constraint set, in its unit."""
    from ocp_slosh.contract import UNITS

    family, value = metrics.worst_family, metrics.worst_violation
    if not family or not value > 0:
        return "no constraint violated"
    return f"worst violation {family} {value:.2e} {UNITS.get(family, '')}".rstrip()


# ---------------------------------------------------------------------------- commands
def cmd_problems(args: argparse.Namespace) -> int:
    from ocp_slosh import problems

    for name in problems.available():
        p = problems.load(name)
        text = _one_line(p.description) or "(no description)"
        print(
            textwrap.fill(
                text, width=100, initial_indent=f"{name}  ", subsequent_indent=" " * (len(name) + 2)
            )
        )
        if args.verbose:
            indent = " " * (len(name) + 2)
            disp = np.round(p.displacement, 4).tolist()
            print(
                f"{indent}robot {p.robot.name}, displacement {disp} m"
                f", t_f {p.t_f:g} s, dt {p.dt:g} s ({p.N} steps), container "
                f"R {p.container.radius:g} m h {p.container.fill_height:g} m "
                f"({p.container.natural_frequency_hz:.2f} Hz)"
            )
    return 0


def cmd_receding(args: argparse.Namespace) -> int:
    _check_solver(args.solver)
    out = prepare_out(args.out)
    problem = load_problem(args.problem)
    tic = time.perf_counter()
    traj = run_online(problem, args.zeta, **online_options(args))
    elapsed = time.perf_counter() - tic
    files = write_run(
        traj, problem, out, _stem("receding", problem, args.zeta, args), "receding", args
    )
    _print_run_summary("receding", problem, traj, files["metrics"], elapsed, files)
    return 0


def _warm_start(args: argparse.Namespace, problem: Any) -> Any:
    from ocp_slosh.trajectory import Trajectory

    if args.warm_start == "none":
        return None
    if args.warm_start == "online":
        tic = time.perf_counter()
        online = run_online(problem, args.zeta, **online_options(args))
        _progress(
            f"warm start: online receding QP, {time.perf_counter() - tic:.2f} s, "
            f"status {online.info.get('status')}"
        )
        return online
    traj = Trajectory.load(args.warm_start)
    try:
        traj.check_matches(problem)
    except ValueError as err:
        raise ValueError(f"--warm-start {args.warm_start!r}: {err}") from None
    return traj


def cmd_plan(args: argparse.Namespace) -> int:
    _check_solver(args.solver)
    out = prepare_out(args.out)
    problem = load_problem(args.problem)
    warm = _warm_start(args, problem)
    tic = time.perf_counter()
    traj = run_offline(problem, args.zeta, warm_start=warm, **offline_options(args))
    elapsed = time.perf_counter() - tic
    files = write_run(traj, problem, out, _stem("plan", problem, args.zeta, args), "plan", args)
    _print_run_summary("plan (offline NLP)", problem, traj, files["metrics"], elapsed, files)
    if offline_failed(traj):
        print(
            f"{PROG} plan: error: the offline plan did not succeed (status "
            f"{traj.info.get('status')!r}); its result was written",
            file=sys.stderr,
        )
        return 1
    return 0


def _label(kind: str, zeta: float, suffix: str = "") -> str:
    return f"{kind} ζ={zeta:g}{suffix}"


def compute_table(
    zetas: list[float], online: dict[float, Any], offline: dict[float, Any], problem: Any
) -> str:
    """Markdown: per-step compute time of the online QP per zeta (the paper's Table 1) and
    the offline solve."""
    head = "| ζ [m] | online step mean [ms] | online step max [ms] | online steps |"
    sep = "|---|---|---|---|"
    if offline:
        head += " offline solve [s] | offline iterations | offline status |"
        sep += "---|---|---|"
    lines = [head, sep]
    for z in zetas:
        st = 1e3 * np.asarray(online[z].info.get("step_times", [np.nan]), dtype=float)
        row = f"| {z:g} | {st.mean():.3f} | {st.max():.3f} | {st.size} |"
        if offline:
            info = offline[z].info if z in offline else {}
            row += (
                f" {float(info.get('solve_time', np.nan)):.2f} | {info.get('iterations', '-')}"
                f" | {info.get('status', '-')} |"
            )
        lines.append(row)
    return "\n".join(lines)


def gap_table(
    zetas: list[float],
    online: dict[float, Any],
    offline: dict[float, Any],
    unconverged: dict[float, str] | None = None,
) -> str:
    """Markdown: offline minus online for every scalar metric, one column per zeta.

    ``unconverged`` maps the zetas whose offline plan did not succeed to its status: their
    columns are marked with a dagger and a note follows the table.
    """
    from ocp_slosh.metrics import Metrics

    unconverged = unconverged or {}
    zs = [z for z in zetas if z in offline]
    heads = [f"ζ={z:g}" + (" †" if z in unconverged else "") for z in zs]
    lines = ["| offline − online | " + " | ".join(heads) + " |", "|---" * (len(zs) + 1) + "|"]
    for attr, label, fmt in Metrics.FIELDS:
        signed = fmt.replace("{:", "{:+")
        cells = [signed.format(getattr(offline[z], attr) - getattr(online[z], attr)) for z in zs]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    if unconverged:
        which = ", ".join(f"ζ={z:g}: {status}" for z, status in unconverged.items())
        lines += [
            "",
            f"† the offline plan did not succeed ({which}); the column compares its result.",
        ]
    return "\n".join(lines)


def cmd_compare_problems(args: argparse.Namespace) -> int:
    """``--problem A,B``: one comparison per problem, each in its own sub-folder of --out."""
    names = [n.strip() for n in str(args.problem).split(",") if n.strip()]
    if len(names) <= 1:
        return cmd_compare(args)
    status = 0
    for name in names:
        sub = argparse.Namespace(
            **{**vars(args), "problem": name, "out": str(Path(args.out) / _safe(name))}
        )
        status = max(status, cmd_compare(sub))
    return status


def cmd_compare(args: argparse.Namespace) -> int:
    import ocp_slosh as osl
    from ocp_slosh import plotting
    from ocp_slosh.metrics import evaluate, metrics_table

    _check_solver(args.solver)
    out = prepare_out(args.out)
    runs_dir = prepare_out(out / "runs")
    problem = load_problem(args.problem)
    zetas = args.zetas
    do_offline = not args.online_only
    no_tilt = args.tilt != "none"
    total = len(zetas) * (2 if do_offline else 1) + (1 if no_tilt else 0)
    start = time.perf_counter()
    trajs: dict[str, Any] = {}
    metrics: dict[str, Any] = {}
    online: dict[float, Any] = {}
    offline: dict[float, Any] = {}
    online_m: dict[float, Any] = {}
    offline_m: dict[float, Any] = {}
    count = 0

    def record(label: str, traj: Any, tic: float) -> Any:
        nonlocal count
        count += 1
        m = evaluate(traj, problem)
        trajs[label], metrics[label] = traj, m
        traj.save(runs_dir / f"{_safe(label.replace('ζ=', 'zeta'))}.npz")
        info = traj.info
        detail = f"status {info.get('status', '?')}"
        if "iterations" in info:
            detail += f", {info['iterations']} iterations"
        _progress(
            f"[{count}/{total}] {label}: {detail}, mean m/m_max "
            f"{m.mean_manipulability:.3f}, max slosh {m.max_slosh_deg:.2f} deg, "
            f"{time.perf_counter() - tic:.2f} s (elapsed {time.perf_counter() - start:.1f} s)"
        )
        return m

    _progress(
        f"compare: problem {problem.name}, zetas {', '.join(f'{z:g}' for z in zetas)}, {total} runs"
    )
    for z in zetas:
        tic = time.perf_counter()
        online[z] = run_online(problem, z, **online_options(args))
        online_m[z] = record(_label("online", z), online[z], tic)
        if do_offline:
            tic = time.perf_counter()
            offline[z] = run_offline(problem, z, warm_start=online[z], **offline_options(args))
            offline_m[z] = record(_label("offline", z), offline[z], tic)
    if no_tilt:
        zmax = zetas[-1]
        tic = time.perf_counter()
        opts = {**online_options(args), "tilt": False}
        record(_label("online", zmax, " no tilt"), run_online(problem, zmax, **opts), tic)

    main_labels = [lab for lab in trajs if not lab.endswith("no tilt")]
    main_trajs = {lab: trajs[lab] for lab in main_labels}
    figures = {
        "paths": plotting.plot_paths(main_trajs, problem, out / "paths.png"),
        "manipulability": plotting.plot_manipulability(
            main_trajs, problem, out / "manipulability.png"
        ),
        "tilt_slosh": plotting.plot_tilt_and_slosh(
            trajs,
            problem,
            out / "tilt_slosh.png",
            title=f"Tilt and slosh, problem {problem.name}: with tilting (solid online, dashed "
            "offline) and without (dotted)",
        ),
    }

    table1 = compute_table(zetas, online, offline, problem)
    unconverged = {z: str(t.info.get("status")) for z, t in offline.items() if offline_failed(t)}
    gaps = gap_table(zetas, online_m, offline_m, unconverged) if offline else ""
    report = _report(
        args,
        problem,
        zetas,
        table1,
        gaps,
        metrics_table(metrics),
        trajs,
        figures,
        osl.__version__,
        time.perf_counter() - start,
    )
    (out / "report.md").write_text(report)
    (out / "metrics.json").write_text(
        json.dumps(
            to_json_data(
                {
                    lab: {"metrics": m.as_dict(), "info": _scalar_info(trajs[lab].info)}
                    for lab, m in metrics.items()
                }
            ),
            indent=2,
        )
        + "\n"
    )

    print(
        f"Problem {problem.name}: online receding QP vs offline horizon NLP "
        f"({total} runs in {time.perf_counter() - start:.1f} s)\n"
    )
    print("Per-step compute time (online) and offline solve:\n")
    print(table1)
    if gaps:
        print("\nOnline/offline gap (offline minus online):\n")
        print(gaps)
    print(
        f"\nwrote {out / 'report.md'}, {out / 'metrics.json'}, "
        + ", ".join(str(p) for p in figures.values())
        + f", {runs_dir}/*.npz"
    )
    return 0


def _report(
    args: argparse.Namespace,
    problem: Any,
    zetas: list[float],
    table1: str,
    gaps: str,
    table_all: str,
    trajs: dict[str, Any],
    figures: dict[str, Path],
    version: str,
    elapsed: float,
) -> str:
    import casadi as ca

    cmd = f"ocp-slosh compare --problem {args.problem} --zetas {','.join(f'{z:g}' for z in zetas)}"
    lines = [
        f"# Online vs offline, problem {problem.name}",
        "",
        _one_line(problem.description) or f"Problem {problem.name}.",
        "",
        f"Command: `{cmd}` (ocp-slosh {version}, CasADi {ca.__version__}, QP solver "
        f"{args.solver}, tilt {args.tilt}; {elapsed:.1f} s).",
        "",
        "## Compute time",
        "",
        "Online: wall time of one receding step (one fused CasADi call: kinematics, corridor, "
        "tilt target and QP) per ζ, the paper's Table 1. Offline: Ipopt solve of the whole "
        "horizon, warm-started from the online run.",
        "",
        table1,
        "",
    ]
    if gaps:
        lines += [
            "## Online/offline gap",
            "",
            "Offline minus online for every metric of `evaluate` (objective and "
            "manipulability: higher is better; errors, slosh, violations: lower is better).",
            "",
            gaps,
            "",
        ]
    lines += ["## All metrics", "", table_all, "", "## Runs", ""]
    for label, traj in trajs.items():
        info = traj.info
        msg = _one_line(info.get("message", "")) if info.get("message") else ""
        lines.append(f"- {label}: status `{info.get('status', '?')}`" + (f", {msg}" if msg else ""))
    lines += ["", "## Figures", ""]
    captions = {
        "paths": "Container paths (3D and top view)",
        "manipulability": "Normalized manipulability over time",
        "tilt_slosh": "Container tilt and liquid surface angle, with and without tilting",
    }
    for key, path in figures.items():
        lines += [f"![{captions[key]}]({Path(path).name})", ""]
    return "\n".join(lines)


def cmd_bench(args: argparse.Namespace) -> int:
    from ocp_slosh.solvers import RecedingQP

    _check_solver(args.solver)
    problem = load_problem(args.problem)
    print(
        f"bench: problem {problem.name}, QP solver {args.solver}, {args.repeat} rollouts of "
        f"{problem.N} steps per ζ\n"
    )
    print("| ζ [m] | build [s] | step median [ms] | step p99 [ms] | step max [ms] | steps |")
    print("|---|---|---|---|---|---|")
    warm: dict[float, Any] = {}
    for z in args.zetas:
        tic = time.perf_counter()
        with _reported_warnings(), quiet_stdout():
            ctl = RecedingQP(problem, z, solver=args.solver)
            build = time.perf_counter() - tic
            times = []
            for _ in range(args.repeat):
                traj = ctl.run()
                times.append(np.asarray(traj.info["step_times"], dtype=float))
        warm[z] = traj
        st = 1e3 * np.concatenate(times)
        print(
            f"| {z:g} | {build:.2f} | {np.median(st):.3f} | {np.percentile(st, 99):.3f} | "
            f"{st.max():.3f} | {st.size} |",
            flush=True,
        )
    if args.no_offline:
        return 0
    print("\n| ζ [m] | offline solve [s] | iterations | status |")
    print("|---|---|---|---|")
    for z in args.zetas:
        tic = time.perf_counter()
        traj = run_offline(problem, z, warm_start=warm[z])
        wall = time.perf_counter() - tic
        info = traj.info
        solve = float(info.get("solve_time", wall))
        print(
            f"| {z:g} | {solve:.2f} | {info.get('iterations', '-')} | {info.get('status', '-')} |",
            flush=True,
        )
    return 0


# ---------------------------------------------------------------------------- parser
def _add_problem(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--problem",
        default="A",
        metavar="A|B|FILE.toml",
        help="built-in problem name or a problem TOML file (default: A)",
    )


def _add_zetas(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--zetas",
        type=zeta_list,
        default=zeta_list(DEFAULT_ZETAS),
        metavar="Z,Z,..",
        help=f"comma-separated corridor widths [m] (default: {DEFAULT_ZETAS})",
    )


def _add_solver(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--solver",
        default="daqp",
        metavar="PLUGIN",
        help="CasADi QP plugin of the receding QP: daqp, qpoases, osqp, proxqp, "
        "qrqp (default: daqp)",
    )


def _add_run_options(p: argparse.ArgumentParser, offline: bool) -> None:
    p.add_argument(
        "--gradient",
        choices=("ad", "fd"),
        default="ad",
        help="manipulability gradient of the receding QP: exact (ad) or finite "
        "differences (fd, the paper's eq. 9) (default: ad)",
    )
    p.add_argument(
        "--tilt",
        choices=TILT_CHOICES,
        default="quasi-static",
        help="tilt law: quasi-static (eq. 1, the paper's), none (stay upright) or "
        "dynamic (track the predicted liquid surface; if available)",
    )
    p.add_argument(
        "--no-manipulability",
        action="store_true",
        help="drop the manipulability term (minimum-norm tracking, the reference)",
    )
    p.add_argument(
        "--free-yaw",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="leave the rotation about the container axis free (default: the problem's option)",
    )
    if offline:
        p.add_argument(
            "--slosh-model",
            action="store_true",
            help="offline NLP: include the liquid pendulum model (if available)",
        )


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog=PROG,
        description="Slosh-free liquid transport with a robot arm: online receding QP and "
        "offline horizon NLP on the same tilt and zeta-corridor constraints.",
        epilog="Main job: ocp-slosh compare --problem A --zetas 0,0.1,0.3,0.5 --out out/A",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    p = sub.add_parser(
        "problems",
        help="list the built-in problems",
        description="List the built-in problems with their descriptions.",
    )
    p.add_argument("-v", "--verbose", action="store_true", help="also show their parameters")
    p.set_defaults(func=cmd_problems)

    for name, offline in (("receding", False), ("plan", True)):
        if offline:
            desc = (
                "Plan the whole motion offline (one Ipopt NLP over the horizon, warm-started "
                "from the online run) and write the trajectory (.npz, .csv), its metrics "
                "(.json) and a summary figure (.png)."
            )
        else:
            desc = (
                "Roll out the online receding QP (one QP per control step) and write the "
                "trajectory (.npz, .csv), its metrics (.json) and a summary figure (.png)."
            )
        short = (
            "plan offline: one Ipopt NLP over the whole horizon"
            if offline
            else "roll out the online receding QP, one QP per control step"
        )
        p = sub.add_parser(name, help=short, description=desc)
        _add_problem(p)
        p.add_argument(
            "--zeta",
            type=zeta_value,
            default=0.3,
            metavar="Z",
            help="corridor width zeta >= 0 [m] (default: 0.3)",
        )
        _add_solver(p)
        _add_run_options(p, offline)
        if offline:
            p.add_argument(
                "--warm-start",
                default="online",
                metavar="online|none|FILE.npz",
                help="initial guess: the online run (default), none, or a saved trajectory",
            )
        p.add_argument(
            "--out", default="out", metavar="DIR", help="output folder (created; default: out)"
        )
        p.add_argument(
            "--gif",
            action="store_true",
            help="also write a GIF of the arm (stick figure) carrying the glass",
        )
        p.add_argument(
            "--csv-rate",
            type=positive_float,
            default=None,
            metavar="HZ",
            help="resample the CSV export at this rate [Hz] (default: the control grid)",
        )
        p.set_defaults(func=cmd_plan if offline else cmd_receding)

    p = sub.add_parser(
        "compare",
        help="online vs offline over several zetas: figures and a report",
        description="Run the online receding QP and the offline horizon NLP (warm-started "
        "from the online run) for each zeta, plus the online QP without tilting at "
        "the largest zeta; write paths.png, manipulability.png, tilt_slosh.png, "
        "report.md (compute time, all metrics, online/offline gap), metrics.json "
        "and runs/*.npz; print the tables. --problem A,B runs one comparison per "
        "problem, each in a sub-folder of --out.",
    )
    _add_problem(p)
    _add_zetas(p)
    _add_solver(p)
    _add_run_options(p, offline=True)
    p.add_argument("--online-only", action="store_true", help="skip the offline NLP")
    p.add_argument("--out", default="out", metavar="DIR", help="output folder (default: out)")
    p.set_defaults(func=cmd_compare_problems)

    p = sub.add_parser(
        "bench",
        help="quick timing of the online step and the offline solve",
        description="Quick timing: median, 99th percentile and max of the online step per "
        "zeta (several rollouts), and the offline solve time per zeta.",
    )
    _add_problem(p)
    _add_zetas(p)
    _add_solver(p)
    p.add_argument(
        "--repeat", type=positive_int, default=3, metavar="K", help="rollouts per zeta (default: 3)"
    )
    p.add_argument("--no-offline", action="store_true", help="skip the offline solve timing")
    p.set_defaults(func=cmd_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; return the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except UsageError as err:
        print(_one_line(err), file=sys.stderr)
        return 2
    except SystemExit as exc:  # --help, --version
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except NotImplementedError as err:
        print(f"{PROG} {args.command}: error: not available: {_one_line(err)}", file=sys.stderr)
    except (ValueError, OSError) as err:
        print(f"{PROG} {args.command}: error: {_one_line(err)}", file=sys.stderr)
    except KeyboardInterrupt:
        print(f"{PROG} {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as err:  # a solver failure, a CasADi error or a bug: one line
        text = _one_line(err)
        if type(err).__name__ == "SolverError":
            print(f"{PROG} {args.command}: error: {text}", file=sys.stderr)
        else:
            detail = f"{type(err).__name__}: {text}" if text else type(err).__name__
            print(f"{PROG}: error: {detail}", file=sys.stderr)
    return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
