"""The paper's numerical experiment (Section IV): PSTA against the conventional SMC.

Both vehicles (``paper-circle``: J = 0.1 I; ``paper-circle-platform``: the
platform's true J with the controllers' model J = 0.1 I), 100 Hz and 1 kHz,
metrics over the scenario's window [10, 20] s.

Run:  .venv/bin/python benchmarks/paper_numerical.py [--smoke] [--controllers psta,smc]
"""

from __future__ import annotations

import argparse

import docs_page
from psta._jax import configure_process
from psta.analysis.tables import comparison_table, gains_markdown


def main(argv=None) -> None:
    configure_process()  # a psta program: float64 and psta's XLA options
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--smoke", action="store_true", help="2 s runs (CI)")
    ap.add_argument("--controllers", default="psta,psta-obs,smc")
    docs_page.add_argument(ap, "results/paper.md", "paper-numerical")
    args = ap.parse_args(argv)
    docs_page.check(ap, args)
    extra = ["duration_s=2", "metrics_window_s=[1, 2]"] if args.smoke else []
    table, gains = comparison_table(("paper-circle", "paper-circle-platform"),
                                    args.controllers.split(","), extra=extra)
    print(table)
    docs_page.publish(args.docs, table)
    print("\nGains used:\n")
    print(gains_markdown(gains))


if __name__ == "__main__":
    main()
