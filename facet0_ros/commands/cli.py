"""The ``facet0`` command line: one sub-command group per module, each adding its own parser.

A group module exposes ``add_parser(subparsers) -> None``; the parser it adds sets
``func(args) -> int`` as its default. Groups are imported only when ``facet0`` runs.
"""
from __future__ import annotations

import argparse
import importlib
import sys
from typing import Sequence

# (group name, module providing add_parser). Add one line per group.
COMMAND_GROUPS: tuple[tuple[str, str], ...] = (
    ("cell", "facet0_ros.commands.cell"),
    ("launch", "facet0_ros.launch.command"),
    ("bag", "facet0_ros.bag.cli"),
    ("topic", "facet0_ros.topic_tools.cli"),
    ("run", "facet0_ros.commands.run"),
    ("params", "facet0_ros.config.cli"),
    ("demos", "facet0_ros.demos.cli"),
    ("rollouts", "facet0_ros.demos.rollouts"),
    ("refine", "facet0_ros.commands.refine"),
    ("dagger", "facet0_ros.commands.dagger"),
    ("adapt", "facet0_ros.commands.adapt"),
    ("dataset", "facet0_policy.data.cli"),
    ("train", "facet0_policy.train.cli"),
    ("view", "facet0_ros.viewer.cli"),
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="facet0",
        description="Facet-0 Cell: run, record, inspect and test a precision-assembly robot cell.",
    )
    subparsers = parser.add_subparsers(dest="group", metavar="COMMAND", required=True)
    for _, module_name in COMMAND_GROUPS:
        importlib.import_module(module_name).add_parser(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
