"""The viewer's Foxglove WebSocket server (foxglove-sdk; no rclpy): one ``cdr`` channel per topic with its ``ros2msg``
schema, the one the bags carry, so the Foxglove app decodes a live cell as it decodes its bags; a topic of a type
the SDK defines (``foxglove.FrameTransforms``) gets the SDK's schema and encoding (protobuf) instead.

Safe by default: it binds 127.0.0.1 unless told otherwise (and then warns), and it offers clients nothing but to
subscribe: no client publishing, no services, no parameters (only the ``time`` capability, so the app follows the
cell's clock). Whatever a client sends beyond subscribe and unsubscribe is refused by the SDK's server without
reaching the cell.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Iterable

import foxglove
from foxglove import messages
from foxglove.websocket import Capability

from facet0_ros.bag.definitions import message_definition
from facet0_ros.config.viewer import LOCALHOST
from facet0_ros.viewer.launching import ViewerError

SERVER_NAME = "facet0 viewer"
SDK_PREFIX = "foxglove."  # a type of foxglove.messages: its schema (protobuf) and the SDK's own encoding
CAPABILITIES = (Capability.Time,)  # never ClientPublish, Services or Parameters: a viewer must not move the arm


class ExposedViewerWarning(UserWarning):
    """The viewer listens on an address other hosts can reach."""


@dataclass(frozen=True)
class ServedTopic:
    """A topic the server advertises: its name and ``pkg/msg/Type`` (or an SDK schema's ``foxglove.Name``)."""

    name: str
    type: str


def exposure_warning(host: str) -> str | None:
    """The warning for a bind address other than 127.0.0.1 (None for it)."""
    if host == LOCALHOST:
        return None
    return (f"the viewer listens on {host}: anyone who reaches this port sees the cell (cameras, poses, forces); "
            f"it offers no publishing, services or parameters, but it is not authenticated")


class ViewerServer:
    """A started Foxglove WebSocket server and a channel per topic.

    Args:
        topics: what it advertises.
        host: bind address (a warning unless 127.0.0.1); port: TCP port (0: a free one).
        playback_time_range: (start ns, end ns) of a bag being served, which the app shows as a timeline
            (the server then offers playback control: play, pause, seek, speed; ``listener`` answers them).
        listener: a ``foxglove.websocket.ServerListener`` (the bag player's playback control).
        backlog: messages queued per client before the oldest is dropped (the SDK's default 1024 keeps a live
            view fresh; a bag played faster than real time may want more).
    """

    def __init__(self, topics: Iterable[ServedTopic], host: str = LOCALHOST, port: int = 8765,
                 playback_time_range: tuple[int, int] | None = None, listener: object = None,
                 backlog: int | None = None) -> None:
        message = exposure_warning(host)
        if message:
            warnings.warn(message, ExposedViewerWarning, stacklevel=2)
        self.context = foxglove.Context()
        self.channels = {topic.name: self._channel(topic) for topic in topics}
        try:
            self.server = foxglove.start_server(
                name=SERVER_NAME, host=host, port=port, capabilities=list(CAPABILITIES), supported_encodings=["cdr"],
                context=self.context, playback_time_range=playback_time_range, server_listener=listener,
                message_backlog_size=backlog)
        except RuntimeError as error:  # foxglove's FoxgloveError: the address is taken or cannot be bound
            for channel in self.channels.values():
                channel.close()
            raise ViewerError(f"the viewer cannot listen on {host}:{port} ({error}); choose another port "
                              f"(--view-port, --port, or the viewer's port parameter; 0 takes a free one)") from None

    def _channel(self, topic: ServedTopic) -> foxglove.Channel:
        if topic.type.startswith(SDK_PREFIX):
            schema = getattr(messages, topic.type[len(SDK_PREFIX):]).get_schema()
            return foxglove.Channel(topic.name, schema=schema, message_encoding=schema.encoding, context=self.context)
        schema = foxglove.Schema(name=topic.type, encoding="ros2msg",
                                 data=message_definition(topic.type).encode("utf-8"))
        return foxglove.Channel(topic.name, schema=schema, message_encoding="cdr", context=self.context)

    @property
    def port(self) -> int:
        return self.server.port

    def wanted(self, topic: str) -> bool:
        """Whether a client subscribes to ``topic`` (a message nobody subscribes to need not be made)."""
        channel = self.channels.get(topic)
        return channel is not None and channel.has_sinks()

    def log(self, topic: str, data: bytes, log_time_ns: int) -> None:
        """Send one serialised message (CDR, or the SDK's protobuf) to the clients subscribed to ``topic`` (nothing
        for a topic it does not serve)."""
        channel = self.channels.get(topic)
        if channel is not None:
            channel.log(data, log_time=log_time_ns)

    def broadcast_time(self, time_ns: int) -> None:
        """Tell the clients the cell's time (sim time in lockstep)."""
        self.server.broadcast_time(time_ns)

    def stop(self) -> None:
        """Close every channel and stop the server (clients are disconnected)."""
        self.server.stop()
        for channel in self.channels.values():
            channel.close()
