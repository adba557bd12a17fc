"""Processor in the loop: instructions and stack per step on the Crazyflie's Cortex-M4F.

Each controller runs in the harness of ``firmware/pil`` (:mod:`psta.firmware.pil`)
on QEMU's ``netduinoplus2`` (STM32F405), built with the firmware's CPU flags at
``-O2`` and ``-Os``, over two recorded flights: the first RECORD_STEPS control
periods of ``hummingbird-circle`` turning to a 0.7 rad heading and of
``paper-circle`` (hover, ramp and circle start; the paper vehicle's 10 m descent
at its limits), flown by psta's ``psta`` controller in float64 and rounded to
float32.  psta's core controllers (``psta``,
``psta-obs``, ``psmc``) get their own parameters from each scenario's design
(:func:`psta.firmware.params.c_params`); the firmware's Mellinger and Lee
controllers (compiled from the vendored tree) get the same inputs in their
structs, with their default gains.

Per controller and optimisation level: instructions per step (mean and max over
both flights), the share of a 1 kHz tick at 168 MHz at 1.2 cycles per
instruction, the stack of the step call (painted, worst step), the deepest
``-fstack-usage`` chain (library calls not included), flash (the whole test
image, and the controller's own linked code), RAM (the controller's parameters
and state between steps), the largest difference from the
host float32 build of the same program linked with newlib's float libm (ulps),
and from the host build with glibc's libm (the largest difference of an output
over that output's largest magnitude).  Then a profile of ``psta`` and
``psta-obs`` at ``-Os`` by function (:func:`psta.firmware.pil.profile`).

Run:  .venv/bin/python benchmarks/firmware.py [--smoke] [--docs]
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import re
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from psta._jax import configure_process

FLIGHTS = {"hummingbird-circle": ["trajectory.yaw_rad=0.7"], "paper-circle": []}
RECORD_STEPS = 400
PROFILE_STEPS = 100
GOALS = {"psta": 4000, "psta-obs": 6000}  #: instructions per step (issue 21, item 7)
TICK_CYCLES = 168_000  #: one 1 kHz tick at 168 MHz
#: the motor lead asked for (the Crazyflie's default, psta.controllers.design.lead_pays): its
#: rows time the led step on the hummingbird's flight (the paper vehicle has no rotors to lead)
LEAD = {"motor_lead": True}


def record(scenario: str, n_steps: int, overrides=()):
    """The first ``n_steps`` periods of ``scenario`` (with ``overrides``) flown by ``psta``
    in float64.

    Returns the :class:`~psta.firmware.pil.Flight` (no parameter image) and the
    loaded scenario.
    """
    import jax

    from psta._jax import x64
    from psta.experiments.assembly import build_run, fly
    from psta.firmware.pil import Flight
    from psta.geometry import so3
    from psta.scenarios.loader import load_scenario

    span = n_steps * load_scenario(scenario, list(overrides)).dt
    sc = load_scenario(scenario, [*overrides, f"duration_s={span!r}",
                                  f"metrics_window_s=[0, {span!r}]"])
    run = build_run(sc, "psta")
    log = fly(sc, run.guarded, run.plant, run.initial)
    with x64():
        ref = jax.vmap(sc.trajectory)(np.asarray(log.t))
        q = np.asarray(so3.to_quaternion(np.asarray(log.R)))
    ref = jax.tree_util.tree_map(np.asarray, ref)
    return Flight.pack(sc.dt, log.t, log.p, log.v, q, log.w, ref), sc


def core_params(sc, name: str, gains: dict | None = None) -> bytes:
    """The parameter image of psta's core controller ``name`` for scenario ``sc`` (with the
    gain overrides ``gains``)."""
    from psta.experiments.assembly import build_run
    from psta.firmware.params import c_params

    run = build_run(sc, name, gains)
    return bytes(c_params(run.controller, run.context))


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    qemu = subprocess.run(["qemu-system-arm", "--version"], capture_output=True,
                          text=True).stdout.splitlines()[0]
    gcc = subprocess.run(["arm-none-eabi-gcc", "--version"], capture_output=True,
                         text=True).stdout.splitlines()[0]
    return (f"{datetime.date.today().isoformat()}; host {cpu}, {os.cpu_count()} cores, "
            f"`uptime`: {re.sub(r'^.*load', 'load', load)}; {qemu}; {gcc}")


def measure(smoke: bool, workdir: Path) -> list[dict]:
    """Every controller at every level over every flight (module docstring)."""
    from psta.firmware import pil

    n = 40 if smoke else RECORD_STEPS
    flights = {s: record(s, n, over) for s, over in FLIGHTS.items()}
    # (row label, program, core controller, gain overrides)
    runs = [(c, "psta-core", c, None) for c in pil.CORE_CONTROLLERS] + [
        (f"{c}, motor lead", "psta-core", c, LEAD) for c in GOALS] + [
        ("cf-mellinger", "cf-mellinger", None, None), ("cf-lee", "cf-lee", None, None)]
    rows = []
    for opt in pil.OPT_LEVELS:
        images = {p: pil.build(p, opt, workdir / f"{p}{opt}") for p in {r[1] for r in runs}}
        for label, prog, core, gains in runs:
            image, counts, stack, ulps, glibc = images[prog], [], [], 0, 0.0
            for scen, (flight, sc) in flights.items():
                if prog == "psta-core":
                    flight = flight._replace(params=core_params(sc, core, gains))
                where = workdir / f"run-{label.replace(', ', '-').replace(' ', '-')}{opt}-{scen}"
                target = pil.replay(image, flight, where)
                same = pil.replay(image, flight, where, on="host-newlib")
                other = pil.replay(image, flight, where, on="host-glibc")
                ulps = max(ulps, int(pil.ulp_distance(target.u, same.u).max()))
                span = np.maximum(np.abs(target.u).max(0), np.finfo(np.float32).tiny)
                glibc = max(glibc, float((np.abs(target.u - other.u).max(0) / span).max()))
                counts.append(target.instructions)
                stack.append(target.stack_bytes)
            rows.append(dict(controller=label, opt=opt, image=image, counts=counts,
                             stack=int(max(s.max() for s in stack)), ulps=ulps, glibc=glibc))
    return rows


def table(rows: list[dict]) -> str:
    out = ["| controller | opt | instructions/step mean | max | max per flight (hummingbird; "
           "paper) | 1 kHz tick at 1.2 CPI (max) | stack, painted [B] | stack, -fstack-usage "
           "chain [B] | flash: image / controller [B] | RAM: parameters + state [B] | "
           "vs host, newlib libm [ulp] | vs host, glibc libm [max share of range] |",
           "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        allc = np.concatenate(r["counts"])
        im = r["image"]
        per = "; ".join(str(int(c.max())) for c in r["counts"])
        lib = " + library" if im.library_calls else ""
        out.append(f"| {r['controller']} | {r['opt']} | {allc.mean():.0f} | {allc.max()} | "
                   f"{per} | {100 * 1.2 * allc.max() / TICK_CYCLES:.2f} % | {r['stack']} | "
                   f"{im.static_stack_bytes}{lib} | {im.text_bytes} / "
                   f"{im.controller_text_bytes} | {im.ram_bytes} | {r['ulps']} | "
                   f"{r['glibc']:.1e} |")
    return "\n".join(out)


def goals(rows: list[dict]) -> str:
    lines = []
    for name, limit in GOALS.items():
        for label in (name, f"{name}, motor lead"):
            worst = max(int(np.concatenate(r["counts"]).max()) for r in rows
                        if r["controller"] == label)
            verdict = "met" if worst <= limit else "missed"
            lines.append(f"- {label}: worst step {worst} instructions (goal <= {limit}): "
                         f"{verdict}")
    return "\n".join(lines)


def profiles(smoke: bool, workdir: Path) -> str:
    """Instructions per step by function for psta and psta-obs at -Os (module docstring)."""
    from psta.firmware import pil

    n = 10 if smoke else PROFILE_STEPS
    scen = next(iter(FLIGHTS))
    flight, sc = record(scen, n, FLIGHTS[scen])
    image = pil.build("psta-core", "-Os", workdir / "profile")
    prof = {c: pil.profile(image, flight._replace(params=core_params(sc, c)), workdir / c)
            for c in GOALS}
    names = sorted({f for p in prof.values() for f in p.functions},
                   key=lambda f: -max(p.functions.get(f, 0) for p in prof.values()))
    out = [f"Where the instructions go (`-Os`, the first {n} steps of {scen}, instructions per "
           "step by function symbol; `static inline` helpers the compiler kept out of line "
           "appear under their own name):", "",
           "| function | " + " | ".join(prof) + " |", "|---|" + "---:|" * len(prof)]
    def cell(p, f):
        count = p.functions.get(f, 0)
        if not count:
            return "-"
        per = count / p.steps
        return (f"{per:.0f}" if per >= 0.5 else "<1") + \
            f" ({100 * count / sum(p.functions.values()):.0f} %)"

    for f in names:
        out.append(f"| `{f}` | " + " | ".join(cell(p, f) for p in prof.values()) + " |")
    out.append("| total | " + " | ".join(f"{sum(p.functions.values()) / p.steps:.0f}"
                                        for p in prof.values()) + " |")
    return "\n".join(out)


def main(argv=None) -> None:
    import docs_page  # beside this script (imported here: the tests load record() alone)

    configure_process()
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--smoke", action="store_true", help="40 steps per flight (CI)")
    docs_page.add_argument(ap, "firmware/timing.md", "firmware-timing")
    args = ap.parse_args(argv)
    docs_page.check(ap, args)
    with tempfile.TemporaryDirectory() as tmp:
        rows = measure(args.smoke, Path(tmp))
        where = profiles(args.smoke, Path(tmp))
    text = "\n".join([f"Measured {machine()}.", "", table(rows), "", goals(rows), "", where])
    print(text)
    docs_page.publish(args.docs, text)


if __name__ == "__main__":
    main()
