"""The viewer's cost: the realtime cell without it, then with it and one connected Foxglove client, in one run.

Figures: the controller's period p50/p99 and missed deadlines in both runs and the p99's rise (target: at most
0.5 ms), the viewer process's CPU share, the machine's load (the probe's share includes the client's: both run in
this process; "other work" is what else runs on the machine), and what the client received. The client subscribes
to every topic the shipped layout names (the three views at the viewer's camera rate, the wrench, the 3-D scene) and
to the transform tree (``/viewer/frames``, which the app's 3-D panel reads without the layout naming it).
"""
from __future__ import annotations

import socket
import threading
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

from bench.bench_cell import CellBenchConfig, Figure, run_realtime_cell
from facet0_ros.viewer.client import FoxgloveClient
from facet0_ros.viewer.launching import ViewOptions, viewer_params_file, with_viewer
from facet0_ros.viewer.layout import layout_topics
from facet0_ros.viewer.live_frames import FRAMES

_KEPT = ("controller period p50", "controller period p99 (node, median", "controller period p99 (node, worst",
         "controller missed deadlines in the window", "realtime factor", "CPU, whole machine busy", "CPU, viewer",
         "CPU, this probe", "CPU, other work")
_CONNECT_TIMEOUT_S = 60.0


def _watched() -> list[str]:
    """What the app's panels subscribe to with the shipped layout: its topics and the tree."""
    return [*layout_topics(), FRAMES]


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


class _Watcher:
    """Connects a client once the viewer listens (it starts with the cell) and subscribes to the layout's topics."""

    def __init__(self, port: int) -> None:
        self.port, self.client, self.error = port, None, ""
        self._thread = threading.Thread(target=self._connect, daemon=True)

    def _connect(self) -> None:
        deadline = time.monotonic() + _CONNECT_TIMEOUT_S
        while time.monotonic() < deadline:
            try:
                self.client = FoxgloveClient(f"ws://127.0.0.1:{self.port}")
                break
            except OSError:
                time.sleep(0.5)
        if self.client is None or not self.client.wait_for(_watched()):
            self.error = "the viewer did not advertise the layout's topics and the tree"
            return
        self.client.subscribe(_watched())

    @contextmanager
    def watching(self) -> Iterator[None]:
        self._thread.start()
        try:
            yield
        finally:
            self._thread.join(timeout=_CONNECT_TIMEOUT_S)
            if self.client is not None:
                self.client.close()


def _kept(figures: list[Figure], label: str) -> list[Figure]:
    return [(f"{label}: {name}", value, unit) for name, value, unit in figures if name.startswith(_KEPT)]


def _value(figures: list[Figure], prefix: str) -> float:
    return next(value for name, value, _ in figures if name.startswith(prefix))


def run() -> list[Figure]:
    config = CellBenchConfig.from_environment()
    without = run_realtime_cell(config)
    watcher = _Watcher(_free_port())

    def add_viewer(description: Any, work_dir: Path) -> tuple[Any, Any]:
        params = viewer_params_file(work_dir, config.task, ViewOptions(port=watcher.port))
        return with_viewer(description, params), watcher.watching()

    with_view = run_realtime_cell(config, viewer=add_viewer)
    p99 = "controller period p99 (node, median"
    received = float(len(watcher.client.received)) if watcher.client is not None else 0.0
    return [
        *_kept(without, "without viewer"),
        *_kept(with_view, "with viewer + 1 client"),
        ("controller period p99 rise with the viewer", _value(with_view, p99) - _value(without, p99),
         "ms (target <= 0.5)"),
        ("messages the client received", received, f"from connecting to the shutdown ({watcher.error or 'connected'})"),
    ]
