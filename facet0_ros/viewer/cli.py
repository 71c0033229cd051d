"""``facet0 view``: serve a running realtime cell (``--domain N``) or a recorded bag (``BAG``) to the Foxglove app."""
from __future__ import annotations

import argparse
import os
import sys
import threading
from typing import Any

from facet0_ros.config.viewer import LOCALHOST

_DOMAIN_ID = "ROS_DOMAIN_ID"
_DISCOVERY_RANGE = "ROS_AUTOMATIC_DISCOVERY_RANGE"


def _say(line: str) -> None:
    print(f"facet0 view: {line}", file=sys.stderr, flush=True)


def view_bag(args: argparse.Namespace) -> int:
    """Serve ``args.bag`` on its timeline until its end (or Ctrl-C; ``--loop``: until Ctrl-C)."""
    from facet0_ros.bag.errors import BagError  # noqa: PLC0415 (the bag tools: only for this command)
    from facet0_ros.viewer.bag_view import BagPlayback  # noqa: PLC0415 (the Foxglove SDK: only for this command)
    from facet0_ros.viewer.server import exposure_warning  # noqa: PLC0415 (as above)

    warning = exposure_warning(args.host)
    if warning:
        _say(f"WARNING: {warning}")
    try:
        playback = BagPlayback(args.bag, args.host, args.port, args.speed, args.loop)
    except (BagError, OSError, ValueError) as error:
        _say(f"error: {error}")
        return 1
    stop = threading.Event()
    try:
        sent = playback.run(stop, say=_say)
        _say(f"sent {sent} messages; the end of the bag")
    except KeyboardInterrupt:
        stop.set()
    finally:
        playback.close()
    return 0


def view_domain(args: argparse.Namespace) -> int:
    """Attach the viewer node to the realtime cell on ROS domain ``args.domain`` (this host) until Ctrl-C."""
    from facet0_ros.nodes.viewer_node import SCHEMA, ViewerNode  # noqa: PLC0415 (rclpy and the SDK: only for this command)
    from facet0_ros.plumbing.lifecycle import run_node  # noqa: PLC0415 (rclpy: only for this command)

    os.environ[_DOMAIN_ID] = str(args.domain)
    os.environ.setdefault(_DISCOVERY_RANGE, "LOCALHOST")  # as facet0 run and launch keep their cells
    _say(f"attaching to {_DOMAIN_ID}={args.domain}; serving on ws://{args.host}:{args.port}")
    return run_node(SCHEMA, ViewerNode, args=["viewer", "--ros-args", "-p", f"task:={args.task}",
                                             "-p", f"host:={args.host}", "-p", f"port:={args.port}"])


def _command(args: argparse.Namespace) -> int:
    if (args.bag is None) == (args.domain is None):
        _say("error: give a BAG to serve, or --domain N to attach to a running realtime cell (not both)")
        return 2
    if args.domain is not None and not 0 <= args.domain <= 232:
        _say(f"error: --domain {args.domain} out of range [0, 232]")
        return 2
    return view_bag(args) if args.bag is not None else view_domain(args)


def add_parser(subparsers: Any) -> None:
    """The ``facet0 view`` command."""
    parser = subparsers.add_parser("view", help="serve a running cell or a bag to the Foxglove app (WebSocket)")
    parser.add_argument("bag", nargs="?", default=None, help="a bag to serve on its timeline")
    parser.add_argument("--domain", type=int, default=None,
                        help="attach to the realtime cell on this ROS domain (facet0 run and launch print theirs)")
    parser.add_argument("--task", default="ram", help="with --domain: the cell's task (its fixture in the 3-D scene)")
    parser.add_argument("--host", default=LOCALHOST,
                        help="address to bind (default 127.0.0.1; another lets whoever reaches the port see the cell)")
    parser.add_argument("--port", type=int, default=8765, help="TCP port (default 8765, the app's default)")
    parser.add_argument("--speed", type=float, default=1.0, help="BAG: playback speed (the app can change it)")
    parser.add_argument("--loop", action="store_true", help="BAG: start again at the end")
    parser.set_defaults(func=_command)
