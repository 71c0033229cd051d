"""Read a rosbag2 MCAP bag: metadata, topics and messages, also from a bag a crash left unfinished.

An indexed file is read through its summary in log-time order. A file without a summary (the
recorder was killed) is streamed record by record up to the last complete record, i.e. everything
up to the last chunk that reached the disk.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Iterable, Iterator

import zstandard
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from facet0_ros.bag.definitions import type_description_hash
from facet0_ros.bag.errors import BagError
from facet0_ros.bag.metadata import (
    CONTRACT_VERSION_KEY,
    METADATA_FILE,
    BagMetadata,
    FileInfo,
    TopicInfo,
    read_metadata,
)
from facet0_ros.bag.qos import parse_qos_list
from msg_schemas.contract import import_message_type

MCAP_MAGIC = b"\x89MCAP0\r\n"
# What a torn tail of an MCAP file raises when parsed: short reads, bad lengths, bad compression.
_TRUNCATION_ERRORS: tuple[type[BaseException], ...] = (
    McapError,
    EOFError,
    ValueError,
    struct.error,
    UnicodeDecodeError,
)
try:
    _TRUNCATION_ERRORS += (zstandard.ZstdError,)
except ImportError:  # the mcap reader then cannot read zstd chunks either
    pass


@dataclass(frozen=True)
class BagMessage:
    """One recorded message: topic, type, receive (log) and publish times in ns, CDR bytes."""

    topic: str
    type: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes


def _topic_from_channel(channel: Channel, schemas: dict[int, Schema]) -> TopicInfo:
    schema = schemas.get(channel.schema_id)
    if schema is None:
        raise BagError(f"channel {channel.topic} has no schema; not a ros2-profile MCAP file")
    return TopicInfo(
        name=channel.topic,
        type=schema.name,
        offered_qos_profiles=tuple(parse_qos_list(channel.metadata.get("offered_qos_profiles", ""))),
        type_description_hash=channel.metadata.get("topic_type_hash", ""),
        serialization_format=channel.message_encoding,
    )


def resolve_bag(path: Path) -> tuple[Path, Path]:
    """``(bag_dir, mcap_file)`` for a bag directory or an ``.mcap`` file path."""
    path = Path(path)
    if not path.exists():
        raise BagError(f"no such bag: {path}")
    if path.is_file():
        return path.parent, path
    if (path / METADATA_FILE).is_file():
        files = read_metadata(path).files
        if not files:
            raise BagError(f"{path / METADATA_FILE}: lists no storage files")
        mcap_file = path / files[0].path
        if not mcap_file.is_file():
            raise BagError(f"{path}: storage file {files[0].path} listed in {METADATA_FILE} is missing")
        return path, mcap_file
    candidates = sorted(path.glob("*.mcap"))
    if len(candidates) != 1:
        raise BagError(f"{path}: no {METADATA_FILE} and {len(candidates)} .mcap files; not a bag")
    return path, candidates[0]


class BagReader:
    """Read-only view of one bag.

    Args:
        path: the bag directory (with metadata.yaml) or an ``.mcap`` file.
    """

    def __init__(self, path: Path):
        self.bag_dir, self.mcap_path = resolve_bag(Path(path))
        with open(self.mcap_path, "rb") as stream:
            if stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                raise BagError(f"{self.mcap_path}: not an MCAP file (bad magic)")
        self._has_yaml = (self.bag_dir / METADATA_FILE).is_file() and self.mcap_path.parent == self.bag_dir
        self._summary = self._read_summary()
        self.truncated = False
        self._scanned: BagMetadata | None = None

    def _read_summary(self) -> Any:
        """The MCAP summary, or None for a file without one (unfinished or torn)."""
        with open(self.mcap_path, "rb") as stream:
            try:
                summary = SeekingReader(stream).get_summary()
            except _TRUNCATION_ERRORS:
                return None
        return summary if summary is not None and summary.chunk_indexes else None

    @property
    def indexed(self) -> bool:
        """True when the MCAP file has a summary with chunk indexes (it was closed cleanly)."""
        return self._summary is not None

    def chunk_compressions(self) -> tuple[str, ...]:
        """The compressions of the indexed chunks (``zstd``, ``lz4``, ``none``); () when unindexed."""
        if self._summary is None:
            return ()
        return tuple(sorted({c.compression or "none" for c in self._summary.chunk_indexes}))

    @property
    def size_bytes(self) -> int:
        return self.mcap_path.stat().st_size

    def topics(self) -> dict[str, TopicInfo]:
        """Topic name -> TopicInfo with message counts as the file holds them."""
        return {t.name: t for t in self.metadata().topics}

    def metadata(self) -> BagMetadata:
        """The bag's metadata as its MCAP file holds it (counts from the summary, or a scan).

        metadata.yaml supplies custom_data and distro; counts and times come from the data file,
        so they are right also for a bag whose recorder died before updating metadata.yaml.
        """
        if self._scanned is None:
            self._scanned = self._metadata_from_summary() if self.indexed else self._metadata_from_scan()
        return self._scanned

    def _yaml_metadata(self) -> BagMetadata | None:
        return read_metadata(self.bag_dir) if self._has_yaml else None

    def _merge(self, topics: list[TopicInfo], first: int, last: int, count: int) -> BagMetadata:
        stored = self._yaml_metadata()
        duration = max(0, last - first) if count else 0
        start = first if count else 0
        base = stored or BagMetadata(topics=(), files=())
        return replace(
            base,
            topics=tuple(topics),
            files=(FileInfo(self.mcap_path.name, start, duration, count),),
            starting_time_ns=start,
            duration_ns=duration,
            message_count=count,
        )

    def _metadata_from_summary(self) -> BagMetadata:
        summary = self._summary
        stats = summary.statistics
        counts = stats.channel_message_counts if stats else {}
        topics = [
            replace(_topic_from_channel(c, summary.schemas), message_count=int(counts.get(c.id, 0)))
            for c in summary.channels.values()
        ]
        if stats is None:
            return self._metadata_from_scan()
        return self._merge(topics, stats.message_start_time, stats.message_end_time, stats.message_count)

    def _metadata_from_scan(self) -> BagMetadata:
        counts: dict[str, int] = {}
        first, last, total = None, 0, 0
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        for record in self._stream_records():
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                topic = channels[record.channel_id].topic
                counts[topic] = counts.get(topic, 0) + 1
                first = record.log_time if first is None else min(first, record.log_time)
                last = max(last, record.log_time)
                total += 1
        topics = [
            replace(_topic_from_channel(c, schemas), message_count=counts.get(c.topic, 0)) for c in channels.values()
        ]
        return self._merge(topics, first or 0, last, total)

    def _stream_records(self) -> Iterator[Any]:
        """Every record of the file in order; stops quietly at a torn tail (sets ``truncated``)."""
        with open(self.mcap_path, "rb") as stream:
            records = StreamReader(stream, record_size_limit=1 << 30).records
            while True:
                try:
                    record = next(records)
                except StopIteration:
                    return
                except _TRUNCATION_ERRORS:
                    self.truncated = True
                    return
                yield record

    def mcap_metadata(self) -> dict[str, dict[str, str]]:
        """The MCAP Metadata records by name (e.g. ``rosbag2`` with ``serialized_metadata``)."""
        if self.indexed:
            with open(self.mcap_path, "rb") as stream:
                return {m.name: dict(m.metadata) for m in SeekingReader(stream).iter_metadata()}
        return {r.name: dict(r.metadata) for r in self._stream_records() if isinstance(r, Metadata)}

    def messages(
        self, topics: Iterable[str] | None = None, start_ns: int | None = None, end_ns: int | None = None
    ) -> Iterator[BagMessage]:
        """Messages in log-time order (file order for an unindexed bag), optionally filtered.

        Args:
            topics: only these topics (None: all).
            start_ns: only messages with log time >= start_ns.
            end_ns: only messages with log time < end_ns.
        """
        wanted = None if topics is None else set(topics)
        if wanted is not None:
            unknown = sorted(wanted - set(self.topics()))
            if unknown:
                raise BagError(
                    f"topic(s) {', '.join(unknown)} not in bag {self.bag_dir}; it has "
                    f"{', '.join(sorted(self.topics()))}"
                )
        if self.indexed:
            yield from self._indexed_messages(wanted, start_ns, end_ns)
        else:
            yield from self._streamed_messages(wanted, start_ns, end_ns)

    def _indexed_messages(
        self, wanted: set[str] | None, start_ns: int | None, end_ns: int | None
    ) -> Iterator[BagMessage]:
        with open(self.mcap_path, "rb") as stream:
            reader = SeekingReader(stream)
            for schema, channel, message in reader.iter_messages(
                topics=None if wanted is None else sorted(wanted),
                starting_at=start_ns,
                ending_before=end_ns,
                log_time_order=True,
            ):
                yield BagMessage(channel.topic, schema.name, message.log_time, message.publish_time, message.data)

    def _streamed_messages(
        self, wanted: set[str] | None, start_ns: int | None, end_ns: int | None
    ) -> Iterator[BagMessage]:
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        for record in self._stream_records():
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                channel = channels[record.channel_id]
                if wanted is not None and channel.topic not in wanted:
                    continue
                if (start_ns is not None and record.log_time < start_ns) or (
                    end_ns is not None and record.log_time >= end_ns
                ):
                    continue
                yield BagMessage(
                    channel.topic, schemas[channel.schema_id].name, record.log_time, record.publish_time, record.data
                )

    def check_compatible(self, topics: Iterable[str] | None = None, contract_version: int | None = None) -> None:
        """Refuse a bag recorded against another contract version or other message definitions.

        Args:
            topics: topics whose type hashes must match the installed definitions (None: all).
            contract_version: the topic contract's version; a facet0 bag names the one it used.
        """
        metadata = self.metadata()
        recorded = metadata.custom_data.get(CONTRACT_VERSION_KEY)
        if contract_version is not None and recorded is not None and recorded != str(contract_version):
            raise BagError(
                f"{self.bag_dir}: recorded against topic contract version {recorded}, "
                f"this runtime uses version {contract_version}"
            )
        infos = self.topics()
        for name in infos if topics is None else topics:
            info = infos[name]
            installed = type_description_hash(info.type)
            if info.type_description_hash and installed and info.type_description_hash != installed:
                raise BagError(
                    f"{self.bag_dir}: topic {name} was recorded with another definition of {info.type} "
                    f"({info.type_description_hash[:18]}..., installed {installed[:18]}...)"
                )

    def decoded(self, topics: Iterable[str] | None = None) -> Iterator[tuple[BagMessage, Any]]:
        """``(BagMessage, ROS message)`` pairs, deserialised with rclpy."""
        from rclpy.serialization import deserialize_message  # noqa: PLC0415 (reading a bag needs no rclpy, only decoding to rclpy messages does)

        classes: dict[str, type] = {}
        for message in self.messages(topics):
            cls = classes.get(message.type)
            if cls is None:
                cls = classes[message.type] = message_class(message.type)
            yield message, deserialize_message(message.data, cls)


def message_class(type_name: str) -> type:
    """The Python class of ``pkg/msg/Type``; BagError if it is not installed."""
    try:
        return import_message_type(type_name)
    except (ImportError, ValueError) as exc:
        raise BagError(f"unknown message type {type_name!r} ({exc})") from None
