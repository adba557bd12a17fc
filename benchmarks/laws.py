"""Law benchmark: steps per second (one channel, 1e6 channels) and the chattering table.

Run:  .venv/bin/python benchmarks/laws.py [--smoke]
"""

from __future__ import annotations

import argparse
import functools
import time

import numpy as np

import docs_page
import psta
from psta._jax import configure_process, jax, jnp
from psta.analysis.law_study import GAINS, chattering_markdown, chattering_table
from psta.laws.psta import SCHEMES, psta_init, psta_params, psta_step


def _best(fn, repeat=3):
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t0)
    return best


def scan_rate(scheme: str, channels: int, n_steps: int) -> float:
    """Channel-steps per second of ``psta_step`` inside one ``lax.scan``."""
    p = psta_params(h=1e-3, **GAINS)
    step = functools.partial(psta_step, scheme=scheme)
    sig = jnp.sin(jnp.linspace(0.0, 6.0, channels))

    @jax.jit
    def run(p):
        def body(state, k):
            state, _u = step(p, state, sig * jnp.cos(1e-3 * k))
            return state, None

        return jax.lax.scan(body, psta_init(p, (channels,)), jnp.arange(n_steps))[0].u

    run(p).block_until_ready()
    return channels * n_steps / _best(lambda: run(p))


def wrapper_rate(n: int) -> float:
    """Calls per second of the stateful wrapper ``psta.PSTA.step`` from Python."""
    law = psta.PSTA(h=1e-3, **GAINS)
    law.step(0.0)
    t0 = time.perf_counter()
    for k in range(n):
        law.step(np.sin(1e-3 * k))
    return n / (time.perf_counter() - t0)


def main(argv=None) -> None:
    configure_process()  # a psta program: float64 and psta's XLA options
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--smoke", action="store_true", help="tiny sizes (CI)")
    docs_page.add_argument(ap, "results/laws.md", "laws-bench")
    args = ap.parse_args(argv)
    docs_page.check(ap, args)
    n1, nb, steps_b, calls = (1000, 1000, 2, 100) if args.smoke else (200_000, 1_000_000, 20, 5000)
    lines = [f"jax {jax.__version__}, {jax.devices()[0].platform}, float64\n",
             "| scheme | 1 channel, steps/s (scan) | "
             f"{nb:.0e} channels, channel-steps/s | wall per batched step |",
             "|---|---:|---:|---:|"]
    for s in SCHEMES:
        r1 = scan_rate(s, 1, n1)
        rb = scan_rate(s, nb, steps_b)
        lines.append(f"| {s} | {r1:.3g} | {rb:.3g} | {nb / rb * 1e3:.1f} ms |")
    lines.append(f"\nStateful wrapper `psta.PSTA.step` from Python: {wrapper_rate(calls):.3g} "
                 "calls/s.\n")
    steps = (1e-3, 2e-2) if args.smoke else (1e-3, 5e-3, 1e-2, 2e-2)
    lines += ["Steady-state peak-to-peak of u on p'' = u + 2 (20 s, last 5 s):\n",
              chattering_markdown(chattering_table(steps))]
    print("\n".join(lines))
    docs_page.publish(args.docs, "\n".join(lines))


if __name__ == "__main__":
    main()
