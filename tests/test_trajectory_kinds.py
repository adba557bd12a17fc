"""Trajectory kinds helix, minimum_snap and csv, and the yaw profiles of every kind.

Oracles: closed forms (helix, circle headings), automatic differentiation
(``jax.jacfwd`` of p, v, a and yaw against the returned v, a, j and yaw rate),
the polynomial pieces themselves (left and right limits at the knots), the
integral of squared snap (minimum snap against admissible competitors), and
samples of a known circle (csv).
"""

from pathlib import Path

import jax
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from psta.analysis.metrics import tracking_metrics
from psta.experiments.assembly import build_run, fly
from psta.scenarios import minimum_snap as ms
from psta.scenarios import piecewise as pw
from psta.scenarios import trajectories as tj
from psta.scenarios import trajectory_file as tf
from psta.scenarios import yaw_profiles as yp
from psta.scenarios.loader import load_scenario
from psta.schema import SchemaError
from psta.sim.runner import run_status

RNG = np.random.default_rng(7)
EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
WAYPOINTS = [[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [1.0, 1.0, 2.0], [0.0, 2.0, 1.0], [-1, 1, 1.5]]
DURATIONS = [1.0, 2.0, 1.5, 3.0]
F, R = 0.2, 1.0  # the circle the csv tests sample
W = 2 * np.pi * F


def circle_samples(dt=0.05, t_end=10.0, yaw=True) -> tf.Samples:
    t = np.arange(0.0, t_end + 1e-9, dt)
    p = np.stack([R * np.cos(W * t), R * np.sin(W * t), np.ones_like(t)], axis=1)
    psi = np.angle(np.exp(1j * (W * t + np.pi / 2))) if yaw else None  # wrapped, as a log has it
    return tf.Samples(t, p, psi)


KINDS = {
    "helix": (tj.helix([0.5, -0.2, 1.0], 1.3, 0.3, -0.4, 0.2), (0.0, 8.0)),
    "minimum_snap": (tj.minimum_snap(WAYPOINTS, DURATIONS), (-0.5, 8.0)),
    "csv-degree5": (tj.sampled(circle_samples(0.25, 4.0)), (-0.5, 4.5)),
    "csv-degree3": (tj.sampled(tf.Samples(np.array([0.0, 0.7, 1.5, 2.0]), np.array(
        [[0, 0, 1], [1, 0, 1.2], [1, 1, 1], [0, 1, 0.8]], float), None)), (-0.5, 2.5)),
    "csv-degree1": (tj.sampled(tf.Samples(np.array([0.0, 1.0]), np.array(
        [[0, 0, 1], [1, 2, 3]], float), None)), (-0.5, 1.5)),
    "minimum_snap-velocity-warped": (tj.time_warp(yp.facing_velocity(
        tj.minimum_snap(WAYPOINTS, DURATIONS), 0.0, sum(DURATIONS), None), 1.0, 2.0), (0, 12)),
    "helix-velocity-warped": (tj.time_warp(yp.facing_velocity(
        tj.helix([0, 0, 1], 1.0, 0.25, 0.1), 0.0, 0.0, 4.0), 0.5, 1.5), (0.0, 30.0)),
    "circle-rate-warped": (tj.time_warp(yp.with_yaw_rate(
        tj.circle([0, 0, 1], 1.0, 0.2), 0.3, -0.7), 1.0, 2.0), (0.0, 10.0)),
}


def rel_close(x, y, rtol=1e-6):
    x, y = np.asarray(x), np.asarray(y)
    scale = max(np.abs(y).max(), 1e-3)
    return np.abs(x - y).max() <= rtol * scale


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_derivatives_are_those_of_the_position(kind):
    """GIVEN a trajectory of a new kind (or with a yaw profile and the start-up warp)
    WHEN it is differentiated by jax.jacfwd at 200 random times (before, inside, after)
    THEN v, a, j are the derivatives of p, v, a and yaw_rate that of yaw, to 1e-6 relative."""
    tr, (t0, t1) = KINDS[kind]
    ts = np.sort(RNG.uniform(t0, t1, 200))
    ref = jax.jit(jax.vmap(tr))(ts)
    for x, dx in (("p", "v"), ("v", "a"), ("a", "j"), ("yaw", "yaw_rate")):
        d = jax.jit(jax.vmap(jax.jacfwd(lambda t, x=x: getattr(tr(t), x))))(ts)
        assert rel_close(d, getattr(ref, dx)), (kind, x)
    assert ref.p.dtype == np.float64


def test_helix_closed_form():
    """GIVEN a helix (center c, radius r, frequency f, climb rate zdot < 0)
    WHEN evaluated at random times
    THEN p = c + (r cos wt, r sin wt, zdot t) and its analytic v, a, j."""
    c, r, f, zd = np.array([0.5, -0.2, 1.0]), 1.3, 0.3, -0.4
    tr, w = KINDS["helix"][0], 2 * np.pi * f
    ts = RNG.uniform(0.0, 20.0, 50)
    out = jax.vmap(tr)(ts)
    cs, sn = np.cos(w * ts), np.sin(w * ts)
    z = np.zeros_like(ts)
    assert np.allclose(out.p, c + np.stack([r * cs, r * sn, zd * ts], 1), atol=1e-12)
    assert np.allclose(out.v, np.stack([-r * w * sn, r * w * cs, zd + z], 1), atol=1e-12)
    assert np.allclose(out.a, -r * w**2 * np.stack([cs, sn, z], 1), atol=1e-12)
    assert np.allclose(out.j, r * w**3 * np.stack([sn, -cs, z], 1), atol=1e-12)
    assert np.allclose(out.yaw, 0.2) and np.allclose(out.yaw_rate, 0.0)


# --- minimum snap -----------------------------------------------------------------------------

def test_minimum_snap_interpolates_rests_and_holds():
    """GIVEN a minimum-snap trajectory through 5 waypoints with 4 durations
    WHEN evaluated at the waypoint times, the ends and after the end
    THEN it is at each waypoint at its time, v = a = j = 0 at both ends, and it holds the
    last point at rest afterwards (and the first before the start)."""
    tr = KINDS["minimum_snap"][0]
    knots = np.concatenate([[0.0], np.cumsum(DURATIONS)])
    out = jax.vmap(tr)(knots)
    assert np.allclose(out.p, WAYPOINTS, atol=1e-12)
    for t in (0.0, knots[-1], knots[-1] + 3.0, -1.0):
        r = tr(t)
        assert np.allclose(np.stack([r.v, r.a, r.j]), 0.0, atol=1e-10), t
    assert np.allclose(tr(knots[-1] + 5.0).p, WAYPOINTS[-1]) and np.allclose(tr(-1.0).p,
                                                                              WAYPOINTS[0])


def test_minimum_snap_is_c6_at_interior_waypoints():
    """GIVEN the minimum-snap pieces
    WHEN the left and right limits of derivatives 1..7 are taken at each interior waypoint
    THEN derivatives 1..6 agree (to 1e-8 of their size) and the 7th jumps (it is not C7:
    the Euler-Lagrange conditions stop at 6)."""
    pp = ms.minimum_snap_pp(WAYPOINTS, DURATIONS)
    jumps = {}
    for n in range(1, 8):
        dc = pp.derivative_coeffs(n)
        left, right = dc[:-1].sum(axis=1), dc[1:, 0]  # u = 1 of piece i - 1, u = 0 of piece i
        scale = np.abs(dc).sum(axis=1).max()
        jumps[n] = np.abs(left - right).max() / scale
    assert all(jumps[n] < 1e-8 for n in range(1, 7)), jumps
    assert jumps[7] > 1e-3, jumps


def _eval_np(pp: pw.PiecewisePoly, n: int, t: np.ndarray) -> np.ndarray:
    """NumPy n-th derivative of a PiecewisePoly at times inside its span."""
    dc = pp.derivative_coeffs(n)
    i = np.clip(np.searchsorted(pp.breaks, t, side="right") - 1, 0, len(dc) - 1)
    u = (t - pp.breaks[i]) / np.diff(pp.breaks)[i]
    return np.einsum("nkd,nk->nd", dc[i], u[:, None] ** np.arange(dc.shape[1]))


def snap_cost(pp: pw.PiecewisePoly, bump=None) -> float:
    """int |p''''(t) + bump''''(t)|^2 dt by Gauss-Legendre (exact for these polynomials)."""
    edges = np.unique(np.concatenate([pp.breaks, [] if bump is None else bump[1]]))
    x, w = np.polynomial.legendre.leggauss(10)
    a, b = edges[:-1, None], edges[1:, None]
    t = (0.5 * (b - a) * x + 0.5 * (a + b)).ravel()
    wt = (0.5 * (b - a) * w).ravel()
    s = _eval_np(pp, 4, t)
    if bump is not None:
        poly, (lo, hi), direction = bump
        s = s + np.where((t >= lo) & (t <= hi), poly.deriv(4)(t), 0.0)[:, None] * direction
    return float(np.sum(wt[:, None] * s**2))


def septic_rest_to_rest(points, durations) -> pw.PiecewisePoly:
    """Admissible competitor: each segment ``P_i + (P_i+1 - P_i) s(u)``, ``s`` the septic
    smooth step with s', s'', s''' = 0 at both ends (rest at every waypoint)."""
    P = np.asarray(points, float)
    dp = np.diff(P, axis=0)
    s = np.array([0, 0, 0, 0, 35, -84, 70, -20], float)
    coeffs = s[None, :, None] * dp[:, None, :]
    coeffs[:, 0] += P[:-1]
    return pw.PiecewisePoly(np.concatenate([[0.0], np.cumsum(durations)]), coeffs)


def test_minimum_snap_minimises_the_integral_of_squared_snap():
    """GIVEN the minimum-snap solution, a rest-to-rest septic through the same points at the
    same times (v = a = j = 0 at the ends too), and the solution plus a smooth bump
    ((t - a)(b - t))^4 (t - T_2) around the interior waypoint T_2 (zero there and C3 at a, b:
    every constraint kept)
    WHEN the integral of squared snap is computed exactly
    THEN the solution's is the smallest, the bump raises it for both signs, and the cost is
    stationary (its first variation vanishes)."""
    pp = ms.minimum_snap_pp(WAYPOINTS, DURATIONS)
    j0 = snap_cost(pp)
    assert j0 < snap_cost(septic_rest_to_rest(WAYPOINTS, DURATIONS))
    Poly = np.polynomial.Polynomial
    knot = 3.0  # T_2
    lo, hi = 1.8, 4.1  # contains the waypoint time T_2 only (T_1 = 1, T_3 = 4.5)
    bump = Poly.fromroots([lo] * 4 + [hi] * 4 + [knot]) * (1.0 / 2.0**8)
    direction = np.array([1.0, -0.5, 0.3])
    costs = [snap_cost(pp, (eps * bump, (lo, hi), direction)) for eps in (-1e-2, 1e-2)]
    assert min(costs) > j0
    first_variation = (costs[1] - costs[0]) / 2.0
    assert abs(first_variation) < 1e-8 * (costs[0] + costs[1] - 2 * j0)  # pure eps^2 rise


@pytest.mark.slow
@settings(max_examples=40)
@given(n=st.integers(1, 5), data=st.data())
def test_minimum_snap_on_random_waypoints(n, data):
    """GIVEN random waypoints (within +-10 m) and segment durations (0.2 .. 5 s)
    WHEN the minimum-snap trajectory is built and sampled
    THEN it passes through every waypoint at its time (to 1e-9 of the spread), is finite,
    and is at rest at both ends."""
    coord = st.floats(-10.0, 10.0, allow_nan=False)
    pts = np.array(data.draw(st.lists(st.lists(coord, min_size=3, max_size=3),
                                      min_size=n + 1, max_size=n + 1)))
    dur = data.draw(st.lists(st.floats(0.2, 5.0), min_size=n, max_size=n))
    tr = tj.minimum_snap(pts, dur)
    knots = np.concatenate([[0.0], np.cumsum(dur)])
    spread = max(np.ptp(pts, axis=0).max(), 1.0)
    out = jax.vmap(tr)(knots)
    assert np.abs(np.asarray(out.p) - pts).max() <= 1e-9 * spread
    grid = jax.vmap(tr)(np.linspace(-1.0, knots[-1] + 1.0, 301))
    assert all(np.isfinite(np.asarray(x)).all() for x in grid)
    for t in (knots[0], knots[-1]):
        r = tr(t)
        assert np.abs(np.stack([r.v, r.a, r.j])).max() < 1e-9 * spread / min(dur) ** 3


# --- csv --------------------------------------------------------------------------------------

@pytest.mark.slow  # among the longest: outside `make test-fast`
def test_csv_reproduces_a_sampled_circle(tmp_path):
    """GIVEN a file of a 1 m, 0.2 Hz circle sampled every 50 ms for 10 s, with a header, a
    comment and a wrapped yaw column (the heading), loaded through a scenario file naming it
    by a relative path
    WHEN the reference is evaluated between the samples
    THEN it reproduces the circle's p within 1e-8 m (measured 8e-10), v within 1e-6 m/s
    (measured 1.2e-7) and a within 1e-4 m/s^2 (quintic spline, C4); the yaw is the
    unwrapped heading and its rate 2 pi f (both within 1e-9); it holds the first and last
    samples at rest outside the file's times."""
    s = circle_samples()
    lines = ["# a circle, r = 1 m, f = 0.2 Hz", "t, x, y, z, yaw"]
    lines += [",".join(repr(float(v)) for v in (t, *p, y)) + "  # sample"
              for t, p, y in zip(s.t, s.p, s.yaw, strict=True)]
    (tmp_path / "circle.csv").write_text("\n".join(lines) + "\n")
    (tmp_path / "s.toml").write_text('extends = "hummingbird-circle"\n'
                                     '[trajectory]\nkind = "csv"\nfile = "circle.csv"\n')
    tr = load_scenario(str(tmp_path / "s.toml")).trajectory
    ts = np.linspace(0.0, 10.0, 1001)
    out = jax.vmap(tr)(ts)
    cs, sn = np.cos(W * ts), np.sin(W * ts)
    assert np.abs(out.p - np.stack([R * cs, R * sn, np.ones_like(ts)], 1)).max() < 1e-8
    assert np.abs(out.v - np.stack([-R * W * sn, R * W * cs, 0 * ts], 1)).max() < 1e-6
    assert np.abs(out.a - np.stack([-R * W**2 * cs, -R * W**2 * sn, 0 * ts], 1)).max() < 1e-4
    assert np.abs(out.yaw - (W * ts + np.pi / 2)).max() < 1e-9
    assert np.abs(out.yaw_rate - W).max() < 1e-9
    for t, k in ((-2.0, 0), (11.0, -1)):
        r = tr(t)
        assert np.allclose(r.p, s.p[k]) and np.allclose(np.stack([r.v, r.a, r.j]), 0.0)
        assert r.yaw_rate == 0.0


def test_csv_is_c4_with_degree_5():
    """GIVEN the csv spline of 17 circle samples (degree 5)
    WHEN its pieces' left and right limits are compared at the interior breakpoints
    THEN derivatives 1..4 agree (C4) and the 5th jumps."""
    s = circle_samples(0.25, 4.0)
    pp = pw.spline_pp(s.t, s.p, tj.position_degree(len(s.t)))
    assert tj.position_degree(len(s.t)) == 5 and pp.coeffs.shape[1] == 6
    for n in range(1, 6):
        dc = pp.derivative_coeffs(n)
        jump = np.abs(dc[:-1].sum(axis=1) - dc[1:, 0]).max() / np.abs(dc).sum(axis=1).max()
        assert (jump < 1e-9) if n <= 4 else (jump > 1e-9), (n, jump)
    assert [tj.position_degree(n) for n in range(2, 8)] == [1, 1, 3, 3, 5, 5]


def write_csv_scenario(tmp_path, csv_text: str, extra: str = "") -> str:
    (tmp_path / "wp.csv").write_text(csv_text)
    (tmp_path / "s.toml").write_text('extends = "hummingbird-circle"\n[trajectory]\n'
                                     f'kind = "csv"\nfile = "wp.csv"\n{extra}')
    return str(tmp_path / "s.toml")


@pytest.mark.parametrize("text,says", [
    ("t,x,y,z\n0,0,0,1\n1,1,0,1\n1,2,0,1\n", ["row 3 (line 4) column 't'", "increasing"]),
    ("0,0,0,1\n# comment\n1,nan,0,1\n", ["row 2 (line 3) column 'x'", "not finite"]),
    ("0,0,0,1\n1,1,inf,1\n", ["row 2 (line 2) column 'y'", "not finite"]),
    ("0,0,0,1\n1,1,0\n", ["row 2 (line 2) has 3 columns", "4 or 5 columns"]),
    ("0,0,0,1,0,5\n1,1,0,1,0,5\n", ["row 1 (line 1) has 6 columns"]),
    ("0,0,0,1,0\n1,1,0,1\n", ["row 2 (line 2) has 4 columns, the first row 5"]),
    ("0,0,0,1\n", ["1 data row", "at least 2 rows"]),
    ("t,x,y\n", ["header (line 1)"]),
    ("0,0,0,1\n1,abc,0,1\n", ["row 2 (line 2) column 'x'", "'abc' is not a number"]),
    ("t,x,y,z\n0,0,0,1\n1,20000,0,1\n", ["row 2 (line 3) column 'x'", "positions within"]),
])
def test_csv_errors_name_the_file_row_and_column(tmp_path, text, says):
    """GIVEN a scenario whose trajectory file has one problem
    WHEN it is loaded
    THEN a SchemaError names trajectory.file, the file, the row and column, and what is
    allowed."""
    with pytest.raises(SchemaError) as info:
        load_scenario(write_csv_scenario(tmp_path, text))
    msg = str(info.value)
    assert info.value.field == "trajectory.file" and str(tmp_path / "wp.csv") in msg
    assert "allowed" in msg and all(s in msg for s in says), msg


def test_csv_missing_file_and_yaw_conflict(tmp_path):
    """GIVEN a missing trajectory file, or yaw_rad next to a file with a yaw column
    WHEN loaded
    THEN the SchemaError names trajectory.file (cannot be read) or trajectory.yaw_rad."""
    (tmp_path / "s.toml").write_text('extends = "hummingbird-circle"\n[trajectory]\n'
                                     'kind = "csv"\nfile = "nope.csv"\n')
    with pytest.raises(SchemaError, match="cannot be read") as info:
        load_scenario(str(tmp_path / "s.toml"))
    assert info.value.field == "trajectory.file"
    with pytest.raises(SchemaError) as info:
        load_scenario(write_csv_scenario(tmp_path, "0,0,0,1,0\n1,1,0,1,0.5\n", "yaw_rad = 1\n"))
    assert info.value.field == "trajectory.yaw_rad"
    sc = load_scenario(write_csv_scenario(tmp_path, "0,0,0,1\n1,1,0,1\n", "yaw_rad = 1\n"
                                          "time_offset_s = 0.5\n"))
    assert np.allclose(sc.trajectory(0.0).p, [0.5, 0, 1]) and sc.trajectory(0.0).yaw == 1.0


# --- yaw profiles -----------------------------------------------------------------------------

CIRCLE = "trajectory={kind='circle', center_m=[0, 0, 1], radius_m=1.0, frequency_hz=0.2, "


def test_yaw_velocity_on_a_circle_is_the_heading_without_jumps():
    """GIVEN the circle with yaw_mode = 'velocity', no start-up warp, over 12 periods
    WHEN the reference is sampled every 10 ms
    THEN yaw = atan2(v_y, v_x) mod 2 pi, yaw rate = 2 pi f, and yaw never jumps (steps of
    2 pi f dt only: it is unwrapped, also across the repeated periods)."""
    sc = load_scenario("hummingbird-circle", [CIRCLE + "yaw_mode='velocity'}",
                                              "duration_s=60"])
    ts = np.arange(0.0, 60.0, 0.01)
    out = jax.vmap(sc.trajectory)(ts)
    heading = np.arctan2(out.v[:, 1], out.v[:, 0])
    assert np.abs(np.angle(np.exp(1j * (out.yaw - heading)))).max() < 1e-9
    assert np.abs(out.yaw_rate - W).max() < 1e-9
    assert np.abs(np.diff(out.yaw) - W * 0.01).max() < 1e-9


@pytest.mark.slow
def test_yaw_velocity_with_start_up_and_on_minimum_snap():
    """GIVEN yaw_mode = 'velocity' on the circle with hover_s = 1, ramp_s = 2, and on a
    minimum-snap path that starts at rest
    WHEN sampled
    THEN during the hover yaw is the direction it will first move in (+y: pi/2) with rate 0,
    the rate follows the warp's chain rule (2 pi f tau'(t)); on the minimum-snap path yaw
    is the heading wherever the horizontal speed exceeds 0.1 m/s (1e-6 rad), never jumps,
    and before it moves is the heading it has on first exceeding yaw_min_speed_m_s."""
    sc = load_scenario("hummingbird-circle", [CIRCLE + "yaw_mode='velocity', hover_s=1.0, "
                                              "ramp_s=2.0}"])
    r = sc.trajectory(0.5)
    assert np.isclose(r.yaw, np.pi / 2) and r.yaw_rate == 0.0
    ts = np.linspace(1.0, 4.0, 61)
    out = jax.vmap(sc.trajectory)(ts)
    speed = np.linalg.norm(out.v[:, :2], axis=1)  # = r w tau'(t)
    assert np.allclose(out.yaw_rate, W * speed / (R * W), atol=1e-9)
    mono = out.yaw[1:] - out.yaw[:-1]
    assert (mono >= -1e-12).all()
    tr = yp.facing_velocity(tj.minimum_snap(WAYPOINTS, DURATIONS), 0.0, sum(DURATIONS), None)
    ts = np.linspace(-1.0, 9.0, 2001)
    out = jax.vmap(tr)(ts)
    moving = np.linalg.norm(out.v[:, :2], axis=1) > 0.1
    heading = np.arctan2(out.v[:, 1], out.v[:, 0])
    assert np.abs(np.angle(np.exp(1j * (out.yaw - heading))))[moving].max() < 1e-6
    assert np.abs(np.diff(out.yaw)).max() < 0.1  # no 2 pi jumps
    early = jax.vmap(tr)(np.arange(0.0, 1.0, 1e-4))  # first above 0.05 m/s: held before
    first = np.argmax(np.linalg.norm(early.v[:, :2], axis=1) > 0.05)
    assert np.isclose(out.yaw[0], np.arctan2(early.v[first, 1], early.v[first, 0]), atol=1e-3)


def test_yaw_rate_mode_is_exact_and_fields_are_checked():
    """GIVEN yaw_mode = 'rate' (yaw_rad 0.3, yaw_rate_rad_s -0.7), without and with the warp
    WHEN sampled
    THEN yaw = 0.3 - 0.7 t and yaw rate = -0.7 exactly (with the warp: of its clock tau);
    a rate without yaw_mode 'rate', or 'rate' without a rate, names yaw_rate_rad_s."""
    sc = load_scenario("hummingbird-circle", [CIRCLE + "yaw_rad=0.3, yaw_mode='rate', "
                                              "yaw_rate_rad_s=-0.7}"])
    ts = np.linspace(0.0, 15.0, 31)
    out = jax.vmap(sc.trajectory)(ts)
    assert np.allclose(out.yaw, 0.3 - 0.7 * ts, atol=1e-14, rtol=0)
    assert np.all(out.yaw_rate == -0.7)
    warped = load_scenario("hummingbird-circle", [CIRCLE + "yaw_rad=0.3, yaw_mode='rate', "
                                                  "yaw_rate_rad_s=-0.7, hover_s=1, ramp_s=2}"])
    r = warped.trajectory(10.0)  # tau = 10 - 1 - 1 (the ramp's half)
    assert np.isclose(r.yaw, 0.3 - 0.7 * 8.0) and np.isclose(r.yaw_rate, -0.7)
    for extra in ("yaw_rate_rad_s=1.0}", "yaw_mode='rate'}", "yaw_mode='velocity', "
                  "yaw_rate_rad_s=1.0}"):
        with pytest.raises(SchemaError) as info:
            load_scenario("hummingbird-circle", [CIRCLE + extra])
        assert info.value.field == "trajectory.yaw_rate_rad_s"


def test_yaw_velocity_of_a_hover_and_bad_new_fields():
    """GIVEN a hover with yaw_mode = 'velocity', and bad helix / minimum_snap fields
    WHEN loaded
    THEN the hover keeps yaw_rad, and each bad field is named."""
    sc = load_scenario("hummingbird-circle", ["trajectory={kind='hover', point_m=[0, 0, 1], "
                                              "yaw_rad=0.4, yaw_mode='velocity'}"])
    assert sc.trajectory(3.0).yaw == 0.4 and sc.trajectory(3.0).yaw_rate == 0.0
    snap = "trajectory={kind='minimum_snap', "
    for over, field in (
            ("trajectory={kind='helix', center_m=[0,0,1], radius_m=1, frequency_hz=0.2}",
             "trajectory.climb_rate_m_s"),
            (snap + "points_m=[[0,0,0],[1,1]], durations_s=[1]}", "trajectory.points_m"),
            (snap + "points_m=[[0,0,0],[1,1,1]], durations_s=[1, 2]}", "trajectory.points_m"),
            (snap + "points_m=[[0,0,0],[1,1,1]], durations_s=[0]}", "trajectory.durations_s"),
            (CIRCLE + "yaw_mode='spin'}", "trajectory.yaw_mode"),
            (CIRCLE + "yaw_min_speed_m_s=0}", "trajectory.yaw_min_speed_m_s")):
        with pytest.raises(SchemaError) as info:
            load_scenario("hummingbird-circle", [over])
        assert info.value.field == field, over


# --- closed loop and the example --------------------------------------------------------------

def test_psta_tracks_a_minimum_snap_path_facing_its_velocity(tmp_path):
    """GIVEN a scenario file extending hummingbird-circle whose trajectory (a different kind:
    it replaces the circle's table whole) is a minimum-snap loop through 5 points with
    yaw_mode = 'velocity'
    WHEN the psta controller flies it (15 s, window 5-15 s)
    THEN the status is ok and it tracks: measured position RMSE 1.3 mm (max 3.2 mm), yaw
    RMSE 0.5 mrad; bounds 4 mm, 1 cm and 2 mrad."""
    (tmp_path / "snap.toml").write_text(
        'extends = "hummingbird-circle"\n[trajectory]\nkind = "minimum_snap"\n'
        "points_m = [[1, 0, 1], [0, 1, 1.5], [-1, 0, 1], [0, -1, 1.2], [1, 0, 1]]\n"
        'durations_s = [3, 3, 3, 3]\nyaw_mode = "velocity"\nhover_s = 1.0\n')
    sc = load_scenario(str(tmp_path / "snap.toml"))
    assert "radius_m" not in sc.config["trajectory"]
    run = build_run(sc, "psta")
    log = fly(sc, run.guarded, plant=run.plant, initial=run.initial)
    assert run_status(log)["status"] == "ok"
    m = tracking_metrics(log, sc.vehicle, sc.window_s)
    assert m["pos_rmse_m"] < 0.004 and m["pos_max_m"] < 0.01, m
    assert m["yaw_rmse_rad"] < 0.002, m


def test_example_helix_loads():
    """GIVEN examples/helix.toml
    WHEN loaded
    THEN it is a helix facing its velocity, starting where the vehicle starts."""
    sc = load_scenario(str(EXAMPLES / "helix.toml"))
    t = sc.config["trajectory"]
    assert t["kind"] == "helix" and t["yaw_mode"] == "velocity"
    assert np.allclose(sc.trajectory(0.0).p, sc.config["initial"]["position_m"])
