"""Figures of a sweep store (PNG, matplotlib's object-oriented API: no pyplot, no window)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.figure import Figure

if TYPE_CHECKING:
    import pandas as pd


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    return path


def gap_histogram(g: pd.DataFrame, path: Path, online: str = "greedy") -> Path:
    """Histogram of the offline - ``online`` objective gap per zeta (``g``: report.gaps)."""
    fig = Figure(figsize=(6.4, 3.8), layout="constrained")
    ax = fig.subplots()
    finite = g[np.isfinite(g.gap)]
    edges = np.histogram_bin_edges(finite.gap, bins=30) if len(finite) else 10
    for zeta, z in finite.groupby("zeta"):
        ax.hist(z.gap, bins=edges, alpha=0.55, label=f"ζ = {zeta:g} m ({len(z)} tasks)")
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_xlabel(f"offline − {online} objective (higher: offline better)")
    ax.set_ylabel("tasks")
    ax.legend()
    return _save(fig, path)


def slosh_boxes(frame: pd.DataFrame, path: Path) -> Path | None:
    """Box plots of the max and residual slosh angle per method and zeta (None, and no file,
    when every record is an error)."""
    ok = frame[~frame.status.str.startswith("error")]
    groups = list(ok.groupby(["method", "zeta"]))
    if not groups:
        return None
    fig = Figure(figsize=(8.0, 3.8), layout="constrained")
    axes = fig.subplots(1, 2)
    labels = [f"{m}\nζ={z:g}" for (m, z), _ in groups]
    for ax, column, title in zip(
        axes, ("max_slosh_deg", "residual_slosh_deg"), ("during motion", "after arrival"),
        strict=True,
    ):  # fmt: skip
        data = [g[column].dropna().to_numpy(float) for _, g in groups]
        ax.boxplot(data, tick_labels=labels, showfliers=True)
        ax.set_title(f"slosh angle {title}")
        ax.set_ylabel("deg")
        ax.tick_params(axis="x", labelsize=7)
    return _save(fig, path)


def failure_bars(frame: pd.DataFrame, path: Path) -> Path:
    """Stacked bars: the share of each status per method and zeta."""
    fig = Figure(figsize=(7.0, 3.8), layout="constrained")
    ax = fig.subplots()
    status = frame.status.where(~frame.status.str.startswith("error"), "error")
    share = (
        frame.assign(status=status)
        .groupby(["method", "zeta"])
        .status.value_counts(normalize=True)
        .unstack(fill_value=0.0)
    )
    order = ["success", *sorted(c for c in share.columns if c != "success")]
    share = share.reindex(columns=[c for c in order if c in share.columns])
    labels = [f"{m}\nζ={z:g}" for m, z in share.index]
    bottom = np.zeros(len(share))
    for column in share.columns:
        ax.bar(labels, 100 * share[column], bottom=bottom, label=column)
        bottom += 100 * share[column].to_numpy()
    ax.set_ylabel("% of records")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    return _save(fig, path)


def gap_workspace(g: pd.DataFrame, path: Path) -> Path:
    """The greedy gap at the largest zeta over the container's start position: top view
    (x, y) and side view (horizontal distance from the base axis, height) [m]."""
    fig = Figure(figsize=(8.0, 3.8), layout="constrained")
    axes = fig.subplots(1, 2)
    z = g[g.zeta == g.zeta.max()] if len(g) else g
    vmax = float(np.nanquantile(np.abs(z.gap), 0.95)) if len(z) else 1.0
    kw = {"c": z.gap, "cmap": "coolwarm", "vmin": -vmax, "vmax": vmax, "s": 14}
    axes[0].scatter(z.start_x, z.start_y, **kw)
    axes[0].set(xlabel="start x [m]", ylabel="start y [m]", aspect="equal", title="top view")
    sc = axes[1].scatter(np.hypot(z.start_x, z.start_y), z.start_z, **kw)
    axes[1].set(xlabel="start distance from the base axis [m]", ylabel="start z [m]",
                title="side view")  # fmt: skip
    zeta = f"{g.zeta.max():g}" if len(g) else "-"
    fig.colorbar(sc, ax=axes, label=f"offline − greedy objective, ζ = {zeta} m")
    return _save(fig, path)
