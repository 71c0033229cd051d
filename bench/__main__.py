"""Run every ``bench/bench_*.py`` (or those named on the command line) and print their figures.

Each module exposes ``run() -> list[tuple[str, float, str]]``: (figure name, value, unit/target).
"""
from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
import time

import bench


def main() -> int:
    parser = argparse.ArgumentParser(prog="make bench", description=__doc__)
    parser.add_argument("only", nargs="*", help="module names to run (default: all bench_* modules)")
    args = parser.parse_args()
    names = sorted(m.name for m in pkgutil.iter_modules(bench.__path__) if m.name.startswith("bench_"))
    if args.only:
        names = [n for n in names if n in args.only or n.removeprefix("bench_") in args.only]
    for name in names:
        start = time.perf_counter()
        print(f"== {name}", flush=True)
        for figure, value, unit in importlib.import_module(f"bench.{name}").run():
            print(f"  {figure:<58s} {value:>12.3f}  {unit}", flush=True)
        print(f"   ({time.perf_counter() - start:.1f} s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
