"""``facet0 params``: write or check the shipped params files from the declarations, show a node's parameters."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from facet0_ros.config.cell import CellParams
from facet0_ros.config.viewer import ViewerConfig
from msg_schemas.params import ParamSchema, render_params_file, schema_of
from msg_schemas.share import params_dir

# Nodes outside the cell's description that attach to a cell (their params files are generated alongside).
ATTACHED_NODES: dict[str, type] = {"viewer": ViewerConfig}


def node_names() -> tuple[str, ...]:
    """Every node with a params file: the cell's, then the attached ones."""
    return (*CellParams.node_names(), *ATTACHED_NODES)


def node_schema(node: str) -> ParamSchema:
    return schema_of(node, ATTACHED_NODES[node]) if node in ATTACHED_NODES else CellParams.schema(node)


def declared_in(node: str) -> str:
    return f"facet0_ros/config/{node}.py"


def rendered_files() -> dict[str, str]:
    """node -> the text its ``params/<node>.yaml`` must have."""
    return {node: render_params_file(node_schema(node), declared_in(node)) for node in node_names()}


def generate(folder: Path, check: bool = False) -> int:
    """Write (or with ``check`` only compare) ``folder/<node>.yaml`` for every node; the exit status."""
    stale = []
    for node, text in rendered_files().items():
        path = folder / f"{node}.yaml"
        current = path.read_text(encoding="utf-8") if path.is_file() else None
        if current == text:
            continue
        stale.append(str(path))
        if not check:
            path.write_text(text, encoding="utf-8")
            print(f"wrote {path}")
    if check and stale:
        print("params files differ from the declarations (run `facet0 params generate`): " + ", ".join(stale),
              file=sys.stderr)
        return 1
    if not stale:
        print(f"{folder}: every params file equals its declarations")
    return 0


def _show(args: argparse.Namespace) -> int:
    for spec in node_schema(args.node).params:
        unit = f" {spec.unit}" if spec.unit else ""
        live = ", live" if spec.live else ""
        print(f"{spec.name} = {spec.default!r}{unit}  ({spec.allowed()}{live})\n    {spec.description}")
    return 0


def add_parser(subparsers: Any) -> None:
    parser = subparsers.add_parser("params", help="the nodes' parameter declarations and the shipped params files")
    commands = parser.add_subparsers(dest="params_command", metavar="SUBCOMMAND", required=True)
    writer = commands.add_parser("generate", help="write params/<node>.yaml from the declarations in "
                                                    "facet0_ros/config/")
    writer.add_argument("--check", action="store_true", help="only check; exit 1 if a file differs")
    writer.add_argument("--dir", default="", help="the params folder (default: the shipped params/)")
    writer.set_defaults(func=lambda args: generate(Path(args.dir) if args.dir else params_dir(), args.check))
    show = commands.add_parser("show", help="a node's parameters: default, unit, range, meaning")
    show.add_argument("node", choices=node_names())
    show.set_defaults(func=_show)
