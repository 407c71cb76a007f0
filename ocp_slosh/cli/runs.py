"""One run of the online receding QP or the offline horizon NLP: the problem, the options from
the parsed arguments, the run itself (solver output silenced), its files and its summary."""

from __future__ import annotations

import argparse
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ocp_slosh.quiet import quiet_stdout
from ocp_slosh.report import write_json
from ocp_slosh.trajectory import check_sample_rate

from .common import (
    ROLLOUT_DEFAULTS,
    Stopwatch,
    check_solver,
    number_tag,
    one_line,
    prepare_out,
    reported_warnings,
    safe_name,
    scalar_info,
)


def load_problem(spec: str) -> Any:
    """A built-in problem by name, or a problem TOML file."""
    from ocp_slosh import problems

    return problems.load(spec)


def tilt_arg(tilt: str) -> bool | str:
    return {"quasi-static": True, "none": False}.get(tilt, tilt)


def check_offline_set(args: argparse.Namespace, problem: Any, zeta: float) -> None:
    """The offline plan's checks, before any run (a warm start, a comparison's first
    problem), in the CLI's words (the library's name its keywords): ``--tilt dynamic`` is an
    online law, ``--backend stagewise`` plans with the manipulability term only; then the
    offline set's own checks of ``problem`` at ``zeta``."""
    from ocp_slosh.constraints import ConstraintSet  # loaded lazily, as the CLI does

    if args.tilt == "dynamic":
        raise NotImplementedError(
            "--tilt dynamic is an online law (receding, mpc); an offline plan models the "
            "liquid with --slosh-model instead"
        )
    if getattr(args, "backend", "auto") == "stagewise" and args.no_manipulability:
        raise ValueError(
            "--backend stagewise does not take --no-manipulability; use --backend horizon "
            "(or auto, which picks it)"
        )
    ConstraintSet.for_solver(problem, zeta, tilt_arg(args.tilt), offline=True)


def check_greedy_problem(problem: Any, instead: str) -> None:
    """NotImplementedError, in the CLI's words, for a problem that sets the joint-acceleration
    limit, which the greedy receding QP does not impose (``instead``: what to run)."""
    if problem.joint_acceleration_limit is not None:
        raise NotImplementedError(
            "the greedy receding QP does not impose options.joint_acceleration_limit, which "
            f"problem {problem.name} sets (constraint family 6): {instead}, which impose it"
        )


def online_options(args: argparse.Namespace) -> dict[str, Any]:
    """Keyword options of ``run_receding`` from the parsed arguments."""
    opts: dict[str, Any] = {
        "solver": args.solver,
        "gradient": args.gradient,
        "manipulability": not args.no_manipulability,
        "tilt": tilt_arg(args.tilt),
    }
    if args.free_yaw is not None:
        opts["free_yaw"] = args.free_yaw
    return {**opts, **closed_loop_options(args)}


def closed_loop_options(args: argparse.Namespace) -> dict[str, Any]:
    """``plant``, ``noise``, ``latency``, ``seed`` of :func:`ocp_slosh.simulate.simulate` that
    the arguments set to other than the defaults (the commands with a closed loop), and
    ``plant_options`` for ``--drive``."""
    opts: dict[str, Any] = {}
    for name in ("plant", "noise", "latency", "seed"):
        if getattr(args, name, None) not in (None, "ideal", 0, 0.0):
            opts[name] = getattr(args, name)
    if "seed" in opts and "noise" not in opts:
        raise ValueError(
            f"--seed {opts['seed']} seeds the measurement noise, but --noise is 0 (nothing to "
            "seed: give --noise RAD)"
        )
    drive = getattr(args, "drive", None)
    if drive is not None:
        if opts.get("plant") != "mujoco":
            raise ValueError(f"--drive {drive} needs --plant mujoco (the ideal plant has no drive)")
        opts["plant_options"] = {"reference": drive}
    return opts


#: the MPC's command-line options that mpc_options passes on as they are, when given
MPC_KEYWORDS = ("horizon", "fine", "block", "rho", "warmup", "mode", "iterations", "init")
MPC_KEYWORDS += ("terminal", "history")
#: ... and those that name its files when given (--reference becomes reference_options)
MPC_NAMED = (*MPC_KEYWORDS, "reference", "command_lag")


def mpc_options(args: argparse.Namespace) -> dict[str, Any]:
    """Keyword options of ``MPC``: the solver and those of --horizon, --fine, --block, --rho,
    --warmup, --mode, --iterations, --init, --terminal, --history, --reference and ``mpc
    --slosh-model`` given (the MPC's own defaults otherwise), ``command_lag`` (given, or what
    the loop is known to do: 0.5 for MuJoCo's ramped drive plus the --latency steps), and the
    closed loop of :func:`closed_loop_options`."""
    opts = {"solver": args.solver}
    for name in MPC_KEYWORDS:
        if getattr(args, name, None) is not None:
            opts[name] = getattr(args, name)
    reference = getattr(args, "reference", None)
    if reference is not None and opts.get("init") != "offline":
        raise ValueError(f"--reference {reference} needs --init offline (the offline plan)")
    if reference == "slosh-aware":
        opts["reference_options"] = {"slosh_model": True}
    if getattr(args, "mpc_slosh_model", False):  # ``mpc --slosh-model``
        opts["slosh_model"] = True
    loop = closed_loop_options(args)
    lag = getattr(args, "command_lag", None)
    if lag is None:  # what the loop is known to do: the ramped drive's half step (unless
        # --drive hold) and the measurement latency
        ramped = loop.get("plant_options", {}).get("reference", "ramp") == "ramp"
        lag = (0.5 if loop.get("plant") == "mujoco" and ramped else 0.0) + loop.get("latency", 0)
        from ocp_slosh.solvers.mpc import MAX_COMMAND_LAG  # noqa: PLC0415 - the MPC's module

        if lag > MAX_COMMAND_LAG:
            raise ValueError(
                f"--latency {loop.get('latency', 0)} makes the MPC's command lag {lag:g} control "
                f"steps (the latency plus the drive's), beyond the {MAX_COMMAND_LAG:g} it models"
            )
    if lag:
        opts["command_lag"] = float(lag)
    return {**opts, **loop}


#: the MPC's keyword options and the flags that set them, for its errors in the CLI's words
MPC_FLAGS = {name: f"--{name.replace('_', '-')}" for name in (*MPC_KEYWORDS, "command_lag")}
MPC_FLAGS["slosh_model"] = "--slosh-model"


def in_flag_words(message: str, flags: dict[str, str] = MPC_FLAGS) -> str:
    """An API error ``message`` in the command line's words: ``iterations=3`` reads
    ``--iterations 3``, ``mode='rti'`` ``--mode rti``, ``terminal=True`` ``--terminal``, and a
    message that opens with a keyword (``warmup must be ...``) opens with its flag."""
    for name, flag in flags.items():
        message = re.sub(
            rf"(?<![\w.-]){name}=(True|'([^']*)'|([^\s,:;)]+))",
            lambda m, flag=flag: flag if m[1] == "True" else f"{flag} {m[2] or m[3] or m[1]}",
            message,
        )
        message = re.sub(rf"^{name}(?= must| is | needs)", flag, message)
    return message


def check_mpc(problem: Any, zeta: float, args: argparse.Namespace) -> None:
    """The MPC's own checks of the options given (window, mode, init, ...; ``MPC.check``,
    without the build), its errors in flag words (:func:`in_flag_words`)."""
    from ocp_slosh.solvers.mpc import MPC  # noqa: PLC0415 - the solver, at run time
    from ocp_slosh.solvers.receding import split_run_options  # noqa: PLC0415

    own, _ = split_run_options(MPC, mpc_options(args), "run_mpc")
    try:
        MPC.check(problem, zeta, **own)
    except (ValueError, NotImplementedError) as err:
        raise type(err)(in_flag_words(str(err))) from None


def offline_options(args: argparse.Namespace) -> dict[str, Any]:
    """Keyword options of ``plan_offline``: only those that differ from its defaults."""
    opts: dict[str, Any] = {}
    if args.tilt != "quasi-static":
        opts["tilt"] = tilt_arg(args.tilt)
    if args.no_manipulability:
        opts["manipulability"] = False
    if args.free_yaw is not None:
        opts["free_yaw"] = args.free_yaw
    if getattr(args, "slosh_model", False):
        opts["slosh_model"] = True
    if getattr(args, "backend", "auto") != "auto":
        opts["backend"] = args.backend
    return opts


def run_online(problem: Any, zeta: float, **opts: Any) -> Any:
    """``run_receding`` with the solver banners silenced and warnings reported on stderr."""
    import ocp_slosh as osl

    with reported_warnings(), quiet_stdout():
        return osl.run_receding(problem, zeta, **opts)


def run_offline(problem: Any, zeta: float, warm_start: Any = None, **opts: Any) -> Any:
    """``plan_offline`` with the solver output silenced and warnings reported on stderr.

    A failed plan is returned (``on_failure="return"``), so that its status is reported with
    the rest instead of aborting the command.
    """
    import ocp_slosh as osl

    with reported_warnings(), quiet_stdout():
        return osl.plan_offline(problem, zeta, warm_start=warm_start, on_failure="return", **opts)


def run_mpc(problem: Any, zeta: float, **opts: Any) -> Any:
    """``run_mpc`` (MPC and closed-loop options) with the solver banners silenced and warnings
    reported on stderr."""
    import ocp_slosh as osl

    with reported_warnings(), quiet_stdout():
        return osl.run_mpc(problem, zeta, **opts)


def offline_failed(traj: Any) -> bool:
    """True when the offline plan's status is not success (the solver did not converge or the
    plan does not meet the contract)."""
    return traj.info.get("success", True) is False


def run_stem(kind: str, problem: Any, zeta: float, args: argparse.Namespace) -> str:
    """The file stem of one run: kind, problem, zeta and the options that differ from the
    defaults, e.g. ``plan_A_zeta0.1_nomanip``, ``plan_A_zeta0.3_N1000_amax10``."""
    tags = [kind, problem_tag(problem, args), f"zeta{number_tag(zeta)}"]
    if getattr(args, "steps", None) is not None:
        tags.append(f"N{args.steps}")
    if getattr(args, "joint_acceleration_limit", None) is not None:
        tags.append(f"amax{number_tag(args.joint_acceleration_limit)}")
    if kind == "mpc":  # the MPC options given, so that two configurations do not overwrite
        tags += mpc_tags(args)
    # the QP plugin and the gradient (of the greedy run that starts a plan), when not the
    # defaults; the plan's backend and warm start
    if getattr(args, "solver", ROLLOUT_DEFAULTS["solver"]) != ROLLOUT_DEFAULTS["solver"]:
        tags.append(safe_name(args.solver))
    if getattr(args, "gradient", ROLLOUT_DEFAULTS["gradient"]) != ROLLOUT_DEFAULTS["gradient"]:
        tags.append(f"gradient-{safe_name(args.gradient)}")
    if kind == "plan" and getattr(args, "backend", "auto") != "auto":
        tags.append(f"backend-{args.backend}")
    warm = getattr(args, "warm_start", "auto") if kind == "plan" else "auto"
    if warm != "auto":
        tags.append(f"warm-{safe_name(Path(warm).stem if warm.endswith('.npz') else warm)}")
    if getattr(args, "tilt", "quasi-static") != "quasi-static":
        tags.append(f"tilt-{args.tilt}")
    if getattr(args, "no_manipulability", False):
        tags.append("nomanip")
    free_yaw = getattr(args, "free_yaw", None)
    if free_yaw is not None and free_yaw != problem.options["free_yaw"]:
        # against the problem's own option (a file may set it): the same run never gets two
        # names, and two different runs never one
        tags.append("freeyaw" if free_yaw else "nofreeyaw")
    if getattr(args, "slosh_model", False):
        tags.append("slosh")
    if getattr(args, "csv_rate", None) is not None:
        tags.append(f"csv{number_tag(args.csv_rate)}Hz")
    return "_".join(tags + closed_loop_tags(args))


def problem_tag(problem: Any, args: argparse.Namespace) -> str:
    """The problem's name as a file-name tag; a problem read from a file gets the file's name
    too where the two differ (a modified copy of A, say, or two files of one name), so that
    its runs do not overwrite those of the built-in problem or of the other file."""
    from ocp_slosh.problems import BUILTIN  # noqa: PLC0415 - the CLI loads problems lazily

    spec = str(getattr(args, "problem", "") or "")
    name = safe_name(problem.name)
    from_file = spec.upper() not in BUILTIN
    if from_file and (problem.name.upper() in BUILTIN or safe_name(Path(spec).stem) != name):
        # also two files of one name (odd_n.toml and odd_b_n.toml, both "odd"), whose runs
        # overwrote each other's
        name = f"{name}-{safe_name(Path(spec).stem)}"
    return name


def problem_label(problem: Any, args: argparse.Namespace) -> str:
    """The problem as messages name it: its name, and the file it came from where that file
    is not named as the problem (``A (from p/slow_a.toml)``: not the built-in A)."""
    if problem_tag(problem, args) == safe_name(problem.name):
        return str(problem.name)
    return f"{problem.name} (from {getattr(args, 'problem', '')})"


def mpc_tags(args: argparse.Namespace) -> list[str]:
    """File-name tags of the MPC options given on the command line, e.g. ``["horizon10",
    "initoffline", "terminal"]`` (``mpc --slosh-model``: ``"mpcslosh"``)."""
    tags = []
    for name in MPC_NAMED:
        value = getattr(args, name, None)
        if value is True:
            tags.append(name)
        elif value is not None and value is not False:
            text = number_tag(value) if isinstance(value, float) else str(value)
            tags.append(safe_name(f"{name}{text}"))
    if getattr(args, "mpc_slosh_model", False):
        tags.append("mpcslosh")
    return tags


def closed_loop_tags(args: argparse.Namespace) -> list[str]:
    """File-name tags of the closed loop that differ from the ideal plant, e.g.
    ``["mujoco", "noise0.001", "lat1"]``."""
    from ocp_slosh.plants import REFERENCES  # noqa: PLC0415 - the CLI loads the plants lazily

    loop = closed_loop_options(args)
    tags = [loop["plant"]] if "plant" in loop else []
    if loop.get("plant_options", {}).get("reference", REFERENCES[0]) != REFERENCES[0]:
        tags.append(loop["plant_options"]["reference"])  # not the default ramp: one run, one name
    if "noise" in loop:
        tags.append(f"noise{number_tag(loop['noise'])}")
    if "latency" in loop:
        tags.append(f"lat{loop['latency']}")
    if "seed" in loop and "noise" in loop:
        tags.append(f"seed{loop['seed']}")
    return tags


def run_files(
    out: Path, stem: str, command: str, args: argparse.Namespace, plant: str | None = None
) -> dict[str, Path]:
    """The files :func:`write_run` writes, by kind: npz, csv, json, png; a MuJoCo run's or a
    ``track``'s tracking figure; ``--gif``'s animation (``plant``: the run's, else
    ``--plant``)."""
    files = {ext: out / f"{stem}.{ext}" for ext in ("npz", "csv", "json", "png")}
    if (plant or getattr(args, "plant", None)) == "mujoco" or command == "track":
        files["tracking"] = out / f"{stem}_tracking.png"
    if getattr(args, "gif", False):
        files["gif"] = out / f"{stem}.gif"
    return files


def check_run_files(files: dict[str, Path]) -> None:
    """ValueError when one of a run's files is a folder: it failed with "[Errno 21] Is a
    directory" after the run, with the files before it written."""
    for path in files.values():
        if path.is_dir():
            raise ValueError(
                f"cannot write {str(path)!r}: it is a folder; move it or choose another --out"
            )


def write_run(
    traj: Any,
    problem: Any,
    out: Path,
    stem: str,
    command: str,
    args: argparse.Namespace,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Write ``stem``.npz, .csv, .json (metrics), .png (summary figure), for a MuJoCo run or a
    ``track`` ``stem``_tracking.png (:func:`ocp_slosh.plot_tracking.plot_tracking`) and, with
    ``--gif``, .gif (animation) into ``out``; return the metrics and the paths."""
    from ocp_slosh import plotting
    from ocp_slosh.metrics import evaluate

    files = run_files(out, stem, command, args, traj.info.get("plant"))
    check_run_files(files)
    metrics = evaluate(traj, problem)
    traj.info["problem"] = problem_tag(problem, args)  # ``track`` replays it on that problem
    traj.save(files["npz"])
    traj.to_csv(files["csv"], rate=getattr(args, "csv_rate", None))
    record = {
        "command": command,
        "problem": problem.name,
        "problem_source": args.problem,
        "zeta": float(traj.info.get("zeta", getattr(args, "zeta", float("nan")))),
        "options": {k: v for k, v in vars(args).items() if k not in ("func", "command")},
        "status": traj.info.get("status"),
        "message": traj.info.get("message"),
        "info": scalar_info(traj.info),
        "metrics": metrics.as_dict(),
        "files": {k: p.name for k, p in files.items()},
        **(extra or {}),
    }
    write_json(files["json"], record)
    plotting.plot_summary(traj, problem, files["png"], metrics=metrics)
    if "tracking" in files:
        from ocp_slosh.plot_tracking import plot_tracking

        plot_tracking(traj, problem, files["tracking"])
    if "gif" in files:
        from ocp_slosh.animation import animate

        animate(traj, problem, files["gif"])
    return {"metrics": metrics, **files}


def start_run(args: argparse.Namespace) -> tuple[Path, Any]:
    """Check the QP plugin, prepare ``--out`` and load ``--problem``, on ``--steps`` steps and
    with ``--joint-acceleration-limit`` when given: (out, problem)."""
    check_solver(args.solver)
    return prepare_out(args.out), problem_from_args(args)


def problem_from_args(args: argparse.Namespace) -> Any:
    """``--problem``, on ``--steps`` steps and with ``--joint-acceleration-limit`` when the
    command has them and they are given."""
    problem = load_problem(args.problem)
    steps = getattr(args, "steps", None)
    if steps is not None:
        try:
            problem = problem.with_steps(steps)
        except ValueError as err:
            raise ValueError(f"--steps {steps}: {err}") from None
    limit = getattr(args, "joint_acceleration_limit", None)
    if limit is not None:
        problem = problem.with_options(joint_acceleration_limit=limit)
    rate = getattr(args, "csv_rate", None)
    if rate is not None:  # the export's check, before the run rather than after it
        try:
            check_sample_rate(rate, problem.t_f)
        except ValueError as err:
            raise ValueError(f"--csv-rate: {err}") from None
    return problem


def run_and_write(
    kind: str,
    title: str,
    problem: Any,
    out: Path,
    args: argparse.Namespace,
    solve: Callable[[], Any],
    stem: str | None = None,
) -> Any:
    """Time ``solve()``, write its trajectory's files (:func:`write_run`; ``stem``: their name,
    by default :func:`run_stem`), print the summary and return the trajectory."""
    check_run_files(run_files(out, stem or run_stem(kind, problem, args.zeta, args), kind, args))
    watch = Stopwatch()
    traj = solve()
    elapsed = watch.elapsed()
    stem = stem or run_stem(kind, problem, float(traj.info.get("zeta", args.zeta)), args)
    files = write_run(traj, problem, out, stem, kind, args)
    label = problem_label(problem, args)
    note = watch.compile_note()
    print_run_summary(title, problem, traj, files["metrics"], elapsed, files, note, label)
    return traj


def iterations_text(info: dict[str, Any]) -> str:
    """A run's ``info["iterations"]`` in words: a planner's solver iterations, or the MPC's
    QPs per control step."""
    n = int(info["iterations"])
    if info.get("method") == "mpc":
        return f"{n} QP{'' if n == 1 else 's'} per step"
    return f"{n} iteration{'' if n == 1 else 's'}"


def print_run_summary(
    kind: str,
    problem: Any,
    traj: Any,
    metrics: Any,
    elapsed: float,
    files: dict[str, Any],
    compile_note: str = "",
    label: str | None = None,
) -> None:
    """Print the status, compute time and main metrics of one run and the files written;
    ``compile_note``: how much of ``elapsed`` [s] went to compiling (:class:`Stopwatch`);
    ``label``: the problem as named (:func:`problem_label`; default its name)."""
    info = traj.info
    head = (
        f"{kind}: problem {label or problem.name}, zeta {float(info.get('zeta', 0.0)):.12g} m, "
        f"tilt {info.get('tilt', '?')}"
    )
    if "solver" in info:
        head += f", solver {info['solver']}"
    timing = f"{elapsed:.2f} s" + (f" ({compile_note})" if compile_note else "")
    print(f"{head}, {problem.N} steps, {timing}")
    status = f"  status: {info.get('status', '?')}"
    message = info.get("status_message") or info.get("message")
    if message:
        status += f" ({one_line(message)})"
    if "iterations" in info:
        status += f", {iterations_text(info)}"
    if "solve_time" in info:
        status += f", solve time {float(info['solve_time']):.2f} s"
        # the offline planners' time to make their start (a given trajectory costs nothing)
        if "start_time" in info and info.get("warm_start") != "trajectory":
            counted = "in it" if info.get("warm_start") == "coarse" else "not in it"
            status += f" (start {float(info['start_time']):.2f} s, {counted})"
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
    if info.get("plant") == "mujoco":
        ratio = " ".join(f"{r:.2f}" for r in info["plant_peak_torque_ratio"])
        sat = info["plant_saturated_substeps"]
        print(
            f"  MuJoCo: peak |tau|/tau_max per joint {ratio}; saturated substeps per joint "
            f"{' '.join(str(int(v)) for v in sat)} of {info['plant_substeps']}"
        )
    keys = ("npz", "csv", "json", "png", "tracking", "gif")
    names = ", ".join(str(files[k]) for k in keys if k in files)
    print(f"  wrote {names}")


def _worst(metrics: Any) -> str:
    """The worst family of the shared constraint set, in its unit."""
    from ocp_slosh.contract import UNITS

    family, value = metrics.worst_family, metrics.worst_violation
    if not family or not value > 0:
        return "no constraint violated"
    return f"worst violation {family} {value:.2e} {UNITS.get(family, '')}".rstrip()
