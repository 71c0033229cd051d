"""A minimal client of the Foxglove WebSocket protocol (subprotocol foxglove.sdk.v1) on ``websockets`` (tests, bench).

It reads the server's ``serverInfo`` and ``advertise`` messages, subscribes to channels by topic, and keeps every
message data frame (opcode 1) it receives, decoded with the channel's advertised schema: ``ros2msg`` (CDR) by
rosbags, ``protobuf`` (a base64 ``FileDescriptorSet``, as the SDK advertises its own schemas) by ``protobuf``.
"""
from __future__ import annotations

import base64
import json
import struct
import threading
import time
from contextlib import ExitStack
from dataclasses import dataclass, field
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

SUBPROTOCOL = "foxglove.sdk.v1"  # what the SDK's server (0.30) speaks; the app offers it
MESSAGE_DATA = 0x01


@dataclass
class Received:
    """One message data frame: the topic, the log time (ns) and the CDR."""

    topic: str
    log_time_ns: int
    data: bytes


@dataclass
class FoxgloveClient:
    """Connects at construction; :meth:`subscribe` then :meth:`messages` / :meth:`decoded`.

    Args:
        url: ``ws://127.0.0.1:PORT``.
    """

    url: str
    server_info: dict[str, Any] = field(default_factory=dict)
    channels: dict[str, dict[str, Any]] = field(default_factory=dict)  # topic -> advertised channel
    received: list[Received] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._stack = ExitStack()
        self._ws = self._stack.enter_context(connect(self.url, subprotocols=[SUBPROTOCOL], open_timeout=10,
                                                     max_size=None))
        self._subscriptions: dict[int, str] = {}
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        try:
            for frame in self._ws:
                if isinstance(frame, str):
                    self._on_text(json.loads(frame))
                elif frame and frame[0] == MESSAGE_DATA:
                    subscription, log_time_ns = struct.unpack_from("<IQ", frame, 1)
                    with self._lock:
                        self.received.append(Received(self._subscriptions[subscription], log_time_ns, frame[13:]))
        except ConnectionClosed:
            pass

    def _on_text(self, message: dict[str, Any]) -> None:
        if message.get("op") == "serverInfo":
            self.server_info = message
        elif message.get("op") == "advertise":
            with self._lock:
                self.channels.update({channel["topic"]: channel for channel in message["channels"]})

    def wait_for(self, topics: list[str], timeout_s: float = 30.0) -> bool:
        """Until every topic of ``topics`` is advertised (and serverInfo has come)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.server_info and all(t in self.channels for t in topics):
                return True
            time.sleep(0.01)
        return False

    def subscribe(self, topics: list[str]) -> None:
        subscriptions = []
        for topic in topics:
            sid = len(self._subscriptions) + 1
            self._subscriptions[sid] = topic
            subscriptions.append({"id": sid, "channelId": self.channels[topic]["id"]})
        self._ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))

    def send(self, frame: str | bytes) -> None:
        self._ws.send(frame)

    def messages(self, topic: str) -> list[Received]:
        with self._lock:
            return [m for m in self.received if m.topic == topic]

    def decoded(self, topic: str) -> list[Any]:
        """The topic's messages, decoded with the schema its channel advertised (no other type knowledge)."""
        channel = self.channels[topic]
        encodings = (channel["encoding"], channel["schemaEncoding"])
        if encodings == ("protobuf", "protobuf"):
            message_class = protobuf_class(channel["schemaName"], base64.b64decode(channel["schema"]))
            return [message_class.FromString(m.data) for m in self.messages(topic)]
        assert encodings == ("cdr", "ros2msg"), channel
        store = get_typestore(Stores.EMPTY)
        store.register(get_types_from_msg(channel["schema"], channel["schemaName"]))
        return [store.deserialize_cdr(m.data, channel["schemaName"]) for m in self.messages(topic)]

    def close(self) -> None:
        self._stack.close()
        self._thread.join(timeout=5)


def protobuf_class(name: str, descriptor_set: bytes) -> Any:
    """The message class ``name`` (``foxglove.FrameTransforms``) of a serialised ``FileDescriptorSet``."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory  # noqa: PLC0415 (protobuf channels)

    files = descriptor_pb2.FileDescriptorSet.FromString(descriptor_set)
    pool = descriptor_pool.DescriptorPool()
    for file in files.file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))
