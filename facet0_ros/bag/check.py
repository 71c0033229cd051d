"""``facet0 bag check``: every message of a bag decodes with ``rosbags``' strict CDR reader, nothing after it.

The reader is ``rosbags``' CDR deserialiser as ``Typestore.deserialize_cdr`` runs it (encapsulation
header, every field), stricter on the end: rosbags lets any 3 bytes follow the CDR; here only the padding
that brings the message to a multiple of 4 bytes may (RTPS pads a serialized payload so; Fast DDS does
between processes, not within one). So a message with more after its CDR (``rclpy.serialization``'s
buffer kept 12 bytes of uninitialised memory after a safety target) is an error naming the topic and the
count. No rclpy: ``mcap`` reads the file (:class:`BagReader`), ``rosbags`` the messages.
"""
from __future__ import annotations

import struct
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from facet0_ros.bag.cdr import known_type
from facet0_ros.bag.errors import BagError
from facet0_ros.bag.reader import BagReader
from facet0_ros.bag.typestore import typestore


@dataclass
class TopicCheck:
    """What the check found on one topic.

    Args:
        name, type: the topic and its ``pkg/msg/Type``.
        messages: messages read.
        trailing: trailing byte count (beyond the padding to 4 bytes) -> how many messages had it.
        undecodable: messages the strict reader refused; first_error: the first refusal, in words.
    """

    name: str
    type: str
    messages: int = 0
    trailing: Counter = field(default_factory=Counter)
    undecodable: int = 0
    first_error: str = ""

    @property
    def errors(self) -> tuple[str, ...]:
        """One line per kind of fault, naming the topic and, for trailing bytes, their count."""
        out = [f"{self.name}: {n} of {self.messages} messages have {size} trailing bytes after their CDR "
               f"({self.type})" for size, n in sorted(self.trailing.items())]
        if self.undecodable:
            out.append(f"{self.name}: {self.undecodable} of {self.messages} messages do not decode as {self.type} "
                       f"(first: {self.first_error})")
        return tuple(out)


@dataclass(frozen=True)
class BagCheck:
    """The check of one bag: its topics, and problems of the bag itself (unreadable, unfinished)."""

    bag: Path
    topics: tuple[TopicCheck, ...] = ()
    problems: tuple[str, ...] = ()

    @property
    def errors(self) -> tuple[str, ...]:
        return (*self.problems, *(line for topic in self.topics for line in topic.errors))

    @property
    def ok(self) -> bool:
        return not self.errors


def cdr_size(data: bytes, type_name: str) -> int:
    """Bytes of the CDR message at the start of ``data``, encapsulation header included: what ``rosbags``'
    strict reader decodes, without its allowance for up to 3 bytes after it.

    Raises:
        rosbags.serde.SerdeError: not a CDR encapsulation, or the fields do not decode as ``type_name``.
        BagError: ``type_name`` is neither in ROS 2 Jazzy's type store nor installed.
    """
    from rosbags.serde import SerdeError  # noqa: PLC0415 (with the type store)

    store = typestore()
    if len(data) < 4 or bytes(data[:2]) not in (b"\x00\x00", b"\x00\x01"):
        raise SerdeError(f"not a CDR message (encapsulation {bytes(data[:2]).hex()})")
    msgdef = store.get_msgdef(known_type(type_name))
    decode = msgdef.deserialize_cdr_le if data[1] else msgdef.deserialize_cdr_be
    try:
        _, end = decode(memoryview(data)[4:], 0, msgdef.cls, store)
    except (struct.error, UnicodeDecodeError, ValueError) as error:
        raise SerdeError(f"does not decode: {error}") from None
    return 4 + end


def trailing_bytes(data: bytes, type_name: str) -> int:
    """Bytes after the CDR of ``data`` beyond the padding to a multiple of 4 bytes (0: the message is clean).

    Raises:
        as :func:`cdr_size`.
    """
    extra = len(data) - cdr_size(data, type_name)
    return 0 if extra < 4 and len(data) % 4 == 0 else extra


def _check_message(topic: TopicCheck, data: bytes) -> None:
    from rosbags.serde import SerdeError  # noqa: PLC0415 (with the type store)

    topic.messages += 1
    try:
        extra = trailing_bytes(data, topic.type)
    except (SerdeError, BagError) as error:
        topic.undecodable += 1
        topic.first_error = topic.first_error or str(error)
        return
    if extra:
        topic.trailing[extra] += 1


def check_bag(bag: Path) -> BagCheck:
    """Read every message of every topic of ``bag`` (a bag directory or an ``.mcap`` file) with the strict reader."""
    try:
        reader = BagReader(Path(bag))
        topics = {name: TopicCheck(name, info.type) for name, info in sorted(reader.topics().items())}
        for message in reader.messages():
            _check_message(topics[message.topic], message.data)
    except BagError as error:
        return BagCheck(Path(bag), problems=(str(error),))
    problems = () if reader.indexed else (
        f"{bag}: unfinished (no MCAP summary{', torn tail' if reader.truncated else ''}): "
        f"run `facet0 bag reindex {bag}`",)
    return BagCheck(Path(bag), tuple(topics.values()), problems)


def format_check(check: BagCheck) -> str:
    """The per-bag summary: a verdict line, then each topic with its type, message count and OK or its errors."""
    total = sum(t.messages for t in check.topics)
    verdict = "OK" if check.ok else f"{len(check.errors)} error(s)"
    lines = [f"{check.bag}: {verdict} ({len(check.topics)} topics, {total} messages)"]
    lines += [f"  error: {problem}" for problem in check.problems]
    name_width = max((len(t.name) for t in check.topics), default=0)
    type_width = max((len(t.type) for t in check.topics), default=0)
    for topic in check.topics:
        status = "OK" if not topic.errors else "; ".join(e.split(": ", 1)[1] for e in topic.errors)
        lines.append(f"  {topic.name:<{name_width}}  {topic.type:<{type_width}}  {topic.messages:>7d}  {status}")
    return "\n".join(lines)
