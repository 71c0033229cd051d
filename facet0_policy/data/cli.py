"""``facet0 dataset``: build a training dataset from bags, and show what one holds."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, Callable

PROG = "facet0 dataset"


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``dataset`` command group (imports nothing heavy: the commands do, when run)."""
    parser = subparsers.add_parser("dataset", help="build and inspect training datasets from bags",
                                   description=__doc__)
    commands = parser.add_subparsers(dest="dataset_command", metavar="VERB", required=True)

    build = commands.add_parser("build", help="build or update a dataset from bags (one bag = one episode)")
    build.add_argument("bags", nargs="+", type=Path, metavar="BAG_DIR",
                       help="bag directories, or directories holding bags")
    build.add_argument("-o", "--output", type=Path, required=True, metavar="DATASET", help="the dataset directory")
    build.add_argument("--val-fraction", type=float, default=0.1, metavar="F",
                       help="share of episodes in the validation split, chosen by episode id (default 0.1)")
    build.add_argument("--include-failed", action="store_true",
                       help="keep failed trials (labelled success: false) instead of excluding them")
    build.add_argument("--no-progress", action="store_true", help="no progress bar")
    build.set_defaults(func=_guarded("build", _build))

    info = commands.add_parser("info", help="episodes, samples, rejections, statistics and size of a dataset")
    info.add_argument("dataset", type=Path, metavar="DATASET")
    info.add_argument("--plot", type=Path, metavar="PNG", help="also draw one sample into this PNG")
    info.add_argument("--sample", type=int, help="the sample --plot draws (default: the middle one)")
    info.set_defaults(func=_guarded("info", _info))


def _guarded(verb: str, func: Callable[[Any], int]) -> Callable[[Any], int]:
    """A user error prints ``facet0 dataset VERB: error: ...`` (one line) and returns 1."""

    def command(args: Any) -> int:
        try:
            return int(func(args) or 0)
        except (ValueError, OSError, KeyError) as error:
            print(f"{PROG} {verb}: error: {error}", file=sys.stderr)
            return 1

    return command


def _build(args: argparse.Namespace) -> int:
    from tqdm import tqdm  # noqa: PLC0415 (only the build draws a progress bar)

    from facet0_policy.data.build import BuildOptions, build_dataset  # noqa: PLC0415 (keeps `facet0 --help` fast)

    def progress(bags: list) -> Any:
        return tqdm(bags, desc="episodes", unit="bag", file=sys.stderr, disable=args.no_progress)

    options = BuildOptions(val_fraction=args.val_fraction, include_failed=args.include_failed)
    report = build_dataset(args.bags, args.output, options, progress=progress)
    print(report.summary())
    return 1 if report.skipped else 0


def _info(args: argparse.Namespace) -> int:
    from facet0_policy.data.info import dataset_info, format_info, plot_sample  # noqa: PLC0415 (keeps `facet0 --help` fast)

    print(format_info(dataset_info(args.dataset)))
    if args.plot:
        index = plot_sample(args.dataset, args.plot, args.sample)
        print(f"sample {index} drawn to {args.plot}")
    return 0
