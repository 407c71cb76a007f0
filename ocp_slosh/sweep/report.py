"""``ocp-slosh sweep-report``: a sweep store summarized as markdown tables and PNG figures.

* failure rates per method and zeta (status other than ``success``; the most common one);
* the offline - online objective gap: per task and zeta, the offline plan's objective minus
  the online method's (greedy, mpc); the objective is higher-is-better, so a positive gap is
  what the horizon optimum gains over the online controller (a negative one: the offline
  plan ended in a worse local optimum or failed);
* slosh per method (max and residual surface angle, spills);
* where in the workspace the greedy step loses most: the gap by the container's start
  distance from the shoulder and height, and the tasks with the largest gaps.

Figures (matplotlib, no pyplot): ``gap_hist.png``, ``slosh.png``, ``failures.png``,
``gap_workspace.png``; text: ``report.md``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ocp_slosh.report import fmt, markdown_table, write_markdown

from . import figures
from .store import read

if TYPE_CHECKING:
    import pandas as pd

ONLINE = ("greedy", "mpc")
OFFLINE = "offline"
SHOULDER_Z = 0.34  # iiwa 7 shoulder height [m]


def gaps(frame: pd.DataFrame, online: str = "greedy") -> pd.DataFrame:
    """Per task and zeta: ``gap`` = offline objective - ``online`` objective, with both
    statuses and the task's start position; empty if either method is missing."""
    keep = ["task", "zeta", "objective", "status"]
    off = frame[frame.method == OFFLINE][keep]
    on = frame[frame.method == online][[*keep, "start_x", "start_y", "start_z", "length"]]
    both = on.merge(off, on=["task", "zeta"], suffixes=("_online", "_offline"))
    # an error record has no objective (None): a column of errors only is not numeric
    both["gap"] = both.objective_offline.astype(float) - both.objective_online.astype(float)
    both["reach"] = np.hypot(np.hypot(both.start_x, both.start_y), both.start_z - SHOULDER_Z)
    return both


def _quantiles(values: np.ndarray) -> list[str]:
    v = values[np.isfinite(values)]
    if not v.size:
        return [str(values.size), "0", *["-"] * 6]
    q = np.quantile(v, [0.1, 0.5, 0.9])
    return [str(values.size), str(v.size), fmt(v.mean(), 4), fmt(q[0], 4), fmt(q[1], 4),
            fmt(q[2], 4), fmt(v.max(), 4), f"{int(np.sum(v > 0))} of {v.size}"]  # fmt: skip


def share_text(k: int, n: int) -> str:
    """``k`` of ``n`` as a percentage that never rounds a failure away: 199 of 200 is
    "99.5 %", not "100 %" (one decimal where whole percent would read 0 or 100)."""
    pct = 100.0 * k / n if n else 0.0
    whole = f"{pct:.0f}"
    if (0 < k < n) and whole in ("0", "100"):
        return f"{pct:.1f} %"
    return f"{whole} %"


def failure_table(frame: pd.DataFrame) -> str:
    """Markdown: per method and zeta, records, success rate, errors, the commonest failure."""
    rows = []
    for (method, zeta), g in frame.groupby(["method", "zeta"]):
        failed = g[g.status != "success"].status
        common = failed.value_counts()
        top = f"{common.index[0]} ({common.iloc[0]})" if len(common) else "-"
        errors = int(g.status.str.startswith("error").sum())
        rows.append([method, f"{zeta:g}", len(g), share_text(int(np.sum(g.status == "success")),
                     len(g)), errors, top])  # fmt: skip
    return markdown_table(
        ["method", "ζ [m]", "records", "success", "errors", "commonest failure"], rows
    )


def gap_table(frame: pd.DataFrame) -> str:
    """Markdown: distribution of the offline - online objective gap per online method and
    zeta, over every task and over the tasks where both runs succeed."""
    heads = ["online", "ζ [m]", "tasks", "n", "finite", "mean", "p10", "median", "p90", "max",
             "offline better"]  # fmt: skip
    rows = []
    for online in ONLINE:
        g = gaps(frame, online)
        for zeta, z in g.groupby("zeta"):
            ok = z[(z.status_online == "success") & (z.status_offline == "success")]
            rows.append([online, f"{zeta:g}", "all", *_quantiles(z.gap.to_numpy(float))])
            rows.append([online, f"{zeta:g}", "both success", *_quantiles(ok.gap.to_numpy(float))])
    return markdown_table(heads, rows) if rows else "(no online method paired with offline)"


def slosh_table(frame: pd.DataFrame) -> str:
    """Markdown: max and residual slosh angle (median, p90) and spills per method and zeta."""
    rows = []
    for (method, zeta), g in frame.groupby(["method", "zeta"]):
        ok = g[~g.status.str.startswith("error")]
        if ok.empty:  # every record an error: nothing measured
            rows.append([method, f"{zeta:g}", 0, "-", "-", "-", "-", 0])
            continue
        slosh, resid = ok.max_slosh_deg.to_numpy(float), ok.residual_slosh_deg.to_numpy(float)
        spills = int(ok.spills.astype("boolean").fillna(False).sum())
        rows.append([method, f"{zeta:g}", len(ok), fmt(np.nanmedian(slosh)),
                     fmt(np.nanquantile(slosh, 0.9)), fmt(np.nanmedian(resid)),
                     fmt(np.nanquantile(resid, 0.9)), spills])  # fmt: skip
    heads = ["method", "ζ [m]", "runs", "max slosh median [deg]", "max slosh p90 [deg]",
             "residual median [deg]", "residual p90 [deg]", "spills"]  # fmt: skip
    return markdown_table(heads, rows)


def workspace_table(frame: pd.DataFrame, bins: int = 3) -> str:
    """Markdown: per start-distance-from-the-shoulder and height bin (terciles by default) and
    zeta, the mean greedy gap and the share of greedy runs that do not succeed."""
    g = gaps(frame, "greedy")
    if g.empty:
        return "(no greedy/offline pair)"
    pd = __import__("pandas")
    g["reach bin"] = pd.qcut(g.reach, bins, duplicates="drop").astype(str)
    g["height bin"] = pd.qcut(g.start_z, bins, duplicates="drop").astype(str)
    g["failed"] = g.status_online != "success"
    table = g.groupby(["reach bin", "height bin", "zeta"], observed=True).agg(
        gap=("gap", "mean"), failed=("failed", "mean"), tasks=("gap", "size")
    )
    rows = [[r, h, f"{z:g}", fmt(v.gap, 4), f"{100 * v.failed:.0f} %", int(v.tasks)]
            for (r, h, z), v in table.iterrows()]  # fmt: skip
    heads = ["start reach from shoulder [m]", "start height [m]", "ζ [m]", "mean gap",
             "greedy not success", "tasks"]  # fmt: skip
    return markdown_table(heads, rows)


def worst_table(frame: pd.DataFrame, k: int = 8) -> str:
    """Markdown: the ``k`` task/zeta pairs where the greedy step loses most to offline."""
    g = gaps(frame, "greedy").sort_values("gap", ascending=False).head(k)
    rows = [[t.task, f"{t.zeta:g}", fmt(t.gap, 4), fmt(t.objective_online, 3),
             fmt(t.objective_offline, 3), f"({t.start_x:.2f}, {t.start_y:.2f}, {t.start_z:.2f})",
             fmt(t.reach), fmt(t.length), t.status_online, t.status_offline]
            for t in g.itertuples()]  # fmt: skip
    heads = ["task", "ζ [m]", "gap", "greedy objective", "offline objective", "start [m]",
             "reach [m]", "length [m]", "greedy status", "offline status"]  # fmt: skip
    return markdown_table(heads, rows)


def _header(frame: pd.DataFrame, store: Path) -> str:
    parsed = [json.loads(v) for v in frame.versions.dropna()]
    versions = sorted({json.dumps({k: v for k, v in p.items() if k != "ocp_slosh_source"})
                       for p in parsed if p})  # fmt: skip
    sources: dict[str, int] = {}
    for p in parsed:
        if p:  # an error record of a lost worker has no versions
            key = p.get("ocp_slosh_source", "unknown")
            sources[key] = sources.get(key, 0) + 1
    code = ", ".join(f"{k} ({n})" for k, n in sorted(sources.items())) or "-"
    mixed = (" **Records from more than one code state: their statuses may follow different "
             "rules.**") if len(sources) > 1 else ""  # fmt: skip
    return "\n".join([
        f"# Sweep report: {store.name}",
        "",
        f"{frame.task.nunique()} tasks, methods {sorted(frame.method.unique())}, ζ "
        f"{sorted(float(z) for z in frame.zeta.unique())} m: {len(frame)} records. "
        f"Versions: {', '.join(versions) or '-'}. ocp_slosh source (records): {code}.{mixed}",
        "Objective: the shared one (mean normalized manipulability minus the regularization; "
        "higher is better). Gap = offline − online objective per task and ζ.",
    ])  # fmt: skip


def report_frame(store: str | Path) -> Any:
    """The records of ``store`` (:func:`~ocp_slosh.sweep.store.read`); ValueError for a store
    without records, as for a file that is no store."""
    frame = read(store)
    if frame.empty:
        raise ValueError(f"store {str(store)!r} holds no record")
    return frame


def write_report(store: str | Path, out: str | Path, frame: Any = None) -> list[Path]:
    """Write ``report.md`` and the figures of the sweep store ``store`` into ``out``; return
    the paths written (``frame``: its :func:`report_frame`, read here if not given)."""
    store, out = Path(store), Path(out)
    frame = report_frame(store) if frame is None else frame
    out.mkdir(parents=True, exist_ok=True)
    g = gaps(frame, "greedy")
    files = [figures.failure_bars(frame, out / "failures.png")]
    slosh = figures.slosh_boxes(frame, out / "slosh.png")
    files += [slosh] if slosh is not None else []
    if np.isfinite(g.gap).any():  # a pair where both runs have an objective
        files += [figures.gap_histogram(g, out / "gap_hist.png"),
                  figures.gap_workspace(g, out / "gap_workspace.png")]  # fmt: skip
    sections = [
        _header(frame, store),
        "## Failure rates\n\n" + failure_table(frame),
        "## Offline − online objective gap\n\n" + gap_table(frame),
        "## Slosh per method\n\n" + slosh_table(frame),
        "## Where the greedy step loses most\n\nMean gap and greedy failure share by the "
        "container's start distance from the shoulder and its height (terciles):\n\n"
        + workspace_table(frame)
        + "\n\nThe largest gaps:\n\n"
        + worst_table(frame),
        "Figures: " + ", ".join(f"![{f.stem}]({f.name})" for f in files),
    ]
    files.insert(0, write_markdown(out / "report.md", "\n\n".join(sections)))
    return files
