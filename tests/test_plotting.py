"""Figures: written as PNG without a display, with the curves their titles promise (issue 6)."""

from __future__ import annotations

import copy
from pathlib import Path

import matplotlib
import numpy as np
import pinocchio as pin
import pytest
from matplotlib.figure import Figure
from matplotlib.image import imread
from pinocchio_oracle import pin_manipulability

import ocp_slosh as osl
from ocp_slosh import plotting

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _offline_like(traj: osl.Trajectory) -> osl.Trajectory:
    """A copy labelled as an offline result (the plots only read ``info``)."""
    out = copy.deepcopy(traj)
    out.info = {**out.info, "method": "horizon_nlp"}
    return out


@pytest.fixture(scope="module")
def runs(problem_a, rollouts) -> dict[str, osl.Trajectory]:
    trajs = {}
    for z in (0.0, 0.1, 0.3, 0.5):
        trajs[f"online ζ={z:g}"] = rollouts.get(problem_a, z)
        trajs[f"offline ζ={z:g}"] = _offline_like(rollouts.get(problem_a, z))
    return trajs


@pytest.fixture(scope="module")
def no_tilt(problem_a, rollouts) -> osl.Trajectory:
    return rollouts.get(problem_a, 0.5, tilt=False)


def _check_png(path: Path) -> None:
    assert path.is_file()
    assert path.read_bytes()[:8] == PNG_MAGIC
    assert path.stat().st_size > 10_000
    img = imread(path)
    assert img.ndim == 3 and img.shape[0] > 300 and img.shape[1] > 300
    assert float(np.std(img[..., :3])) > 0.01  # not a blank canvas


def _curves(ax) -> list:
    return [ln for ln in ax.get_lines() if not ln.get_label().startswith("_")]


def test_backend_stays_agg_and_no_pyplot_figure_is_left(runs, problem_a, tmp_path) -> None:
    before = matplotlib.get_backend()
    plotting.plot_manipulability(runs, problem_a, tmp_path / "m.png")
    assert matplotlib.get_backend().lower() == before.lower() == "agg"
    import matplotlib.pyplot as plt

    assert plt.get_fignums() == []


def test_plot_paths_writes_png_with_one_curve_per_label(runs, problem_a, tmp_path) -> None:
    path = plotting.plot_paths(runs, problem_a, tmp_path / "paths.png")
    assert path == tmp_path / "paths.png"
    _check_png(path)
    fig = plotting.plot_paths(runs, problem_a)
    assert isinstance(fig, Figure)
    ax3, ax2 = fig.axes[:2]
    assert ax3.name == "3d"
    # one curve per trajectory plus the straight line, in both views
    assert len(ax3.get_lines()) == len(runs) + 1
    assert len(ax2.get_lines()) == len(runs) + 1
    # start and goal markers: where forward kinematics (Pinocchio) puts the container
    data = problem_a.robot.model.createData()
    pin.framesForwardKinematics(problem_a.robot.model, data, problem_a.q0)
    x0 = data.oMf[problem_a.robot.model.getFrameId("glass")].translation
    xf = x0 + np.array([0.0, 0.5, 0.0])  # scenario A: 0.5 m along +y
    offsets = np.vstack([c.get_offsets() for c in ax2.collections])
    assert np.allclose(offsets, [[x0[1], x0[0]], [xf[1], xf[0]]], atol=1e-9)  # (y, x): top view
    # the top view shows each path as (y, x), x pointing down (seen from above)
    line = {ln.get_label(): ln for ln in ax2.get_lines()}["online ζ=0.3"]
    assert np.allclose(line.get_xdata(), runs["online ζ=0.3"].x[:, 1])
    assert np.allclose(line.get_ydata(), runs["online ζ=0.3"].x[:, 0])
    assert ax2.yaxis_inverted()
    assert ax2.get_xlabel() == "y [m]" and ax2.get_ylabel() == "x [m]"


def test_styles_colour_per_zeta_solid_online_dashed_offline(runs, no_tilt) -> None:
    styles = plotting.trajectory_styles({**runs, "no tilt": no_tilt})
    colours = {lab: st["color"] for lab, st in styles.items()}
    assert len({colours[f"online ζ={z:g}"] for z in (0, 0.1, 0.3, 0.5)}) == 4
    for z in (0, 0.1, 0.3, 0.5):
        assert colours[f"online ζ={z:g}"] == colours[f"offline ζ={z:g}"]
        assert styles[f"online ζ={z:g}"]["linestyle"] == "-"
        assert styles[f"offline ζ={z:g}"]["linestyle"] == "--"
    assert styles["no tilt"]["linestyle"] == ":"
    assert colours["no tilt"] == colours["online ζ=0.5"]


def test_plot_manipulability_curves_are_normalized_manipulability(
    runs, problem_a, tmp_path
) -> None:
    _check_png(plotting.plot_manipulability(runs, problem_a, tmp_path / "m.png"))
    fig = plotting.plot_manipulability(runs, problem_a)
    (ax,) = fig.axes
    lines = _curves(ax)
    assert len(lines) == len(runs)
    assert "[s]" in ax.get_xlabel()
    traj = runs["online ζ=0.1"]
    line = {ln.get_label(): ln for ln in lines}["online ζ=0.1"]
    expected = pin_manipulability(problem_a, traj.q) / problem_a.m_max
    assert np.allclose(line.get_xdata(), np.arange(problem_a.N + 1) * 0.01)
    assert np.allclose(line.get_ydata(), expected, rtol=1e-6)


def test_plot_tilt_and_slosh(runs, no_tilt, problem_a, tmp_path) -> None:
    trajs = {"online ζ=0.5": runs["online ζ=0.5"], "online ζ=0.5 no tilt": no_tilt}
    _check_png(plotting.plot_tilt_and_slosh(trajs, problem_a, tmp_path / "ts.png"))
    fig = plotting.plot_tilt_and_slosh(trajs, problem_a)
    ax_tilt, ax_slosh = fig.axes
    assert len(_curves(ax_tilt)) == 2 and len(_curves(ax_slosh)) == 2
    assert "[deg]" in ax_tilt.get_ylabel() and "[deg]" in ax_slosh.get_ylabel()
    tilt = {ln.get_label(): ln for ln in _curves(ax_tilt)}
    slosh = {ln.get_label(): ln for ln in _curves(ax_slosh)}
    # tilt = angle between the container axis R e_z and the vertical
    axis = runs["online ζ=0.5"].R @ np.array([0.0, 0.0, 1.0])
    expected = np.degrees(np.arccos(np.clip(axis @ np.array([0.0, 0.0, 1.0]), -1, 1)))
    assert np.allclose(tilt["online ζ=0.5"].get_ydata(), expected)
    assert np.max(tilt["online ζ=0.5 no tilt"].get_ydata()) < 0.5  # stays upright
    # tilting the glass with its acceleration keeps the liquid surface much flatter in motion
    t = slosh["online ζ=0.5"].get_xdata()
    assert t[-1] == pytest.approx(problem_a.t_f + 1.0, abs=1e-6)  # 1 s hold after arrival
    moving = t <= problem_a.t_f
    tilted = np.max(slosh["online ζ=0.5"].get_ydata()[moving])
    upright = np.max(slosh["online ζ=0.5 no tilt"].get_ydata()[moving])
    assert tilted < 0.5 * upright


def test_plot_summary_shows_the_run(runs, problem_a, tmp_path) -> None:
    traj = runs["online ζ=0.3"]
    _check_png(plotting.plot_summary(traj, problem_a, tmp_path / "summary.png"))
    fig = plotting.plot_summary(traj, problem_a)
    axes = [ax for ax in fig.axes if ax.get_lines()]
    assert len(axes) == 4
    top, manip, angles, joints = axes
    assert len(_curves(top)) == 2  # path and straight line
    assert len(_curves(manip)) == 1
    assert len(_curves(angles)) == 2  # tilt and surface angle
    assert len(joints.get_lines()) == 7 + 2  # seven joints, two limit lines
    ratio = traj.u / np.radians([98, 98, 100, 130, 140, 180, 180])  # datasheet limits
    for i, line in enumerate(joints.get_lines()[:7]):
        assert np.allclose(line.get_ydata(), ratio[:, i], rtol=1e-3)
    assert "ζ = 0.3" in fig.get_suptitle()
    # its own metrics are taken; another run's went into the title without a word
    plotting.plot_summary(traj, problem_a, metrics=osl.evaluate(traj, problem_a))
    with pytest.raises(ValueError, match="metrics are not this trajectory's"):
        plotting.plot_summary(traj, problem_a, metrics=osl.evaluate(runs["online ζ=0"], problem_a))


def test_single_trajectory_and_empty_input(runs, problem_a) -> None:
    fig = plotting.plot_paths(runs["online ζ=0"], problem_a)
    assert len(fig.axes[1].get_lines()) == 2
    with pytest.raises(ValueError, match="no trajectories"):
        plotting.plot_manipulability({}, problem_a)


def test_every_figure_checks_its_inputs_before_drawing(runs, problem_a, problem_b, tmp_path):
    """A's run plotted against B drew B's start and goal (and B's glass for the torques); a
    list, a missing folder and a mistyped style failed deep in matplotlib or PIL, or (a
    style's label) were ignored. Each is now refused by name, as evaluate refuses them."""
    from ocp_slosh.plot_tracking import plot_tracking  # noqa: PLC0415

    traj = runs["online ζ=0.3"]
    figures = (
        plotting.plot_paths,
        plotting.plot_manipulability,
        plotting.plot_tilt_and_slosh,
        plotting.plot_summary,
        plot_tracking,
    )
    for plot in figures:
        with pytest.raises(ValueError, match="does not fit|goal|start"):
            plot(traj, problem_b)
        with pytest.raises(ValueError, match="the folder .*nofolder' does not exist"):
            plot(traj, problem_a, tmp_path / "nofolder" / "x.png")
        # matplotlib wrote "x.png" where the name had no format, and "x" was returned
        with pytest.raises(ValueError, match=r"figure path .*/x' has no extension; expected"):
            plot(traj, problem_a, tmp_path / "x")
    with pytest.raises(ValueError, match="a mapping of label -> Trajectory, got list"):
        plotting.plot_paths([traj], problem_a)
    with pytest.raises(ValueError, match=r"styles names 'online z=0.3', which is not plotted"):
        plotting.plot_paths(runs, problem_a, styles={"online z=0.3": {"color": "k"}})
    with pytest.raises(ValueError, match=r"styles\['online ζ=0.3'\]: .*colour"):
        plotting.plot_paths(runs, problem_a, styles={"online ζ=0.3": {"colour": "k"}})
    assert not list(tmp_path.iterdir())


def test_a_hand_made_trajectory_is_titled_by_the_set_it_is_judged_on(runs, problem_a) -> None:
    """Without ``info`` the summary called the run an "online receding QP" at "ζ = nan m",
    while evaluate judged it at ζ = 0: the title names what the status refers to."""
    made = osl.Trajectory.from_joints(problem_a.robot, problem_a.grid.t, runs["online ζ=0.3"].q)
    title = plotting.plot_summary(made, problem_a).get_suptitle()
    assert "trajectory, judged at ζ = 0 m (not recorded)" in title and "nan" not in title
    assert osl.evaluate(made, problem_a).judged_with["zeta"] == 0.0
    assert osl.evaluate(made, problem_a, zeta=0.3).judged_with["zeta"] == 0.3


def test_stick_figure_follows_the_datasheet_geometry(problem_a) -> None:
    from ocp_slosh.animation import stick_points

    pts = stick_points(problem_a.robot, np.zeros(7))  # arm straight up
    assert np.allclose(pts[:, :2], 0.0, atol=1e-12)
    # base-shoulder 0.340 m, shoulder-elbow 0.400 m, elbow-wrist 0.400 m, wrist-flange
    # 0.126 m, then the glass 0.10 m above the flange
    z = pts[:, 2]
    for height in (0.340, 0.740, 1.140):
        assert np.min(np.abs(z - height)) < 1e-9
    assert z[-2] == pytest.approx(1.266) and z[-1] == pytest.approx(1.366)


def test_animation_writes_a_gif(problem_a, rollouts, tmp_path) -> None:
    from PIL import Image

    from ocp_slosh.animation import animate

    path = animate(rollouts.get(problem_a, 0.3), problem_a, tmp_path / "a.gif", fps=5, dpi=50)
    with Image.open(path) as im:
        assert im.format == "GIF"
        assert im.n_frames == round(5 * (problem_a.t_f + 1.0)) + 1  # motion, then 1 s hold
    # refused before any frame: another problem's trajectory (its arm was drawn with these
    # joints), a format the GIF writer cannot write (after rendering), bad numbers
    traj = rollouts.get(problem_a, 0.3)
    other = osl.Problem(problem_a.robot, problem_a.q0, [0.0, -0.5, 0.0], t_f=2.0, dt=0.01)
    with pytest.raises(ValueError, match="goal"):
        animate(traj, other, tmp_path / "b.gif")
    with pytest.raises(ValueError, match=r"b.mp4' ends in '.mp4'; expected one of .gif$"):
        animate(traj, problem_a, tmp_path / "b.mp4")
    for bad, match in (
        ({"fps": float("nan")}, "fps"),
        ({"dpi": 0}, "dpi must be a finite number > 0, got 0"),
        ({"glass_scale": -1}, "glass_scale"),
    ):
        with pytest.raises(ValueError, match=match):
            animate(traj, problem_a, tmp_path / "b.gif", **bad)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.gif"]
