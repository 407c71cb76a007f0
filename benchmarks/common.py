"""What the benchmark scripts share: the machine and commit they ran on, timing statistics,
timed rollouts, native stdout capture, result files, and the plain (unfused) baseline of the
receding step.

Tables and JSON go through the package's :mod:`ocp_slosh.report`; native output is silenced
with :func:`ocp_slosh.quiet.quiet_stdout` (re-exported here).
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import gc
import os
import platform
import subprocess
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin

from ocp_slosh.cli.common import comma_items
from ocp_slosh.quiet import (
    captured_native,
    quiet_stdout,  # noqa: F401 - re-exported for the scripts
)
from ocp_slosh.report import markdown_table, write_json, write_markdown
from ocp_slosh.simulate import simulate

REPO = Path(__file__).resolve().parents[1]
RESULTS = Path(__file__).resolve().parent / "results"
#: generated tasks by name ("gen0", "gen1", ...): ``generate(GENERATED, seed=GENERATED_SEED)``
#: (ipopt_options.cases, and with it coarse_steps.py and heap.py, use the first four)
GENERATED, GENERATED_SEED = 12, 21


@functools.cache
def generated_tasks() -> tuple[Any, ...]:
    """The generated tasks that ``task_problem`` names (drawn once per process)."""
    from ocp_slosh.problems.task_generator import generate  # noqa: PLC0415

    return tuple(generate(GENERATED, seed=GENERATED_SEED))


def task_problem(name: str) -> Any:
    """A built-in problem ("A", "B") or a generated task by name ("gen0".."gen11", each over
    its own duration)."""
    import ocp_slosh as osl  # noqa: PLC0415 - the scripts import the package after sys.path

    if name.startswith("gen") and name[3:].isdigit():
        index = int(name[3:])
        if index >= GENERATED:
            raise ValueError(f"generated tasks are gen0..gen{GENERATED - 1}, got {name!r}")
        return generated_tasks()[index].problem()
    return osl.problems.load(name)


def case_zeta(name: str) -> float:
    """The corridor width zeta [m] a benchmark case is solved at: 0.1 for B, 0.3 for A and the
    generated tasks (the README's A zeta = 0.3 and B zeta = 0.1)."""
    return 0.1 if name == "B" else 0.3


def loglog_slope(ns: Sequence[float], ys: Sequence[float]) -> float:
    """Least-squares slope of log y over log n (1: linear growth); points with y not finite
    or not positive are left out, nan with fewer than two left."""
    ok = [(n, y) for n, y in zip(ns, ys, strict=True) if y and y > 0 and np.isfinite(y)]
    if len(ok) < 2:
        return float("nan")
    x, y = np.log([n for n, _ in ok]), np.log([y for _, y in ok])
    return float(np.polyfit(x, y, 1)[0])


# ----------------------------------------------------------------------------- machine, git
def loadavg() -> list[float] | None:
    """1/5/15-minute load averages, or None where the OS has none."""
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return None


def load_text(load: Sequence[float] | None) -> str:
    return "-" if not load else "/".join(f"{v:.2f}" for v in load)


def git(*args: str) -> str:
    """Output of ``git args`` in the repository ("" when git does not answer)."""
    try:
        return subprocess.run(
            ["git", *args], cwd=REPO, capture_output=True, text=True, timeout=10, check=False
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def git_info() -> dict[str, Any]:
    """Commit and uncommitted changes of the package sources (others edit them concurrently)."""
    dirty = git("status", "--porcelain", "--", "ocp_slosh", "solvers", "problems")
    return {"commit": git("rev-parse", "--short", "HEAD") or None, "dirty": dirty.splitlines()}


def machine_info(**extra: Any) -> dict[str, Any]:
    """CPU model, cores, load, Python and library versions, the commit, plus ``extra``."""
    cpu = platform.processor() or platform.machine()
    with contextlib.suppress(OSError), open("/proc/cpuinfo", encoding="utf-8") as fh:
        cpu = next((ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("model name")), cpu)
    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        usable = None
    return {
        "cpu": cpu,
        "logical_cores": os.cpu_count(),
        "usable_cores": usable,
        "loadavg_at_start": loadavg(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "casadi": ca.__version__,
        "pinocchio": pin.__version__,
        "numpy": np.__version__,
        "git": git_info(),
        **extra,
    }


def machine_text(m: dict[str, Any]) -> str:
    """One markdown paragraph: the machine, its load at start and end, versions, commit."""
    g = m.get("git") or {}
    dirty = g.get("dirty") or []
    changes = f" (uncommitted changes in {len(dirty)} package file(s))" if dirty else ""
    extra = f"; C compiler {m['c_compiler']}" if "c_compiler" in m else ""
    return (
        f"{m['cpu']}; {m['logical_cores']} logical cores ({m['usable_cores']} usable); load "
        f"average (1/5/15 min) at start {load_text(m.get('loadavg_at_start'))}, at end "
        f"{load_text(m.get('loadavg_at_end'))}; Python {m['python']}, CasADi {m['casadi']}, "
        f"Pinocchio {m['pinocchio']}, numpy {m['numpy']}{extra}; commit "
        f"{g.get('commit')}{changes}."
    )


# ----------------------------------------------------------------------------- timing
def summary(samples_ns: Sequence[float] | np.ndarray, scale: float = 1e-3) -> dict[str, float]:
    """n, median, p90, p99, max and mean of samples (nanoseconds; ``scale`` 1e-3: in us)."""
    s = np.asarray(samples_ns, dtype=float) * scale
    if s.size == 0:
        return dict.fromkeys(("median", "p90", "p99", "max", "mean"), float("nan")) | {"n": 0}
    return {
        "n": int(s.size),
        "median": float(np.median(s)),
        "p90": float(np.percentile(s, 90)),
        "p99": float(np.percentile(s, 99)),
        "max": float(s.max()),
        "mean": float(s.mean()),
    }


class TimedSteps:
    """A controller wrapper for :func:`ocp_slosh.simulate.simulate` that records the wall
    time [ns] of every whole ``step()`` call and counts the steps whose QP did not succeed
    (``last["success"]``)."""

    def __init__(self, controller: Any) -> None:
        self.controller = controller
        self.step_ns: list[int] = []
        self.failures = 0

    def reset(self) -> None:
        self.controller.reset()

    def step(self, q: np.ndarray, t: float) -> np.ndarray:
        t0 = time.perf_counter_ns()
        u = self.controller.step(q, t)
        self.step_ns.append(time.perf_counter_ns() - t0)
        self.failures += not self.last.get("success", True)
        return u

    @property
    def last(self) -> dict[str, Any]:
        return getattr(self.controller, "last", {}) or {}

    def describe(self) -> dict[str, Any]:
        describe = getattr(self.controller, "describe", None)
        return describe() if callable(describe) else {}


def timed_rollout(controller: Any, problem: Any) -> tuple[Any, TimedSteps]:
    """One rollout through the project's simulator (ideal plant), every ``step()`` timed."""
    timed = TimedSteps(controller)
    gc.collect()
    return simulate(problem, timed, warn=False), timed


def interleaved_rollouts(
    controllers: dict[str, Any], problem: Any, reps: int
) -> dict[str, list[tuple[Any, TimedSteps]]]:
    """``reps`` timed rollouts of each controller, interleaved, the order alternating (on a
    shared machine the load drifts; running one always first biased a comparison by ~2 us).
    Returns each controller's (trajectory, timed steps) per rollout; statuses not warned."""
    out: dict[str, list[tuple[Any, TimedSteps]]] = {name: [] for name in controllers}
    order = list(controllers)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for rep in range(reps):
            for name in order if rep % 2 == 0 else order[::-1]:
                out[name].append(timed_rollout(controllers[name], problem))
    return out


def step_samples(runs: list[tuple[Any, TimedSteps]]) -> list[int]:
    """The whole ``step()`` calls of these rollouts [ns], pooled."""
    return [t for _, timed in runs for t in timed.step_ns]


def time_call(f: Callable[[], Any], n: int = 2000) -> list[int]:
    """``n`` timed calls of ``f`` [ns] after up to 200 untimed ones."""
    for _ in range(min(200, n)):
        f()
    out, clock = [], time.perf_counter_ns
    for _ in range(n):
        t0 = clock()
        f()
        out.append(clock() - t0)
    return out


# ----------------------------------------------------------------------------- native stdout
def capture_c_stdout() -> contextlib.AbstractContextManager[list[str]]:
    """Capture file descriptor 1 (Ipopt prints there); the captured text is appended to the
    yielded list when the block ends (:func:`ocp_slosh.quiet.captured_native`; an OSError
    where fd 1 cannot be captured, rather than an empty journal parsed as empty rows)."""
    return captured_native(1, required=True)


# ----------------------------------------------------------------------------- results
def columns_table(columns: Sequence[tuple[str, Callable[[Any], Any]]], rows: Sequence[Any]) -> str:
    """A markdown table with one column per ``(header, cell of a row)``."""
    return markdown_table([h for h, _ in columns], [[cell(r) for _, cell in columns] for r in rows])


def sections_report(
    intro: list[str], sections: dict[str, Callable[[dict[str, Any]], list[str]]], res: dict
) -> str:
    """``intro`` then, for each key of ``res`` that holds results, its section's lines."""
    parts = list(intro)
    for key, section in sections.items():
        if res.get(key):
            parts += ["", *section(res)]
    return "\n".join(parts)


def header(title: str, script: str, res: dict[str, Any]) -> list[str]:
    """A report's first lines: its title with the command that ran it, and the machine."""
    command = " ".join([f"python benchmarks/{script}", *res["config"].get("argv", [])])
    return [f"# {title}: `{command}`", "", "## Machine", machine_text(res["machine"])]


def write_results(res: dict[str, Any], text: str, out: Path | None) -> None:
    """Print the markdown ``text``; with ``out``, also write ``res`` as JSON to ``out`` and
    ``text`` as markdown beside it (same name, ``.md``)."""
    print(text)
    if out:
        json_path = write_json(out.with_suffix(".json"), res)
        md_path = write_markdown(out.with_suffix(".md"), text)
        print(f"\nresults written to {json_path} and {md_path}", file=sys.stderr)


def script_parser(doc: str | None) -> argparse.ArgumentParser:
    """The argument parser of a benchmark script, its docstring as the help text: so that
    ``--help`` prints it and an unknown argument is an error, instead of running the script."""
    return argparse.ArgumentParser(
        description=doc, formatter_class=argparse.RawDescriptionHelpFormatter
    )


def comma_list(cast: Callable[[str], Any] = str) -> Callable[[str], list[Any]]:
    """An argparse ``type``: a comma-separated list ('' for none), each item passed through
    ``cast``; an empty item (a typo such as "A,,B") or a bad one is argparse's one-line usage
    error naming the list."""

    def parse(text: str) -> list[Any]:
        name = getattr(cast, "__name__", "value")
        try:  # the command line's rule for list items (ocp_slosh.cli.common.comma_items)
            return [cast(v) for v in (comma_items(text, f"{name} values") if text else [])]
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected comma-separated {name} values without empty items, got {text!r}"
            ) from None

    return parse


def new_results(argv: Sequence[str] | None, **machine_extra: Any) -> dict[str, Any]:
    """A results record to fill: the machine (plus ``machine_extra``) and the script's
    arguments (``argv``, or the command line's when None)."""
    args = list(argv) if argv is not None else sys.argv[1:]
    return {"machine": machine_info(**machine_extra), "config": {"argv": args}}


def finish(
    res: dict[str, Any], report: Callable[[dict[str, Any]], str], out: str | Path | None
) -> None:
    """Note the load at the end in ``res``, then write it with its ``report(res)`` text
    (:func:`write_results`; ``out`` '' or None: print only)."""
    res["machine"]["loadavg_at_end"] = loadavg()
    write_results(res, report(res), Path(out) if out else None)


# ----------------------------------------------------------------------------- baseline
class PlainReceding:
    """The receding step as a plain user would write it without the fused call: a
    deliberate baseline, not a second implementation.

    Every constant and expression is the project's: per step it calls ``ctl.qp_data`` (the
    SX Function of the step's QP data, arguments by the names of ``ctl.layout``) with numpy
    arguments, then ``ctl.qp`` (the conic solver) on its outputs, and keeps the state in
    Python: the position history, u_{k-1}, the rotation at t_{k-1} and the warm start, with
    the model's x_{k+1} = p_bar + dt Jv (z_u - u_lin). Its rollout reproduces ``ctl.run()``;
    the time difference is what the fused single call and the bound buffers buy. Mirrors
    ``history="commanded"`` and a tilt other than ``"dynamic"`` (the observer is passed on).
    """

    def __init__(self, ctl: Any) -> None:
        if ctl.history != "commanded" or ctl.tilt == "dynamic":
            raise ValueError("the baseline mirrors history='commanded' and a non-dynamic tilt")
        self.ctl, self.problem = ctl, ctl.problem
        numbers = ctl.layout.numbers  # the per-step numbers: one row of ctl._step_params
        self.numbers = {
            name: slice(sl.start - numbers.start, sl.stop - numbers.start)
            for name, sl in ctl.layout.slices.items()
            if numbers.start <= sl.start < numbers.stop
        }
        self.qp_ns: list[int] = []
        self.reset()

    def reset(self) -> None:
        prob, n, nz = self.problem, self.problem.robot.nq, self.ctl.qp.nnz_in("x0")
        self.history = np.tile(prob.x0[:, None], (1, 4))  # columns x_{k-3} .. x_k
        self.u_prev, self.R_prev = np.zeros(n), prob.R0.copy()
        self.observer = np.concatenate([-prob.R0[:, 2], np.zeros(3)])
        self.warm = {"x0": np.zeros(nz), "lam_x0": np.zeros(nz), "lam_a0": np.zeros(nz - n)}
        self.k, self.last = 0, {}

    def _solve(self, q: np.ndarray) -> tuple[dict[str, ca.DM], dict[str, ca.DM]]:
        """The step's QP data at q and the state, then the QP solved from the warm start."""
        row = self.ctl._step_params[self.k]
        state = {"q": q, "u_prev": self.u_prev, "history": self.history, "measured": 0.0}
        state.update(observer=self.observer, R_prev=self.R_prev)
        d = self.ctl.qp_data(**state, **{name: row[sl] for name, sl in self.numbers.items()})
        t0 = time.perf_counter_ns()
        data = {k.lower(): d[k] for k in ("H", "g", "A", "lba", "uba", "lbx", "ubx")}
        sol = self.ctl.qp(**data, **self.warm)
        self.qp_ns.append(time.perf_counter_ns() - t0)
        self.warm = {"x0": sol["x"], "lam_x0": sol["lam_x"], "lam_a0": sol["lam_a"]}
        return d, sol

    def step(self, q: np.ndarray, t: float) -> np.ndarray:
        n, dt = self.problem.robot.nq, self.problem.dt
        d, sol = self._solve(q)
        if self.k == 0:  # u_{k-1} unknown: re-linearize once at the first solution
            self.u_prev = np.asarray(sol["x"]).ravel()[:n]
            d, sol = self._solve(q)
        stats = self.ctl.qp.stats()
        z, lbx, ubx = (np.asarray(v).ravel() for v in (sol["x"], d["lbx"], d["ubx"]))
        u = np.minimum(np.maximum(z[:n], lbx[:n]), ubx[:n])  # the QP's box, met exactly
        u_lin = self.u_prev if self.ctl.linearize == "predicted" else 0.0
        x_next = np.asarray(d["p_bar"]).ravel() + dt * (np.asarray(d["Jv"]) @ (z[:n] - u_lin))
        if stats["success"]:  # the model's x_{k+1}; after a failed QP the measured x_k, twice
            self.history = np.column_stack([self.history[:, 1:], x_next])
        else:
            x_meas = np.asarray(d["x_meas"]).ravel()
            self.history = np.column_stack([self.history[:, 1:3], x_meas, x_meas])
        self.R_prev, self.u_prev, self.k = np.asarray(d["R_k"]), u, self.k + 1
        self.last = {"status": stats["return_status"], "success": bool(stats["success"])}
        self.last["slack"] = float(np.abs(z[n:]).max())
        return u
