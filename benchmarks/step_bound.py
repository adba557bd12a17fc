"""What bounds the peak after a sideways force step: a lower bound from the vehicle, and one
logged step taken apart.

**The bound.**  A sideways force ``m a_d`` (world, horizontal) must be answered by tilting.
The tilt ``theta`` that any controller can reach is at most the one of the most optimistic
manoeuvre: the step is known at the first sample that sees it (a step at a sample instant,
as in the scenarios: ``t_d = L + T_s`` after it, ``L`` the real measurement latency), the
moment command jumps to the full authority ``alpha`` and reaches the body through the motor
lag ``tau_up`` (first order), the tilt stops at its limit ``theta_max`` without braking, and
the thrust holds the altitude:

.. math::

    \\ddot x = a_d - g \\tan\\theta, \\qquad
    \\ddot\\theta \\le \\alpha\\,(1 - e^{-(t - t_d)/\\tau_{up}}),\\ t \\ge t_d, \\qquad
    \\theta \\le \\theta_{max}.

``theta(t)`` is then pointwise the largest any controller can reach, so ``x(t)`` is
pointwise the smallest: the first peak (``dx/dt = 0``) bounds every controller's peak from
below.  Two sets of limits: the vehicle's (``alpha`` = the moment authority over the inertia
with every rotor of one side at full speed, :func:`psta.controllers.design.moment_authority`;
``theta_max = arccos(m g / T_max)``, the most the thrust can tilt and still hold altitude),
and the cascade's (``alpha`` = the rotors' moment headroom at hover thrust,
:func:`psta.controllers.control_math.moment_headroom`, the run-time bound of its attitude
laws, with yaw held; ``theta_max`` = its tilt limit).  A step the thrust cannot hold at all,
``T_max < m sqrt(g^2 + a_d^2)``, has no bound: the error grows without end.

**The decomposition.**  One logged step (PSTA-obs with latency compensation, 40 % of the
hummingbird's weight sideways, 20 ms of real latency): with ``d`` the disturbance, ``c_ff``
the observer's estimate along it, ``c_fb`` the rest of the demanded force ``m a_des`` (the
position law), ``a`` the force that acted against it (``d - m dv/dt``), the error along the
force is ``m e'' = (d - c_ff) - c_fb + (c_ff + c_fb - a)``: what the estimate misses, what
the position loop adds, and what the tilt has not delivered yet; each double integral is
that part's share of the peak.

Run:  .venv/bin/python benchmarks/step_bound.py [--smoke] [--docs]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import docs_page
from psta._jax import configure_process, jax, jnp

STEP_S = 1.0  #: time of the logged force step, s
FRACTIONS = (0.3, 0.4)  #: sideways steps as fractions of the weight
RATES = (100, 1000)
LATENCIES_MS = (0, 20)
VEHICLES = {"hummingbird": ("limits-force", []),
            "1.2 kg hummingbird": ("limits-force", ["vehicle.mass_kg=1.2"]),
            "paper vehicle": ("paper-circle", [])}


def peak_bound(a_d: float, alpha: float, theta_max: float, t_d: float, tau_m: float,
               g: float = 9.81, h: float = 1e-5) -> float:
    """The first peak of the module docstring's manoeuvre, m (``inf``: never stops)."""
    if g * np.tan(theta_max) <= a_d:
        return float("inf")
    th = w = u = x = v = t = 0.0
    while True:
        cmd = alpha if t >= t_d else 0.0
        u += (cmd - u) * (min(h / tau_m, 1.0) if tau_m > 0.0 else 1.0)
        w += u * h
        th += w * h
        if th >= theta_max:
            th, w = theta_max, 0.0
        v += (a_d - g * np.tan(th)) * h
        x += v * h
        t += h
        if t > t_d and v <= 0.0:
            return x


def limits(model, tilt_deg: float) -> dict:
    """``{"vehicle": (alpha, theta_max), "cascade": (alpha, theta_max)}``, rad/s^2 and rad:
    the slower of roll and pitch."""
    from psta.controllers import control_math as cm
    from psta.controllers import design

    J = np.diagonal(np.asarray(model.J, float))[:2]
    mg, tmax = float(model.mass) * float(model.g), design.thrust_authority(model)
    full = float(np.min(design.moment_authority(model)[:2] / J))
    head = np.asarray(cm.moment_headroom(jnp.asarray(mg), jnp.zeros(2),
                                         jnp.asarray(model.allocation_inv),
                                         float(model.rotor_speed_max) ** 2,
                                         float(model.rotors) > 0.5))[:2]
    head = float(np.min(np.minimum(head, np.asarray(model.moment_max)[:2]) / J))
    hold = float(np.arccos(min(mg / tmax, 1.0)))
    return {"vehicle": (full, hold), "cascade": (head, min(hold, np.radians(tilt_deg)))}


def bound_table(rates=RATES, latencies=LATENCIES_MS, fractions=FRACTIONS, vehicles=VEHICLES):
    from psta.controllers import design
    from psta.scenarios.loader import load_scenario

    lines = ["| vehicle | step | rate | latency | vehicle's limits [mm] | cascade's limits [mm] |",
             "|---|---|---:|---:|---:|---:|"]
    for vname, (scenario, over) in vehicles.items():
        model = load_scenario(scenario, over).model
        tau = float(model.tau_up) if float(model.rotors) > 0.5 else 0.0
        tw = design.thrust_authority(model) / (float(model.mass) * float(model.g))
        for frac in fractions:
            if tw < np.sqrt(1.0 + frac**2):
                lines.append(f"| {vname} | {frac:.0%} sideways | - | - | no bound: needs "
                             f"T/W {np.sqrt(1 + frac**2):.2f}, has {tw:.2f} | - |")
                continue
            for rate in rates:
                lim = limits(model, design.design_point(model, 1.0 / rate).tilt_deg)
                for ms in latencies:
                    t_d = ms * 1e-3 + 1.0 / rate
                    cells = [peak_bound(frac * float(model.g), a, th, t_d, tau, float(model.g))
                             for a, th in lim.values()]
                    lines.append(f"| {vname} | {frac:.0%} sideways | {rate} Hz | {ms} ms | "
                                 + " | ".join(f"{c * 1e3:.1f}" for c in cells) + " |")
                    print(lines[-1], flush=True)
    return "\n".join(lines)


def decompose(name: str, rate: int, latency_ms: int, gains: dict, duration_s: float = 2.5):
    """The logged step of the module docstring: ``dict`` of time series (along the force)."""
    from psta.controllers import cascade, observer, predictor
    from psta.experiments.assembly import build_run
    from psta.laws.psta import psta_init, psta_step
    from psta.scenarios.loader import load_scenario
    from psta.sim.runner import loop_step

    m_hb = load_scenario("limits-force").model
    f = 0.4 * float(m_hb.mass) * float(m_hb.g) * np.array([0.0, 1.0, 0.0])
    over = [f"faults.latency_steps={round(latency_ms * rate / 1000)}",
            f"duration_s={duration_s}", f"metrics_window_s=[{STEP_S}, {duration_s}]",
            f"disturbance=[{{kind='step', target='force', time_s={STEP_S}, "
            f"value=[{f[0]:.5f}, {f[1]:.5f}, {f[2]:.5f}]}}]"]
    if rate != 100:
        over += [f"control_rate_hz={rate}", "plant_substeps=1"]
    sc = load_scenario("limits-force", over)
    run = build_run(sc, name, gains)
    P, scheme = run.controller.params, run.controller.gains["scheme"]
    law = cascade.Law1D(step=lambda p, s, sig, lo, hi: psta_step(p, s, sig, lo, hi,
                                                                 scheme=scheme),
                        init=psta_init)

    @jax.jit
    def demand(cs, meas, ref):  # a_des and the estimate of this step, as the step makes them
        if name == "psta-obs":
            st = observer.observer_update(P, cs, meas)
            if P.predictor is not None:
                meas, _ = predictor.predict(P.predictor, cs.predictor, meas,
                                            (st.f_hat, st.M_hat))
            _, a = cascade.position_loop(law, P.cascade, cs.cascade.pos, meas, ref,
                                         -st.f_hat / P.cascade.mass)
            return a, st.f_hat
        inner, cst = (P.inner, cs.inner) if hasattr(P, "inner") else (P, cs)
        if hasattr(P, "inner"):
            meas, _ = predictor.predict(P.predictor, cs.predictor, meas)
        return cascade.position_loop(law, inner, cst.pos, meas, ref)[1], jnp.zeros(3)

    ctrl = run.guarded
    truth = getattr(run.plant, "truth", None)  # the true state, not the late measurement
    step = jax.jit(lambda c, k: loop_step(sc.trajectory, run.plant.measure, ctrl.step,
                                          ctrl.params, run.plant.step, sc.dt, c, k, truth))
    measure = jax.jit(run.plant.measure)
    carry, rows = (run.flight.initial, ctrl.state), []
    for k in range(sc.n_steps):
        a_des, f_hat = demand(carry[1].inner, measure(carry[0]),
                              sc.trajectory(k * sc.dt))
        carry, log = step(carry, float(k))
        rows.append((np.asarray(log.p - log.ref_p), np.asarray(log.v), np.asarray(log.R),
                     np.asarray(a_des), np.asarray(f_hat)))
    u, m, g = f / np.linalg.norm(f), float(sc.model.mass), float(sc.model.g)
    t = np.arange(sc.n_steps) * sc.dt
    e = np.array([r[0] @ u for r in rows])
    vel = np.array([r[1] @ u for r in rows])
    d = np.where(t >= STEP_S, np.linalg.norm(f), 0.0)
    acc = np.append(np.diff(vel) / sc.dt, 0.0)  # mean acceleration over each period
    D = np.array([-m * (r[3] - g * np.array([0.0, 0.0, 1.0])) @ u for r in rows])
    cff = np.array([r[4] @ u for r in rows])
    tilt = np.degrees(np.array([np.arccos(np.clip(r[2][2, 2], -1.0, 1.0)) for r in rows]))
    return dict(t=t, dt=sc.dt, m=m, e=e, vel=vel, d=d, a=d - m * acc, D=D, cff=cff, tilt=tilt)


def _double_integral(x, h):
    """``e_k`` of ``e'' = x`` held over each period, from rest."""
    v = np.concatenate([[0.0], np.cumsum(x) * h])[:-1]
    return np.concatenate([[0.0], np.cumsum(v * h + 0.5 * x * h * h)])[:-1]


def decomposition_rows(label: str, r: dict) -> list[str]:
    t, h, m = r["t"], r["dt"], r["m"]
    s = int(np.argmax(t >= STEP_S))
    k = s + int(np.argmax(np.abs(r["e"][s:])))
    parts = (r["d"] - r["cff"], -(r["D"] - r["cff"]), r["D"] - r["a"])
    share = [_double_integral(x[s:] / m, h)[k - s] * 1e3 for x in parts]
    mag = r["d"][-1]

    def reach(x, share=1.0):
        i = np.where((t >= STEP_S) & (x >= share * mag))[0]
        return f"{(t[i[0]] - STEP_S) * 1e3:.0f}" if len(i) else "-"

    i = np.where((t >= STEP_S) & (r["a"] >= mag))[0]
    at = (f"{r['e'][i[0]] * 1e3:.0f} mm, {r['vel'][i[0]]:.2f} m/s at "
          f"{(t[i[0]] - STEP_S) * 1e3:.0f} ms" if len(i) else "-")
    return [f"| {label} | {r['e'][k] * 1e3:.0f} at {(t[k] - STEP_S) * 1e3:.0f} ms | "
            + " | ".join(f"{x:+.0f}" for x in share)
            + f" | {reach(r['cff'], 0.9)} | {reach(r['D'], 0.9)} | {at} | "
            f"{r['tilt'][s:].max():.0f} |"]


def decomposition_table(cases) -> str:
    lines = ["| case | peak [mm] | estimate misses [mm] | position loop [mm] | tilt not "
             "delivered [mm] | estimate at 90 % of d [ms] | demand at 90 % of d [ms] | error, "
             "speed when the tilt first balances d | largest tilt [deg] |",
             "|---|---:|---:|---:|---:|---:|---:|---|---:|"]
    for label, args in cases:
        lines += decomposition_rows(label, decompose(*args))
        print(lines[-1], flush=True)
    return "\n".join(lines)


def main(argv=None) -> None:
    configure_process()
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--smoke", action="store_true", help="one bound and one short step (CI)")
    docs_page.add_argument(ap, "results/disturbance.md", "step-bound")
    args = ap.parse_args(argv)
    docs_page.check(ap, args)
    t0 = time.perf_counter()
    lc = {"latency_compensation": True}
    if args.smoke:
        bounds = bound_table((100,), (20,), (0.4,), {"hummingbird": VEHICLES["hummingbird"]})
        parts = decomposition_table([("psta-obs + LC, 100 Hz", ("psta-obs", 100, 20, lc,
                                                                  1.6))])
    else:
        bounds = bound_table()
        parts = decomposition_table([
            (f"{n}{' + LC' if c else ''}, {rate} Hz", (n, rate, 20,
                                                       {"latency_compensation": c}))
            for n, c, rate in (("psta-obs", True, 100), ("psta-obs", True, 1000),
                               ("psta", True, 100), ("psta-obs", False, 100))])
    text = (f"Lower bound of the peak after a sideways force step (the manoeuvre above; "
            f"`benchmarks/step_bound.py`), and one logged 40 % step taken apart "
            f"(hummingbird, 20 ms of real latency).  Measured {docs_page.machine()}, "
            f"{time.perf_counter() - t0:.0f} s.\n\n{bounds}\n\n{parts}")
    print(f"\n{text}")
    docs_page.publish(args.docs, text)


if __name__ == "__main__":
    main()
