"""The run and sweep figures say what they show: notes name the controller and the limit,
the 3-D zoom contains the largest error, Fig. 11 has the paper's goal, sweep axes go
logarithmic where outliers stretch them, and the render's path camera sees the whole path.

Runs are synthetic :class:`RunLog` s with hand-placed errors (the figures only draw
them); each figure is caught before it is saved and inspected through matplotlib.
"""

import numpy as np
import pytest

from psta.analysis import figures
from psta.sim.runner import RunLog
from psta.sweep.summary import _log_scale


def _log(t, p, ref_p, thrust=None, moment=None) -> RunLog:
    n = len(t)
    z3 = np.zeros((n, 3))
    thrust = np.full(n, 38.0) if thrust is None else thrust
    moment = z3 if moment is None else moment
    return RunLog(t=t, p=p, v=z3, R=np.broadcast_to(np.eye(3), (n, 3, 3)).copy(), w=z3,
                  ref_p=ref_p, ref_v=z3, ref_yaw=np.zeros(n), cmd_thrust=thrust,
                  cmd_moment=moment, thrust=thrust, moment=moment, flags=np.zeros(n, int))


def _circle(t, r=1.0):
    return np.stack([r * np.cos(0.6 * t), r * np.sin(0.6 * t), np.zeros_like(t)], axis=1)


@pytest.fixture
def caught(monkeypatch):
    """The figures drawn, instead of being saved."""
    figs = []
    monkeypatch.setattr(figures, "_save", lambda fig, path: figs.append(fig))
    yield figs
    import matplotlib.pyplot as plt

    plt.close("all")


CTX = figures.FigureContext(window=(2.0, 10.0), thrust_limits=(-40.0, 40.0),
                            moment_limits=(2.0, 2.0, 2.0))


def test_fig6_notes_name_the_controller_and_the_signed_limit(caught):
    # GIVEN psta with a start-up moment spike of -108 N m (t < 0.5 s), smc without,
    # and the wrench model's thrust limits -40 / 40 N
    t = np.linspace(0, 10, 1001)
    ref = _circle(t)
    spike = np.zeros((len(t), 3))
    spike[10, 0] = -108.0
    logs = {"psta": _log(t, ref, ref, moment=spike), "smc": _log(t, ref, ref)}
    # WHEN Fig. 6 is drawn
    figures.fig_inputs(logs, "unused.png", ctx=CTX)
    ax = caught[0].axes
    # THEN the M_u,1 note names psta and its value; smc is not named
    note = ax[1].get_title(loc="left")
    assert note.startswith("psta off scale down to -108 N m") and "smc" not in note
    # AND the thrust note says the -40 N limit is the LOWER one, of the wrench model
    thrust_note = ax[0].get_title(loc="left")
    assert "lower limit (the wrench model's symmetric saturation) -40 N off scale" in thrust_note
    assert "upper limit" not in thrust_note  # 40 N is near 38 N: drawn, not off scale


def test_fig6_thrust_floor_of_a_rotor_vehicle_is_a_plain_lower_limit(caught):
    t = np.linspace(0, 10, 1001)
    ref = _circle(t)
    ctx = CTX._replace(thrust_limits=(0.0, 24.0))
    figures.fig_inputs({"psta": _log(t, ref, ref, thrust=np.full(len(t), 7.0))}, "u.png",
                       ctx=ctx)
    # GIVEN a hover at 7 N, far from the 0 N floor and the 24 N maximum of a rotor vehicle
    assert caught[0].axes[0].get_title(loc="left") == \
        "lower limit 0 N, upper limit 24 N off scale"


def test_fig3d_zooms_on_the_largest_error_in_the_window(caught):
    # GIVEN two controllers on a 1 m circle: smc 50 mm off at t = 6 s, psta 5 mm off
    t = np.linspace(0, 12, 1201)
    ref = _circle(t)
    bump = np.exp(-((t - 6.0) / 0.3) ** 2)[:, None] * np.array([0.0, 0.0, 1.0])
    logs = {"psta": _log(t, ref + 0.005 * bump, ref), "smc": _log(t, ref + 0.05 * bump, ref)}
    figures.fig_3d(logs, "u.png", ctx=CTX)
    whole, zoom = caught[0].axes[:2]
    # THEN the zoom is a cube centred on the reference at t = 6 s, of half-width 1.5 x 50 mm
    k = int(np.argmin(np.abs(t - 6.0)))
    for lim, centre in zip((zoom.get_xlim(), zoom.get_ylim(), zoom.get_zlim()), ref[k],
                           strict=True):
        assert lim == pytest.approx((centre - 0.075, centre + 0.075), abs=2e-3)
    assert "smc at t = 6 s" in zoom.get_title()
    # AND the legend gives each controller's largest error in the window
    labels = [x.get_text() for x in zoom.get_legend().get_texts()]
    assert "psta: max |p - p_d| 5 mm" in labels and "smc: max |p - p_d| 50 mm" in labels
    # AND the left panel still shows the whole circle
    assert whole.get_xlim()[1] - whole.get_xlim()[0] > 1.9


def test_fig11_draws_the_goal_line(caught):
    t = np.linspace(0, 12, 121)
    ref = _circle(t)
    figures.fig_error({"psta": _log(t, ref + 0.003, ref)}, "u.png", ctx=CTX)
    ax = caught[0].axes[0]
    goal = [ln for ln in ax.get_lines() if "goal" in (ln.get_label() or "")]
    assert len(goal) == 1 and np.allclose(goal[0].get_ydata(), 0.009)
    assert goal[0].get_label() == "paper's goal: below 9 mm"


@pytest.mark.parametrize(("ok", "other", "log"), [
    ([np.full(40, 83.0) + np.arange(40)], [np.array([1750.0])], True),  # lost-track outliers
    ([np.linspace(15.0, 45.0, 30)], [], False),  # tilt: a factor of 3, linear
    ([np.linspace(1.0, 150.0, 30)], [], True),  # a span of more than 100
    ([np.linspace(-1.0, 1.0, 30)], [np.array([500.0])], False),  # not all positive
    ([], [np.array([2.0, 3.0])], False),  # no ok values: the median of the others
])
def test_sweep_axis_goes_logarithmic_where_outliers_stretch_it(ok, other, log):
    assert _log_scale(ok, other) is log


def test_path_camera_sees_the_whole_path():
    # GIVEN the manipulator's model and an ellipse 3 m wide, 1.2 m high
    pytest.importorskip("mujoco")
    from psta.experiments.plants import make_plant
    from psta.scenarios.loader import load_scenario
    from psta.vehicles import render

    plant, _ = make_plant(load_scenario("manipulator-ellipse"))
    s = np.linspace(0, 2 * np.pi, 200)
    path = np.stack([1.5 * np.cos(s), 1.0 + 1.5 * np.sin(s), 1.6 - 0.6 * np.sin(s)], axis=1)
    cam = render.path_camera(plant.model, path)
    # WHEN the last pose is rendered with the whole path as its trail
    R = np.broadcast_to(np.eye(3), (1, 3, 3))
    qpos = render.replay_qpos(plant, path[-1:], R, None, np.zeros(1))
    frame = render.render_frames(plant.model, qpos, width=320, height=240, camera=cam,
                                 trails=[path])[0].astype(int)
    # THEN the trail (red) is in the frame, spread over it, and touches no border
    red = (frame[..., 0] > 150) & (frame[..., 1] < 80) & (frame[..., 2] < 80)
    rows, cols = np.nonzero(red)
    assert red.sum() > 200
    assert rows.min() > 0 and cols.min() > 0 and rows.max() < 239 and cols.max() < 319
    assert cols.max() - cols.min() > 100  # the ellipse, not a dot


def test_sweep_figure_shows_failures_apart(tmp_path, monkeypatch):
    # GIVEN 20 ok rollouts of psta (RMSE 80-99 mm), one lost-track at 1.75 m and two that
    # raised (no metrics); smc all ok
    pa = pytest.importorskip("pyarrow")
    import matplotlib.pyplot as plt

    from psta.sweep import summary

    rows = [("psta", "ok", 0.080 + 0.001 * i) for i in range(20)]
    rows += [("psta", "lost-track", 1.75), ("psta", "failed", float("nan")),
             ("psta", "failed", float("nan"))]
    rows += [("smc", "ok", 0.2 + 0.01 * i) for i in range(10)]
    cols = {"controller": [r[0] for r in rows], "status": [r[1] for r in rows]}
    for metric, *_ in summary.SUMMARY_METRICS:
        cols[metric] = [r[2] for r in rows]
    shown = []
    monkeypatch.setattr(plt, "close", lambda fig: shown.append(fig))
    # WHEN the summary figure is drawn
    summary.figure(pa.table(cols), ["psta", "smc"], tmp_path / "s.png")
    ax = shown[0].axes[0]  # pos RMSE
    # THEN the tick label counts what is not in the violin, the axis is logarithmic,
    # and the lost-track rollout is a red cross at 1750 mm, apart from the ok dots
    assert [t.get_text() for t in ax.get_xticklabels()] == ["psta\n(1 not ok, 2 failed)", "smc"]
    assert ax.get_yscale() == "log" and "(log scale)" in ax.get_title()
    crosses = [ln for ln in ax.get_lines() if ln.get_marker() == "x" and len(ln.get_ydata())]
    assert len(crosses) == 1 and np.allclose(crosses[0].get_ydata(), [1750.0])
    assert crosses[0].get_xdata()[0] > 1.1  # beside psta's violin at x = 1
    monkeypatch.undo()
    plt.close("all")
