#!/usr/bin/env python
"""Online step time before and after a change of ``solvers/``, side by side in one process.

The ``solvers/`` folder of revision ``--before`` (default ``e9a0d99``, the commit before the
step's build was split into named parts, ``git rev-parse 8fae309~2``) is extracted with
``git archive`` into a temporary folder and imported as the package
``ocp_slosh.solvers_before``: its relative imports resolve inside it, its absolute
``ocp_slosh.*`` imports use today's core. ``--after`` is the working tree's
``ocp_slosh.solvers`` (or another revision, extracted the same way). Both build a
``RecedingQP`` for each scenario at one zeta with one plugin (default: A and B, zeta 0.3,
daqp) and roll out through ``ocp_slosh.simulate`` ``--reps`` times each, interleaved, the
order alternating (running one version always first biased the result by ~2 us here).

Reported per scenario and version: median and p90 of ``traj.info["step_times"]`` (the fused
call inside ``step()``) and of the whole ``step()`` call [us], pooled over the rollouts, and
max |dq| between the two rollouts (0 for a bit-identical refactor). Usage::

    python benchmarks/step_before_after.py [--before REV] [--after REV] [--reps 30]
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import io
import subprocess
import sys
import tarfile
import tempfile
import time
import warnings
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
from common import (
    REPO,
    RESULTS,
    finish,
    git,
    header,
    interleaved_rollouts,
    load_text,
    loadavg,
    machine_info,
    quiet_stdout,
    step_samples,
    summary,
)

import ocp_slosh
from ocp_slosh import problems
from ocp_slosh.report import fmt, markdown_table

DEFAULT_BEFORE = "e9a0d99"  # git rev-parse 8fae309~2: before "Receding step built in named parts"
_KEEP: list[tempfile.TemporaryDirectory] = []  # extracted trees live as long as the process


def solvers_at(rev: str, name: str) -> ModuleType:
    """``solvers/receding.py`` of revision ``rev``, imported as ``ocp_slosh.<name>.receding``
    (the package's ``__init__`` is not run, so only the receding QP and what it imports)."""
    commit = git("rev-parse", "--verify", f"{rev}^{{commit}}")
    if not commit:
        raise SystemExit(f"not a revision of this repository: {rev!r}")
    tmp = tempfile.TemporaryDirectory(prefix=f"ocp_slosh_{name}_")
    _KEEP.append(tmp)
    archive = git_bytes("archive", "--format=tar", commit, "solvers")
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        tar.extractall(tmp.name, filter="data")
    folder = Path(tmp.name) / "solvers"
    spec = importlib.util.spec_from_loader(f"ocp_slosh.{name}", loader=None, is_package=True)
    package = importlib.util.module_from_spec(spec)
    package.__path__ = [str(folder)]
    sys.modules[spec.name] = package
    setattr(ocp_slosh, name, package)
    return importlib.import_module(f"ocp_slosh.{name}.receding")


def git_bytes(*args: str) -> bytes:
    return subprocess.run(["git", *args], cwd=REPO, capture_output=True, check=True).stdout


def versions(before: str, after: str | None) -> dict[str, ModuleType]:
    out = {"before": solvers_at(before, "solvers_before")}
    if after is None:
        out["after"] = importlib.import_module("ocp_slosh.solvers.receding")
    else:
        out["after"] = solvers_at(after, "solvers_after")
    return out


def compare(
    name: str, mods: dict[str, ModuleType], zeta: float, solver: str, reps: int
) -> dict[str, Any]:
    """Both versions on scenario ``name``: one warm-up rollout each, then ``reps`` each,
    interleaved, the order alternating."""
    problem = problems.load(name)
    with quiet_stdout():
        ctls = {v: m.RecedingQP(problem, zeta, solver=solver) for v, m in mods.items()}
    warm_up = interleaved_rollouts(ctls, problem, 1)
    runs = interleaved_rollouts(ctls, problem, reps)
    print(f"# {name}: {reps} rollouts each (load {load_text(loadavg())})", file=sys.stderr)
    fused = {v: [t for traj, _ in runs[v] for t in traj.info["step_times"] * 1e9] for v in ctls}
    medians = {  # per rollout: the fused call's and step()'s median [us]
        v: [(1e6 * np.median(tr.info["step_times"]), 1e-3 * np.median(t.step_ns)) for tr, t in r]
        for v, r in runs.items()
    }
    pairs = zip(warm_up["before"] + runs["before"], warm_up["after"] + runs["after"], strict=True)
    max_dq = max(float(np.max(np.abs(b[0].q - a[0].q))) for b, a in pairs)  # every rollout
    return {
        "scenario": name,
        "zeta": zeta,
        "solver": solver,
        "reps": reps,
        "steps": problem.N,
        "fused": {v: summary(fused[v]) for v in ctls},
        "step": {v: summary(step_samples(runs[v])) for v in ctls},
        "paired": paired(medians),
        "max_dq": max_dq,
        "load_at_end": loadavg(),
    }


def paired(medians: dict[str, list[tuple[float, float]]]) -> dict[str, dict[str, float]]:
    """after's median minus before's, per pair of rollouts run next to each other [us]:
    the median and the 10th and 90th percentiles of those differences."""
    d = np.asarray(medians["after"]) - np.asarray(medians["before"])
    return {
        kind: dict(
            zip(
                ("p10", "median", "p90"), np.percentile(d[:, i], [10, 50, 90]).tolist(), strict=True
            )
        )
        for i, kind in enumerate(("fused", "step"))
    }


STATS = (("fused", "median"), ("fused", "p90"), ("step", "median"), ("step", "p90"))


def table_rows(r: dict[str, Any]) -> list[list[str]]:
    """Per scenario: before, after, and after - before (with max |dq| between the rollouts)."""
    rows = [
        [r["scenario"], v, *[fmt(r[kind][v][stat], 1) for kind, stat in STATS], ""]
        for v in ("before", "after")
    ]
    diff = [fmt(r[kind]["after"][stat] - r[kind]["before"][stat], 1) for kind, stat in STATS]
    pair = [
        f"{fmt(d['median'], 1)} [{fmt(d['p10'], 1)}, {fmt(d['p90'], 1)}]"
        for d in (r["paired"]["fused"], r["paired"]["step"])
    ]
    return [
        *rows,
        [r["scenario"], "after - before", *diff, f"{r['max_dq']:.1e}"],
        [r["scenario"], "after - before, paired", pair[0], "", pair[1], "", ""],
    ]


def report(res: dict[str, Any]) -> str:
    cfg = res["config"]
    headers = ["scen", "solvers/", "fused call median", "fused call p90", "step() median"]
    headers += ["step() p90", "max abs dq"]
    rows = [row for r in res["rows"] for row in table_rows(r)]
    return "\n".join(
        [
            *header("Online step before/after", "step_before_after.py", res),
            "",
            "## Step time (us)",
            f"before: `solvers/` of {cfg['before']} ({cfg['before_commit']}); after: "
            f"{cfg['after']}. `RecedingQP(problem, zeta={cfg['zeta']:g}, solver="
            f"{cfg['solver']!r})`, {cfg['reps']} timed rollouts of {res['rows'][0]['steps']} "
            "steps of each version per scenario after one warm-up each, interleaved, the order "
            "alternating; the samples of every step pooled. Wall time of the run "
            f"{cfg['wall_s']:.0f} s.",
            'fused call: `traj.info["step_times"]` (the fused Function\'s evaluation inside '
            "`step()`, two of them at k = 0); step(): the whole call a control loop makes. "
            "max abs dq: joint positions, each rollout against the other version's [rad]. "
            "paired: per pair of rollouts run next to each other, after's median minus "
            "before's; the median of those differences [10th, 90th percentile].",
            "",
            markdown_table(headers, rows),
        ]
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", default=DEFAULT_BEFORE, help="revision of solvers/ before")
    ap.add_argument("--after", help="revision of solvers/ after (default: the working tree)")
    ap.add_argument("--reps", type=int, default=30, help="timed rollouts per version (30)")
    ap.add_argument("--scenarios", nargs="+", default=["A", "B"])
    ap.add_argument("--zeta", type=float, default=0.3)
    ap.add_argument("--plugin", default="daqp")
    ap.add_argument("--out", type=Path, default=RESULTS / "step_before_after.json")
    args = ap.parse_args(argv)
    mods = versions(args.before, args.after)
    res: dict[str, Any] = {
        "machine": machine_info(),
        "config": {
            "argv": list(sys.argv[1:] if argv is None else argv),
            "before": args.before,
            "before_commit": git("rev-parse", "--short", args.before),
            "after": args.after or "the working tree",
            "zeta": args.zeta,
            "solver": args.plugin,
            "reps": args.reps,
            "scenarios": args.scenarios,
        },
    }
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # statuses are the tests' business, not the timing's
        res["rows"] = [compare(s, mods, args.zeta, args.plugin, args.reps) for s in args.scenarios]
    res["config"]["wall_s"] = time.perf_counter() - t0
    finish(res, report, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
