"""The viewer beside a realtime cell: its node added to a cell description, with a params file of the run's options
(no rclpy). The viewer then runs as its own process on the run's domain, like every other node of the cell."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import yaml

from facet0_ros.config.viewer import LOCALHOST
from facet0_ros.launch.launcher import CellDescription, NodeSpec
from msg_schemas.share import params_dir

NODE_NAME = "viewer"


class ViewerError(OSError):
    """The viewer could not start its server (the port is taken): what to do, for the user."""


@dataclass(frozen=True)
class ViewOptions:
    """``--view``: where the viewer listens (``--view-host``, ``--view-port``)."""

    host: str = LOCALHOST
    port: int = 8765

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise ValueError(f"--view-port {self.port} out of range [0, 65535]")


def viewer_params_file(work_dir: Path, task: str, view: ViewOptions, params_folder: Path | None = None) -> Path:
    """A copy of ``params/viewer.yaml`` in ``work_dir`` with the run's task, host and port."""
    source = Path(params_folder or params_dir()) / f"{NODE_NAME}.yaml"
    values = yaml.safe_load(source.read_text(encoding="utf-8"))
    values[NODE_NAME]["ros__parameters"].update({"task": task, "host": view.host, "port": view.port})
    path = Path(work_dir).resolve() / f"{NODE_NAME}.yaml"
    path.write_text(yaml.safe_dump(values), encoding="utf-8")
    return path


def with_viewer(description: CellDescription, params_file: Path) -> CellDescription:
    """``description`` with the viewer started last (its params ``params_file``)."""
    node = NodeSpec(name=NODE_NAME, executable=NODE_NAME, params_file=params_file)
    return dataclasses.replace(description, nodes=(*description.nodes, node))


def add_view_arguments(parser: object) -> None:
    """``--view``, ``--view-host``, ``--view-port`` on a command's parser."""
    parser.add_argument("--view", action="store_true",
                        help="serve the cell to the Foxglove app (ws://HOST:PORT; README: Watching the cell)")
    parser.add_argument("--view-host", default=LOCALHOST,
                        help="address the viewer binds to (default 127.0.0.1; another lets anyone who reaches the "
                             "port see the cell)")
    parser.add_argument("--view-port", type=int, default=8765, help="the viewer's port (default 8765)")


def view_from_args(args: object) -> ViewOptions | None:
    """The ``--view`` options of parsed ``args`` (None without ``--view``)."""
    return ViewOptions(args.view_host, args.view_port) if args.view else None
