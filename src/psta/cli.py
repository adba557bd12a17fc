"""The ``psta`` command line."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _demo(args) -> int:
    from psta.analysis.atomic import atomic_path, write_text
    from psta.analysis.law_study import chattering_markdown, chattering_table, law_demo_figure

    out = Path(args.out)
    laws = out / "laws"
    with atomic_path(laws / "schemes.png") as tmp:
        law_demo_figure(tmp)
    table = chattering_markdown(chattering_table())
    write_text(laws / "chattering.md", table + "\n")
    print(table)
    print(f"wrote {laws}/schemes.png and {laws}/chattering.md")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="psta", description="Proxy-based super-twisting control")
    sub = ap.add_subparsers(dest="command", required=True)
    demo = sub.add_parser("demo", help="the main job: law study and the paper's experiments")
    demo.add_argument("--out", default="results", help="output directory")
    demo.set_defaults(func=_demo)
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
