"""``facet0 launch [CELL_YAML] [--view]``: start the cell of a description, one process per node, until Ctrl-C."""
from __future__ import annotations

import shutil
import sys
from pathlib import Path
from typing import Any

import yaml

from facet0_ros.launch.launcher import CellDescription, Launcher, clean_exit, load_cell_description
from facet0_ros.viewer.launching import add_view_arguments, view_from_args, viewer_params_file, with_viewer
from msg_schemas.share import params_dir


def launch(path: Path | str, view: Any = None) -> int:
    """Run the cell of ``path`` until Ctrl-C or a node dies, on a domain of its own; the process exit code.
    ``view`` (``facet0_ros.viewer.launching.ViewOptions``): start the viewer beside it."""
    from facet0_ros.plumbing.domain import (  # noqa: PLC0415 (rclpy, only once a cell is to start)
        DomainBusy,
        choose_domain,
    )

    description = load_cell_description(path)
    try:
        choose_domain(say=lambda line: print(f"[launcher] {line}", flush=True))
    except DomainBusy as error:
        print(f"facet0 launch: {error}", file=sys.stderr, flush=True)
        return 2
    if view is not None:
        description, folder = _with_viewer(description, view)
        try:
            report = Launcher(description).run()
        finally:
            shutil.rmtree(folder, ignore_errors=True)
    else:
        report = Launcher(description).run()
    if report.failed_node is not None:
        return 1
    return 0 if all(clean_exit(code) for code in report.exit_codes.values()) else 1


def add_parser(subparsers: Any) -> None:
    """The ``facet0 launch [CELL_YAML]`` command."""
    parser = subparsers.add_parser("launch", help="start every node of a cell description as its own process")
    parser.add_argument("description", nargs="?", default=None,
                        help="cell description YAML (default: the shipped params/cell.yaml)")
    add_view_arguments(parser)
    parser.set_defaults(func=lambda args: launch(args.description or params_dir() / "cell.yaml", view_from_args(args)))


def _with_viewer(description: CellDescription, view: Any) -> tuple[CellDescription, Path]:
    """The cell with the viewer last, on the task cell_sim's params file names, and the temporary folder of the
    viewer's params file."""
    import tempfile  # noqa: PLC0415 (only with --view)

    sim = next((n for n in description.nodes if n.name == "cell_sim" and n.params_file is not None), None)
    task = "ram"
    if sim is not None:
        task = yaml.safe_load(sim.params_file.read_text(encoding="utf-8"))["cell_sim"]["ros__parameters"].get(
            "task", task)
    folder = Path(tempfile.mkdtemp(prefix="facet0_view_"))
    return with_viewer(description, viewer_params_file(folder, task, view)), folder
