"""viewer: serves the cell to the Foxglove app over the Foxglove SDK's WebSocket server (not foxglove_bridge).

Core (:class:`facet0_ros.cores.viewer.ViewerCore`, no rclpy): the camera throttle and the derived frames (as Foxglove
``FrameTransforms`` on ``/viewer/frames``) and scene.
Node (:class:`ViewerNode`): a raw subscription to every contract topic (the CDR as it comes off the wire, never
deserialised here), a timer on the cell's clock at ``camera_rate_hz`` that opens the cameras' throttle and tells
the clients the time, and the server (:class:`facet0_ros.viewer.server.ViewerServer`: 127.0.0.1 by default, no
client publishing, services or parameters). Lockstep runs it on the cell's executor; realtime as its own process
(``viewer --ros-args --params-file params/viewer.yaml``) on the run's domain.
"""
from __future__ import annotations

import sys
import warnings
from functools import partial
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from rclpy.node import Node

from facet0_ros.config.viewer import ViewerConfig
from facet0_ros.cores.viewer import ViewerCore
from facet0_ros.plumbing import topics
from facet0_ros.plumbing.diagnostics import DiagnosticsPublisher, RateMonitor, now_seconds
from facet0_ros.plumbing.isolation import remote_services
from facet0_ros.plumbing.lifecycle import run_node
from facet0_ros.plumbing.qos import profile
from facet0_ros.plumbing.ros_params import LiveConfig, declare_parameters, overrides_to_parameters
from facet0_ros.viewer.frames import CellGeometry
from facet0_ros.viewer.live_frames import LIVE_FRAMES
from facet0_ros.viewer.scene_topics import SceneTopics
from facet0_ros.viewer.server import ExposedViewerWarning, ViewerServer, exposure_warning
from msg_schemas.contract import load_contract
from msg_schemas.params import load_params_file, schema_of
from msg_schemas.share import params_dir

NODE_NAME = "viewer"
SCHEMA = schema_of(NODE_NAME, ViewerConfig)


class ViewerNode(topics.WithoutQosEventHandlers, Node):
    """The viewer as a plain rclpy node (see the module docstring).

    Args:
        context: the rclpy context (default: the global one).
        parameter_overrides: parameter values (checked against SCHEMA).
        geometry: the cell's geometry (read from the ``task`` parameter's cell model when None).
    """

    def __init__(self, *, context: Any = None, parameter_overrides: Mapping[str, Any] | None = None,
                 geometry: CellGeometry | None = None) -> None:
        overrides = dict(parameter_overrides or {})
        SCHEMA.validate(overrides, source="parameter_overrides")
        super().__init__(NODE_NAME, context=context, parameter_overrides=overrides_to_parameters(overrides),
                         start_parameter_services=remote_services(context))
        declare_parameters(self, SCHEMA)
        config: ViewerConfig = LiveConfig(self, SCHEMA, ViewerConfig).config
        scene = SceneTopics(geometry or CellGeometry.for_task(config.task), LIVE_FRAMES) if config.scene else None
        self.core = ViewerCore(scene)
        warning = exposure_warning(config.host)
        if warning:
            self.get_logger().warning(warning)
        with warnings.catch_warnings():  # said once, in the node's log
            warnings.simplefilter("ignore", ExposedViewerWarning)
            self.server = ViewerServer(self.core.topics, config.host, config.port)
        self.get_logger().info(f"serving the cell on ws://{config.host}:{self.server.port} (Foxglove: Open "
                               f"connection, Foxglove WebSocket)")
        contract = load_contract()
        self._raw_subscriptions = [
            self.create_subscription(spec.msg_class(), spec.name, partial(self._on_message, spec.name),
                                     profile(spec.qos), raw=True)
            for spec in contract.topics]
        self.monitor = RateMonitor(config.camera_rate_hz)
        self._timer = self.create_timer(1.0 / config.camera_rate_hz, self._on_timer)
        self._diagnostics = DiagnosticsPublisher(self, self.monitor, extra=lambda: vars(self.core.counters))

    @property
    def port(self) -> int:
        """The port the server listens on (the one given, or the free one it took for 0)."""
        return self.server.port

    def _on_message(self, topic: str, data: bytes) -> None:
        now_ns = self.get_clock().now().nanoseconds
        for name, payload, log_time_ns in self.core.on_message(topic, data, now_ns, self.server.wanted):
            self.server.log(name, payload, log_time_ns)

    def _on_timer(self) -> None:
        self.monitor.tick(now_seconds(self))
        self.core.cameras.tick()
        self.server.broadcast_time(self.get_clock().now().nanoseconds)

    def destroy_node(self) -> None:
        """Stop the server (its clients are disconnected), then the node."""
        self.server.stop()
        super().destroy_node()


def viewer_parameters(params_folder: Path | str | None = None, **overrides: Any) -> dict[str, Any]:
    """``params/viewer.yaml``'s values (as ``--params-file`` gives the process) with ``overrides`` (task, port)."""
    path = Path(params_folder or params_dir()) / f"{NODE_NAME}.yaml"
    values = {**load_params_file(path, NODE_NAME), **overrides}
    SCHEMA.validate(values, source=str(path))
    return values


def lockstep_viewer(holder: dict[str, Any] | None = None, **overrides: Any) -> Callable[[Any], Any]:
    """An ``extra_nodes`` factory for a lockstep cell: the viewer on the cell's clock and executor (a lockstep
    cell is isolated: no other process can see it), kept as ``holder["viewer"]``."""
    def factory(context: Any) -> ViewerNode:
        node = ViewerNode(context=context, parameter_overrides={**viewer_parameters(**overrides),
                                                                "use_sim_time": True})
        if holder is not None:
            holder["viewer"] = node
        return node

    return factory


def main(args: Sequence[str] | None = None) -> int:
    """``viewer --ros-args --params-file params/viewer.yaml``: serve the cell on the domain's graph until Ctrl-C."""
    return run_node(SCHEMA, ViewerNode, args=args)


if __name__ == "__main__":
    sys.exit(main())
