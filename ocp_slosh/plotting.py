"""Figures of ocp-slosh trajectories, written as PNG files.

Every function takes trajectories (a ``{label: Trajectory}`` dict, or one trajectory for
:func:`plot_summary`), the :class:`~ocp_slosh.problem.Problem` they solve and an output path,
writes the figure there and returns the path. With ``path=None`` the
:class:`matplotlib.figure.Figure` is returned instead (for notebooks and tests).

The figures are built with the object-oriented API on a bare :class:`~matplotlib.figure.Figure`
(no ``pyplot``), so they never open a window, need no display and leave the current
matplotlib backend and pyplot's figure list alone.

Styles (see :func:`trajectory_styles`): one colour per corridor width zeta, solid lines for the
online receding QP, dash-dotted for the MPC, dashed for the offline horizon NLP and dotted for
runs without tilting.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.backend_bases import FigureCanvasBase
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from .contract import UNITS
from .trajectory import Trajectory, writable_path
from .validation import short_repr

if TYPE_CHECKING:
    from .problem import Problem

__all__ = [
    "plot_manipulability",
    "plot_paths",
    "plot_summary",
    "plot_tilt_and_slosh",
    "tilt_deg",
    "trajectory_styles",
]

HOLD = 1.0  # [s] rest after arrival in the slosh simulation
_COLORS = (
    "tab:blue",
    "tab:orange",
    "tab:green",
    "tab:red",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:olive",
    "tab:cyan",
    "tab:gray",
)


# ---------------------------------------------------------------------------- styles
def is_online(traj: Trajectory) -> bool:
    """True for a trajectory of the receding QP (``info["method"]`` starts with "receding")."""
    return str((traj.info or {}).get("method", "")).startswith("receding")


#: (short label, long name) of a run by ``info["method"]``; anything else is offline
_KINDS = {
    "mpc": ("mpc", "receding-horizon MPC"),
    "plan_replay": ("replay", "replayed plan"),
}


def _kind(traj: Trajectory) -> tuple[str, str]:
    """(short label, long name) of the method that made ``traj``."""
    info = traj.info or {}
    if is_online(traj):
        return "online", "online receding QP"
    if "method" not in info:  # made by hand (from_joints): no solver to name
        return "trajectory", "trajectory"
    short, name = _KINDS.get(str(info.get("method")), ("offline", "offline horizon NLP"))
    if info.get("method") == "plan_replay":
        name += f" ({info.get('plan_method', '?')}) on plant {info.get('plant', 'ideal')}"
    return short, name


def _zeta(traj: Trajectory) -> float:
    try:
        return float((traj.info or {}).get("zeta", np.nan))
    except (TypeError, ValueError):
        return float("nan")


def _tilted(traj: Trajectory) -> bool:
    return (traj.info or {}).get("tilt", "quasi-static") not in (False, "none")


def trajectory_styles(trajs: Mapping[str, Trajectory]) -> dict[str, dict[str, Any]]:
    """Line styles: colour per zeta, solid online, dash-dotted MPC, dashed offline, dotted
    without tilting."""
    zetas = sorted({z for z in (_zeta(t) for t in trajs.values()) if np.isfinite(z)})
    styles = {}
    for i, (label, traj) in enumerate(trajs.items()):
        z = _zeta(traj)
        color = _COLORS[(zetas.index(z) if np.isfinite(z) else len(zetas) + i) % len(_COLORS)]
        if not _tilted(traj):
            ls = ":"
        elif (traj.info or {}).get("method") == "mpc":
            ls = "-."
        else:
            ls = "-" if is_online(traj) else "--"
        styles[label] = {"color": color, "linestyle": ls, "linewidth": 1.6 if ls == "-" else 1.8}
    return styles


def _styles(trajs: Mapping[str, Trajectory], styles: Mapping[str, dict] | None) -> dict:
    """The default styles with ``styles``' overrides; ValueError for a label that is not
    plotted or a property matplotlib's lines do not have (named with its label)."""
    out = trajectory_styles(trajs)
    if styles is not None and not isinstance(styles, Mapping):
        raise ValueError(f"styles must map labels to line properties, got {short_repr(styles)}")
    for label, extra in (styles or {}).items():
        if label not in out:  # a typo in a label was ignored without a word
            raise ValueError(f"styles names {label!r}, which is not plotted; labels: {list(out)}")
        try:
            Line2D([], []).set(**extra)
        except (AttributeError, TypeError, ValueError) as err:
            raise ValueError(f"styles[{label!r}]: {err}") from None
        out[label] = {**out[label], **extra}
    return out


def checked_inputs(
    trajs: Mapping[str, Trajectory] | Trajectory, problem: Problem, path: str | Path | None
) -> dict[str, Trajectory]:
    """The trajectories to plot by label, each checked to be a trajectory of ``problem`` (as
    :func:`~ocp_slosh.metrics.evaluate` checks it: the figure draws that problem's start,
    goal and glass), and ``path``'s folder checked, all before anything is drawn."""
    if path is not None:
        figure_path(path)
    if isinstance(trajs, Trajectory):
        trajs = {_default_label(trajs): trajs}
    elif not isinstance(trajs, Mapping):
        raise ValueError(
            "expected an ocp_slosh.Trajectory or a mapping of label -> Trajectory, got "
            f"{type(trajs).__name__}"
        )
    if not trajs:
        raise ValueError("no trajectories to plot")
    for label, traj in trajs.items():
        if not isinstance(traj, Trajectory):
            raise ValueError(
                f"{label!r}: expected an ocp_slosh.Trajectory, got {type(traj).__name__}"
            )
        try:
            traj.check_matches(problem)
        except ValueError as err:
            raise ValueError(f"{label!r}: {err}") from None
    return dict(trajs)


def figure_path(path: str | Path, formats: tuple[str, ...] | None = None) -> Path:
    """``path`` checked for a figure: its folder exists (:func:`writable_path`) and it ends in
    an image format matplotlib writes (``formats``: those allowed, default all of them). A name
    without one was written as ``name.png`` while ``name`` was returned."""
    path = writable_path(path)
    allowed = formats or tuple(sorted(FigureCanvasBase.get_supported_filetypes()))
    suffix = path.suffix.lower().lstrip(".")
    if suffix not in allowed:
        got = f"ends in {path.suffix!r}" if suffix else "has no extension"
        raise ValueError(
            f"figure path {str(path)!r} {got}; expected one of "
            f"{', '.join('.' + f for f in allowed)}"
        )
    return path


def _default_label(traj: Trajectory) -> str:
    z = _zeta(traj)
    kind = _kind(traj)[0]
    return f"{kind} ζ={z:g}" if np.isfinite(z) else kind


def _finish(fig: Figure, path: str | Path | None) -> Path | Figure:
    if path is None:
        return fig
    path = Path(path)
    fig.savefig(path, dpi=110)
    return path


# ---------------------------------------------------------------------------- quantities
def tilt_deg(traj: Trajectory) -> np.ndarray:
    """Angle of the container axis from the vertical [deg], (N+1,)."""
    return np.degrees(np.arccos(np.clip(traj.R[:, 2, 2], -1.0, 1.0)))


def _top_axes(problem: Problem) -> tuple[int, int]:
    """World axes (horizontal, vertical) of the top view: the larger horizontal displacement
    runs left to right."""
    d = np.abs(problem.displacement[:2])
    return (1, 0) if d[1] > d[0] else (0, 1)


def _draw_top_view(ax: Any, trajs: dict[str, Trajectory], problem: Problem, styles: dict) -> None:
    h, v = _top_axes(problem)
    names = "xyz"
    x0, xf = problem.x0, problem.xf
    ax.plot(
        [x0[h], xf[h]],
        [x0[v], xf[v]],
        color="black",
        linewidth=0.8,
        linestyle=(0, (1, 2)),
        label="straight line",
    )
    for label, traj in trajs.items():
        ax.plot(traj.x[:, h], traj.x[:, v], label=label, **styles[label])
    ax.scatter([x0[h]], [x0[v]], marker="o", s=40, color="black", zorder=5, label="start")
    ax.scatter([xf[h]], [xf[v]], marker="*", s=90, color="black", zorder=5, label="goal")
    ax.set_xlabel(f"{names[h]} [m]")
    ax.set_ylabel(f"{names[v]} [m]")
    if (h, v) == (1, 0):  # y to the right, x down: seen from above (z towards the viewer)
        ax.invert_yaxis()
    ax.grid(True, alpha=0.3)


def _legend_below(fig: Figure, ax: Any, ncol: int = 4) -> None:
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(
        handles,
        labels,
        loc="outside lower center",
        ncol=min(ncol, len(labels)),
        fontsize="small",
        frameon=False,
    )


# ---------------------------------------------------------------------------- figures
def plot_paths(
    trajs: Mapping[str, Trajectory] | Trajectory,
    problem: Problem,
    path: str | Path | None = None,
    *,
    styles: Mapping[str, dict] | None = None,
    title: str | None = None,
) -> Path | Figure:
    """Container paths in 3D and in top view, one curve per label (paper Figs. 4 and 6).

    Start (circle), goal (star) and the straight segment between them are marked. The axes
    are scaled to the data (not equal), so that deviations of millimetres stay visible.
    """
    trajs = checked_inputs(trajs, problem, path)
    st = _styles(trajs, styles)
    fig = Figure(figsize=(12, 5.6), layout="constrained")
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    x0, xf = problem.x0, problem.xf
    ax3.plot(
        [x0[0], xf[0]],
        [x0[1], xf[1]],
        [x0[2], xf[2]],
        color="black",
        linewidth=0.8,
        linestyle=(0, (1, 2)),
        label="straight line",
    )
    for label, traj in trajs.items():
        ax3.plot(traj.x[:, 0], traj.x[:, 1], traj.x[:, 2], label=label, **st[label])
    ax3.scatter([x0[0]], [x0[1]], [x0[2]], marker="o", s=40, color="black", label="start")
    ax3.scatter([xf[0]], [xf[1]], [xf[2]], marker="*", s=90, color="black", label="goal")
    ax3.set_xlabel("x [m]")
    ax3.set_ylabel("y [m]")
    ax3.set_zlabel("z [m]")
    ax3.set_title("container path, 3D")
    ax2 = fig.add_subplot(1, 2, 2)
    _draw_top_view(ax2, trajs, problem, st)
    ax2.set_title("container path, top view (axes not to scale)")
    fig.suptitle(
        title or f"Container paths, problem {problem.name}: online (solid), offline (dashed)"
    )
    _legend_below(fig, ax2)
    return _finish(fig, path)


def plot_manipulability(
    trajs: Mapping[str, Trajectory] | Trajectory,
    problem: Problem,
    path: str | Path | None = None,
    *,
    styles: Mapping[str, dict] | None = None,
    title: str | None = None,
) -> Path | Figure:
    """Normalized manipulability m(q)/m_max over time, one curve per label (Figs. 5 and 7)."""
    from .objective import normalized_manipulability

    trajs = checked_inputs(trajs, problem, path)
    st = _styles(trajs, styles)
    fig = Figure(figsize=(9, 5.2), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    for label, traj in trajs.items():
        ax.plot(traj.t, normalized_manipulability(problem, traj.q), label=label, **st[label])
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("normalized manipulability m(q)/m_max [-]")
    ax.set_xlim(0.0, problem.t_f)
    ax.grid(True, alpha=0.3)
    ax.set_title(
        title or f"Normalized manipulability, problem {problem.name} (m_max = {problem.m_max:.4f})"
    )
    _legend_below(fig, ax)
    return _finish(fig, path)


def plot_tilt_and_slosh(
    trajs: Mapping[str, Trajectory] | Trajectory,
    problem: Problem,
    path: str | Path | None = None,
    *,
    styles: Mapping[str, dict] | None = None,
    hold: float = HOLD,
    title: str | None = None,
) -> Path | Figure:
    """Tilt of the container axis from the vertical (top) and liquid surface angle relative
    to the container (bottom, :func:`ocp_slosh.liquid.simulate_slosh` with a ``hold`` [s] at
    rest after arrival, shaded), over time, one curve per label."""
    from .liquid import simulate_slosh

    trajs = checked_inputs(trajs, problem, path)
    st = _styles(trajs, styles)
    fig = Figure(figsize=(9, 7), layout="constrained")
    ax1 = fig.add_subplot(2, 1, 1)
    ax2 = fig.add_subplot(2, 1, 2, sharex=ax1)
    for label, traj in trajs.items():
        ax1.plot(traj.t, tilt_deg(traj), label=label, **st[label])
        slosh = simulate_slosh(traj.t, traj.x, traj.R, problem.container, hold=hold)
        ax2.plot(slosh.t, slosh.angle_deg, label=label, **st[label])
    for ax in (ax1, ax2):
        ax.axvspan(
            problem.t_f, problem.t_f + hold, color="0.85", alpha=0.5, linewidth=0, label="_hold"
        )
        ax.grid(True, alpha=0.3)
    ax1.set_ylabel("container tilt from vertical [deg]")
    ax1.set_title("tilt of the container axis (shaded: at rest after arrival)")
    ax2.set_ylabel("surface angle rel. container [deg]")
    ax2.set_xlabel("time t [s]")
    ax2.set_xlim(0.0, problem.t_f + hold)
    ax2.set_title(
        f"liquid surface angle relative to the container (first mode, "
        f"{problem.container.natural_frequency_hz:.2f} Hz; {hold:g} s hold)"
    )
    fig.suptitle(title or f"Tilt and slosh, problem {problem.name}")
    _legend_below(fig, ax1)
    return _finish(fig, path)


def plot_summary(
    traj: Trajectory,
    problem: Problem,
    path: str | Path | None = None,
    *,
    metrics: Any = None,
    hold: float = HOLD,
    title: str | None = None,
) -> Path | Figure:
    """One run at a glance: top-view path, manipulability, tilt and surface angle, and joint
    velocities normalized by their limits. ``metrics`` (from :func:`ocp_slosh.metrics.evaluate`)
    is computed when not given; a few of them go into the title."""
    from .metrics import evaluate

    checked_inputs(traj, problem, path)
    if metrics is None:
        metrics = evaluate(traj, problem, hold=hold)
    else:  # another run's metrics went into the title without a word
        from .objective import shared_objective  # noqa: PLC0415

        own = shared_objective(problem, traj.q, traj.u)
        if not np.isclose(getattr(metrics, "objective", np.nan), own, rtol=1e-9, atol=1e-12):
            raise ValueError(
                f"metrics are not this trajectory's: their objective is "
                f"{getattr(metrics, 'objective', None)!r}, the trajectory's {own!r} (pass "
                "evaluate(traj, problem), or leave metrics out)"
            )
    label = _default_label(traj)
    st = {label: {"color": "tab:blue", "linewidth": 1.6}}
    fig = Figure(figsize=(12, 8.5), layout="constrained")
    axs = fig.subplots(2, 2)

    ax = axs[0, 0]
    _draw_top_view(ax, {label: traj}, problem, st)
    ax.set_title("container path, top view (axes not to scale)")
    ax.legend(fontsize="small", loc="best")
    _summary_manipulability(axs[0, 1], traj, problem, metrics, label)
    _summary_tilt_and_slosh(axs[1, 0], traj, problem, metrics, hold)
    _summary_joint_velocities(axs[1, 1], traj, problem)
    fig.suptitle(_summary_title(traj, problem, metrics, title))
    return _finish(fig, path)


def _summary_manipulability(
    ax: Any, traj: Trajectory, problem: Problem, metrics: Any, label: str
) -> None:
    from .objective import normalized_manipulability

    ax.plot(traj.t, normalized_manipulability(problem, traj.q), color="tab:blue", label=label)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("m(q)/m_max [-]")
    ax.set_xlim(0.0, problem.t_f)
    ax.set_title(
        f"normalized manipulability (mean {metrics.mean_manipulability:.3f}, "
        f"min {metrics.min_manipulability:.3f})"
    )
    ax.grid(True, alpha=0.3)


def _summary_tilt_and_slosh(
    ax: Any, traj: Trajectory, problem: Problem, metrics: Any, hold: float
) -> None:
    from .liquid import simulate_slosh

    slosh = simulate_slosh(traj.t, traj.x, traj.R, problem.container, hold=hold)
    ax.plot(traj.t, tilt_deg(traj), color="tab:green", label="container tilt from vertical")
    ax.plot(slosh.t, slosh.angle_deg, color="tab:red", label="surface angle rel. container")
    ax.axvspan(problem.t_f, problem.t_f + hold, color="0.85", alpha=0.5, linewidth=0)
    ax.set_xlim(0.0, problem.t_f + hold)
    ax.set_xlabel("time t [s] (shaded: at rest after arrival)")
    ax.set_ylabel("angle [deg]")
    ax.set_title(
        f"tilt and slosh (max slosh {metrics.max_slosh_deg:.2f} deg, "
        f"residual {metrics.residual_slosh_deg:.2f} deg)"
    )
    ax.legend(fontsize="small", loc="best")
    ax.grid(True, alpha=0.3)


def _summary_joint_velocities(ax: Any, traj: Trajectory, problem: Problem) -> None:
    ratio = traj.u / problem.robot.velocity_limit
    for i in range(ratio.shape[1]):
        ax.step(traj.t[:-1], ratio[:, i], where="post", linewidth=1.2, label=f"joint {i + 1}")
    for level in (-1.0, 1.0):
        ax.axhline(level, color="black", linewidth=0.8, linestyle="--")
    ax.set_xlim(0.0, problem.t_f)
    ax.set_ylim(-1.1, 1.1)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("u / u_max [-]")
    ax.set_title("joint velocities normalized by their limits (dashed: limits)")
    ax.legend(fontsize="x-small", ncol=4, loc="lower left")
    ax.grid(True, alpha=0.3)


def _summary_title(traj: Trajectory, problem: Problem, metrics: Any, title: str | None) -> str:
    """The given title, else the run's kind, settings and status; then the arrival error,
    path deviation and worst constraint family."""
    info = traj.info or {}
    kind = _kind(traj)[1]
    judged = getattr(metrics, "judged_with", None) or {}  # the set the status refers to
    zeta, tilt = judged.get("zeta", _zeta(traj)), judged.get("tilt", info.get("tilt", "?"))
    unrecorded = " (not recorded)" if "zeta" not in info else ""
    head = title or (
        f"Problem {problem.name}: {kind}, judged at ζ = {zeta:g} m{unrecorded}, "
        f"tilt {tilt}, status {metrics.status}"
    )
    worst = (
        f"worst: {metrics.worst_family} {metrics.worst_violation:.2g} {UNITS[metrics.worst_family]}"
        if metrics.worst_family and metrics.worst_violation > 0
        else "every constraint family met"
    )
    return (
        f"{head}\narrival error {metrics.arrival_error_mm:.2f} mm, path deviation "
        f"{metrics.path_deviation_mm:.1f} mm, {worst}"
    )
