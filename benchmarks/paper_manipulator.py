"""The paper's aerial-manipulator experiment (Section V) in MuJoCo.

``manipulator-ellipse`` at 100 Hz and 1 kHz: position error statistics over
the whole window and per period (arm still / arm moving), evo's position RPE
(delta 1 s), control effort.  Goal: PSTA's maximum ``|p - p_d|`` below 9 mm
with the arm moving, and lower than the SMC's.

Run:  .venv/bin/python benchmarks/paper_manipulator.py [--smoke] [--controllers ...]
"""

from __future__ import annotations

import argparse

import docs_page
from psta._jax import configure_process
from psta.analysis.tables import COLUMNS, comparison_table, gains_markdown, period_columns


def main(argv=None) -> None:
    configure_process()  # a psta program: float64 and psta's XLA options
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--smoke", action="store_true", help="short run (CI)")
    ap.add_argument("--controllers", default="psta,psta-obs,smc,mpc")
    docs_page.add_argument(ap, "results/paper.md", "paper-manipulator")
    args = ap.parse_args(argv)
    docs_page.check(ap, args)
    extra = (["duration_s=3", "metrics_window_s=[2, 3]",
              "metrics_periods_s={arm_still=[2, 2.5], arm_moving=[2.5, 3]}",
              "manipulator.start_s=2.5"] if args.smoke else [])
    cols = {k: COLUMNS[k] for k in ("pos RMSE [mm]", "pos max [mm]", "TV moment [N m/s]")}
    cols |= period_columns("arm_still") | period_columns("arm_moving")
    table, gains = comparison_table(("manipulator-ellipse",), args.controllers.split(","),
                                    columns=cols, extra=extra)
    print(table)
    docs_page.publish(args.docs, table)
    print("\nGains used:\n")
    print(gains_markdown(gains))


if __name__ == "__main__":
    main()
