"""``facet0 view BAG``: a recorded bag served to the Foxglove app on its timeline (no rclpy).

The server advertises every topic of the bag with its recorded schema and ``playback_time_range`` = the bag's span,
so the app shows a timeline; it answers the app's play, pause, seek and speed requests (:class:`BagPlayback` is
the server's listener) and sends each message at its recorded log time, divided by the speed. A bag recorded
without the bag-only topics (``facet0 demos record``, older bags) gets them derived as it plays, on the fixture of
the task its ``/sim/task_frames`` names. The tree goes to the app as a live view's: Foxglove ``FrameTransforms`` on
``/viewer/frames``, each recorded ``/tf`` and ``/tf_static`` message decoded and encoded again (same values, same
stamps); the bag's own ``/tf`` and ``/tf_static`` are not advertised.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator

from foxglove.websocket import PlaybackCommand, PlaybackState, PlaybackStatus

from facet0_ros.bag.reader import BagMessage, BagReader
from facet0_ros.config.viewer import LOCALHOST
from facet0_ros.viewer.frames import CellGeometry
from facet0_ros.viewer.live_frames import FRAMES, FRAMES_TYPE, LIVE_FRAMES, RECORDED_FRAMES, from_tf, live_bag_topics
from facet0_ros.viewer.scene_topics import TF, SceneTopics
from facet0_ros.viewer.server import ServedTopic, ViewerServer
from msg_schemas.contract import load_contract
from msg_schemas.wire.fields import status_values
from msg_schemas.wire.task import TASK_FRAMES

_IDLE_S = 0.05
BACKLOG = 16384  # messages per client: a bag played at 10 x sends ~2500 a second; none dropped for a slow client


@dataclass
class PlaybackPosition:
    """Where the playback is: bag time (ns), speed, playing or not, and a pending seek (ns or None)."""

    time_ns: int
    speed: float = 1.0
    playing: bool = True
    seek_ns: int | None = None


class BagPlayback:
    """Serves one bag; :meth:`run` plays it until ``stop`` is set (or its end, unless ``loop``).

    Args:
        bag: the bag directory or .mcap file.
        host, port: where the server listens (127.0.0.1 unless told otherwise).
        speed: initial playback speed; loop: start again at the end.
    """

    def __init__(self, bag: Path, host: str = LOCALHOST, port: int = 8765, speed: float = 1.0,
                 loop: bool = False) -> None:
        self.reader = BagReader(Path(bag))
        metadata = self.reader.metadata()
        self.start_ns = metadata.starting_time_ns
        self.end_ns = metadata.starting_time_ns + metadata.duration_ns
        self.loop = loop
        self.position = PlaybackPosition(self.start_ns, speed)
        self._lock = threading.Lock()
        recorded = self.reader.topics()
        topics = [ServedTopic(name, info.type) for name, info in sorted(recorded.items())
                  if name not in RECORDED_FRAMES]
        if set(RECORDED_FRAMES) & set(recorded):
            topics.append(ServedTopic(FRAMES, FRAMES_TYPE))
        self._derive = self._scene_for_bag()
        self.derived_topics: tuple[ServedTopic, ...] = ()
        if self._derive is not None:
            self.derived_topics = live_bag_topics(load_contract())
            topics += self.derived_topics
        self.server = ViewerServer(topics, host, port, playback_time_range=(self.start_ns, self.end_ns),
                                   listener=self, backlog=BACKLOG)

    def _scene_for_bag(self) -> Callable[[str, bytes, int], list] | None:
        """A deriver of the bag-only topics when the bag lacks them but has their inputs (None otherwise)."""
        topics = self.reader.topics()
        if TF in topics or "/joint_states" not in topics or TASK_FRAMES not in topics:
            return None
        from facet0_ros.bag.typestore import typestore  # noqa: PLC0415 (rosbags: only for such a bag)

        first = next(self.reader.messages([TASK_FRAMES]), None)
        if first is None:
            return None
        task = status_values(typestore().deserialize_cdr(first.data, first.type)).get("task", "")
        return SceneTopics(CellGeometry.for_task(task), LIVE_FRAMES).on_message if task else None

    def _send(self, message: BagMessage) -> int:
        """Send one recorded message (a recorded /tf or /tf_static as FrameTransforms on FRAMES, when a client
        subscribes to it) and what is derived from it; the number of messages played (the recorded one counts)."""
        if message.topic not in RECORDED_FRAMES:
            self.server.log(message.topic, message.data, message.log_time_ns)
        elif self.server.wanted(FRAMES):  # no client for the tree: no re-encoding
            self.server.log(FRAMES, from_tf(message.data), message.log_time_ns)
        derived = self._derive(message.topic, message.data, message.log_time_ns) if self._derive is not None else []
        for topic, data, log_time_ns in derived:
            self.server.log(topic, data, log_time_ns)
        return 1 + len(derived)

    # -- the app's requests (the server's thread) ----------------------------------------------------------------
    def on_playback_control_request(self, request: object) -> PlaybackState:
        with self._lock:
            position = self.position
            if request.playback_speed and request.playback_speed > 0:
                position.speed = float(request.playback_speed)
            if request.seek_time is not None:
                position.seek_ns = min(max(int(request.seek_time), self.start_ns), self.end_ns)
                position.time_ns = position.seek_ns
            position.playing = request.playback_command == PlaybackCommand.Play
            return self._state(request.request_id, did_seek=request.seek_time is not None)

    def _state(self, request_id: str | None = None, did_seek: bool = False) -> PlaybackState:
        position = self.position
        if position.time_ns >= self.end_ns and not self.loop:
            status = PlaybackStatus.Ended
        else:
            status = PlaybackStatus.Playing if position.playing else PlaybackStatus.Paused
        return PlaybackState(status=status, current_time=position.time_ns, playback_speed=position.speed,
                             did_seek=did_seek, request_id=request_id)

    # -- playing (the caller's thread) --------------------------------------------------------------------------
    def _messages_from(self, start_ns: int) -> Iterator[BagMessage]:
        return self.reader.messages(start_ns=start_ns)

    def run(self, stop: threading.Event, say: Callable[[str], None] = lambda line: None) -> int:
        """Play until ``stop`` is set (or the end, without ``loop``); the number of messages sent (derived ones
        included)."""
        say(f"serving {self.reader.bag_dir} on ws://127.0.0.1:{self.server.port} "
            f"({(self.end_ns - self.start_ns) / 1e9:.1f} s; Foxglove: Open connection, Foxglove WebSocket)")
        sent = 0
        messages = self._messages_from(self.start_ns)
        anchor_wall, anchor_bag = time.monotonic(), self.start_ns
        pending: BagMessage | None = None
        while not stop.is_set():
            with self._lock:
                position = self.position
                if position.seek_ns is not None:
                    messages, pending = self._messages_from(position.seek_ns), None
                    anchor_wall, anchor_bag, position.seek_ns = time.monotonic(), position.time_ns, None
                playing, speed = position.playing, position.speed
            if not playing:
                anchor_wall, anchor_bag = time.monotonic(), position.time_ns
                stop.wait(_IDLE_S)
                continue
            pending = pending or next(messages, None)
            if pending is None:
                if not self.loop:
                    with self._lock:
                        position.time_ns, position.playing = self.end_ns, False
                    self.server.server.broadcast_playback_state(self._state())
                    return sent
                with self._lock:
                    position.seek_ns, position.time_ns = self.start_ns, self.start_ns
                continue
            due = anchor_wall + (pending.log_time_ns - anchor_bag) / 1e9 / speed
            wait = due - time.monotonic()
            if wait > 0:
                stop.wait(min(wait, _IDLE_S))
                continue
            sent += self._send(pending)
            self.server.broadcast_time(pending.log_time_ns)
            with self._lock:
                position.time_ns = pending.log_time_ns
            pending = None
        return sent

    def close(self) -> None:
        self.server.stop()
