"""PSTA against PSMC: where the super-twisting part changes the outcome, and where it cannot.

With ``H = B/K`` (the design rule's choice) the unsaturated PSTA output is
``u = K (sigma - s)``, where ``K s + F1 |s|^(1/2) sgn(s) = K w`` and
``w' = sigma' - (F2/K) sgn(w)``: the variable ``w`` reaches 0 in finite time
whenever ``F2 > |d(K sigma)/dt|``, and from then on ``u = K sigma`` -- the PD
of PSMC in sliding, exactly (docs/architecture.md, "PSTA against PSMC").  So
the two laws can only differ while the PD's demand slews faster than ``F2``:
in reaching phases, after steps, under noise.  The design rule sets ``F2 =
1.1 Lambda``, ``F1 = 1.5 sqrt(Lambda B)`` (Levant's / Moreno and Osorio's
sufficient condition written for the proxy) with ``Lambda`` the slew of a PD
demand that spans the loop's range at its own frequency
(:func:`psta.controllers.design.sta_gains`).

This study scales ``F2`` by ``k`` (and ``F1`` by ``sqrt(k)``, which keeps the
classical ratio) in both loops and compares with PSMC at the same ``K, B, H,
F`` on five cases: exact sliding (the undisturbed circle), a reaching phase
(the 6 m recovery), the thrust-saturated paper circle, a force step and
sensor noise.

Run:  .venv/bin/python benchmarks/sta_study.py [--smoke]
"""

from __future__ import annotations

import argparse

import numpy as np

import docs_page
from psta._jax import configure_process
from psta.analysis.runs import run_controllers
from psta.controllers.cascade import psta_default_gains
from psta.experiments.assembly import controller_context
from psta.scenarios.loader import load_scenario

NOISE = ["faults.position_noise_m=0.005", "faults.velocity_noise_m_s=0.02",
         "faults.attitude_noise_rad=0.005", "faults.rate_noise_rad_s=0.02"]
CASES = {
    "exact sliding (hummingbird circle)": ("hummingbird-circle", []),
    "reaching (6 m recovery)": ("limits-recovery", []),
    "thrust-saturated (paper-circle)": ("paper-circle", []),
    "force step (40 % weight)": ("limits-force", []),
    "sensor noise (hummingbird circle)": ("hummingbird-circle", NOISE),
}
SCALES = (0.03, 0.1, 0.3, 1.0, 10.0)
SMOKE_OVER = ["duration_s=2", "metrics_window_s=[1, 2]"]


def scaled_gains(sc, k: float) -> dict:
    """The scenario's PSTA defaults with ``F2 * k`` and ``F1 * sqrt(k)`` in both loops."""
    d = psta_default_gains(controller_context(sc))
    out = {}
    for loop in ("position", "attitude"):
        F1, F2 = np.asarray(d[loop]["F1"]), np.asarray(d[loop]["F2"])
        out[loop] = {"F1": (F1 * np.sqrt(k)).tolist(), "F2": (F2 * k).tolist()}
    return out


def rows(smoke: bool = False):
    out = []
    cases = dict(list(CASES.items())[:2]) if smoke else CASES
    scales = (0.1, 1.0) if smoke else SCALES
    for case, (source, over) in cases.items():
        sc = load_scenario(source, [*over, *(SMOKE_OVER if smoke else [])])
        base = sc.gains("psta")
        for k in scales:
            g = scaled_gains(sc, k)
            merged = {**base, **{loop: {**base.get(loop, {}), **g[loop]} for loop in g}}
            sc_k = load_scenario(source, [*over, *(SMOKE_OVER if smoke else []),
                                          *_sets("psta", merged)])
            _, m = run_controllers(sc_k, ["psta"], show_progress=False)
            out.append((case, f"PSTA, F2 x {k:g}", m["psta"]))
        _, m = run_controllers(sc, ["psmc"], show_progress=False)
        out.append((case, "PSMC", m["psmc"]))
    return out


def _sets(name: str, gains: dict) -> list[str]:
    items = []
    for key, val in gains.items():
        if isinstance(val, dict):
            items += [f"controllers.{name}.{key}.{k}={_toml(v)}" for k, v in val.items()]
        else:
            items.append(f"controllers.{name}.{key}={_toml(val)}")
    return items


def _toml(v) -> str:
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, list):
        return "[" + ", ".join(repr(float(x)) for x in v) + "]"
    return repr(v)


def table(data) -> str:
    lines = ["| case | law | status | pos RMSE [mm] | pos max [mm] | TV moment [N m/s] |",
             "|---|---|---|---:|---:|---:|"]
    for case, law, m in data:
        ok = m["status"] != "diverged"
        f = (lambda x: f"{x * 1e3:.2f}") if ok else (lambda x: "-")
        tv = f"{m['tv_moment_Nm_per_s']:.3f}" if ok else "-"
        lines.append(f"| {case} | {law} | {m['status']} | {f(m['pos_rmse_m'])} | "
                     f"{f(m['pos_max_m'])} | {tv} |")
    return "\n".join(lines)


def main(argv=None) -> None:
    configure_process()  # a psta program: float64 and psta's XLA options
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--smoke", action="store_true", help="two short cases (CI)")
    docs_page.add_argument(ap, "results/sta-study.md", "sta-study")
    args = ap.parse_args(argv)
    docs_page.check(ap, args)
    text = table(rows(args.smoke))
    print(text)
    docs_page.publish(args.docs, text)


if __name__ == "__main__":
    main()
