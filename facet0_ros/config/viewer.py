"""viewer parameters: where its WebSocket server listens, the camera rate it serves, the task it shows."""
from __future__ import annotations

from dataclasses import dataclass

from facet0_sim.tasks import TASKS
from msg_schemas.params import check_config, param

LOCALHOST = "127.0.0.1"


@dataclass(frozen=True)
class ViewerConfig:
    """viewer settings."""

    host: str = param(LOCALHOST, "address the Foxglove WebSocket server binds to; anything but 127.0.0.1 lets "
                                 "whoever reaches the port see the cell (the viewer warns)")
    port: int = param(8765, "TCP port of the WebSocket server (0: any free port; the Foxglove app's default is 8765)",
                      range=(0, 65535))
    camera_rate_hz: float = param(5.0, "rate at which each camera's images and camera info are served (timers on "
                                       "the cell's clock; the cameras publish 15 Hz)", unit="Hz", range=(0.1, 15.0))
    task: str = param("ram", "the task whose fixture the 3-D scene shows (facet0 run and launch pass theirs)",
                      choices=TASKS.names())
    scene: bool = param(True, "serve the transform tree and the 3-D scene (/tf, /tf_static, /viewer/scene, "
                              "/viewer/plan, /viewer/force)")

    def __post_init__(self) -> None:
        check_config(self)
