"""The viewer's rules (no rclpy, no server): which contract messages to serve as they are, which to throttle, and
the bag-only topics derived from them (:class:`facet0_ros.viewer.scene_topics.SceneTopics`)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

from facet0_ros.viewer.live_frames import live_bag_topics
from facet0_ros.viewer.scene_topics import Output, SceneTopics
from facet0_ros.viewer.server import ServedTopic
from msg_schemas.contract import Contract, load_contract

CAMERA_PREFIX = "/camera/"


def served_topics(contract: Contract | None = None, scene: bool = True) -> tuple[ServedTopic, ...]:
    """What a viewer advertises: every contract topic, and the bag-only topics when it serves the scene (the tree as
    Foxglove ``FrameTransforms``, :mod:`facet0_ros.viewer.live_frames`)."""
    contract = contract or load_contract()
    return (*(ServedTopic(spec.name, spec.type) for spec in contract.topics),
            *(live_bag_topics(contract) if scene else ()))


@dataclass
class ViewerCounters:
    """Messages served, camera messages held back by the throttle, and messages the scene could not use."""

    served: int = 0
    throttled: int = 0
    scene_errors: int = 0


@dataclass
class CameraThrottle:
    """Lets one message per camera topic through per :meth:`tick` (a timer at the served rate on the cell's clock)."""

    topics: Sequence[str]
    _open: set[str] = field(default_factory=set)

    def tick(self) -> None:
        self._open = set(self.topics)

    def admit(self, topic: str) -> bool:
        if topic in self._open:
            self._open.discard(topic)
            return True
        return False


class ViewerCore:
    """What the viewer serves of each message.

    Args:
        scene: the derived topics' maker (None: serve the contract topics only), made with
            ``frames=LIVE_FRAMES`` (the tree as the topics it advertises).
        contract: the topic contract (default: the shipped one).
    """

    def __init__(self, scene: SceneTopics | None, contract: Contract | None = None) -> None:
        self.scene = scene
        self.topics = served_topics(contract, scene is not None)
        self.cameras = CameraThrottle([t.name for t in self.topics if t.name.startswith(CAMERA_PREFIX)])
        self.counters = ViewerCounters()

    def on_message(self, topic: str, data: bytes, log_time_ns: int,
                   wanted: Callable[[str], bool] = lambda topic: True) -> list[Output]:
        """The messages to send for one contract message: itself (unless a camera's throttle holds it back, or no
        client wants it) and what the scene derives from it (an input read only for derived topics nobody wants is
        skipped: FK and encoding cost nothing while no client watches the 3-D panel)."""
        out: list[Output] = []
        if topic.startswith(CAMERA_PREFIX) and not self.cameras.admit(topic):
            self.counters.throttled += 1
        elif wanted(topic):
            out.append((topic, data, log_time_ns))
        outputs = self.scene.only_output(topic) if self.scene is not None else ()
        if self.scene is not None and topic in self.scene.inputs and (not outputs or any(map(wanted, outputs))):
            errors = self.scene.errors
            out += [o for o in self.scene.on_message(topic, data, log_time_ns) if wanted(o[0])]
            self.counters.scene_errors += self.scene.errors - errors
        self.counters.served += len(out)
        return out
