"""Write a rosbag2-style bag: a directory with metadata.yaml and one chunked, indexed MCAP file.

The MCAP file follows the ``ros2`` profile: one schema per type (``ros2msg`` encoding, complete
definition text), one channel per topic (``cdr`` encoding, ``offered_qos_profiles`` and
``topic_type_hash`` metadata), messages stamped with log and publish time in ns.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Mapping

import yaml
from mcap.writer import CompressionType, Writer

from facet0_ros.bag.definitions import message_definition, type_description_hash
from facet0_ros.bag.errors import BagError
from facet0_ros.bag.metadata import BagMetadata, FileInfo, TopicInfo, write_metadata
from facet0_ros.bag.qos import qos_list_to_yaml

_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
LIBRARY = "facet0-cell bag writer (rosbag2 mcap layout)"


@dataclass(frozen=True)
class WriterConfig:
    """How the MCAP file is chunked and flushed.

    Args:
        chunk_size_bytes: a chunk is compressed and written once it holds this many bytes.
        compression: chunk compression, ``zstd``, ``lz4`` or ``none``.
        flush_interval_s: the open chunk is closed and handed to the OS at least this often, so a
            crash (even SIGKILL) loses at most this much recording.
    """

    chunk_size_bytes: int = 256 * 1024
    compression: str = "zstd"
    flush_interval_s: float = 0.25

    def __post_init__(self) -> None:
        if not 1024 <= self.chunk_size_bytes <= 1 << 30:
            raise ValueError(f"chunk_size_bytes = {self.chunk_size_bytes}, allowed range [1024, 2**30]")
        if self.compression not in _COMPRESSION:
            raise ValueError(f"compression = {self.compression!r}, allowed: {sorted(_COMPRESSION)}")
        if not 0.01 <= self.flush_interval_s <= 60.0:
            raise ValueError(f"flush_interval_s = {self.flush_interval_s}, allowed range [0.01, 60] s")


@dataclass
class _Channel:
    channel_id: int
    info: TopicInfo
    sequence: int = 0
    count: int = 0


@dataclass
class _Span:
    first_ns: int | None = None
    last_ns: int = 0
    count: int = 0

    def add(self, stamp_ns: int) -> None:
        self.first_ns = stamp_ns if self.first_ns is None else min(self.first_ns, stamp_ns)
        self.last_ns = max(self.last_ns, stamp_ns)
        self.count += 1


def mcap_file_name(bag_dir: Path) -> str:
    """rosbag2's name for the first storage file of a bag directory."""
    return f"{Path(bag_dir).name}_0.mcap"


class BagWriter:
    """Writes one bag directory. Not thread-safe: call it from one thread.

    Args:
        bag_dir: the bag directory to create; it must not exist or be empty.
        config: chunking, compression and flush period.
        custom_data: string pairs for metadata.yaml's ``custom_data``.
        file_name: the MCAP file's name (default: rosbag2's ``<dir name>_0.mcap``).
    """

    def __init__(
        self,
        bag_dir: Path,
        config: WriterConfig = WriterConfig(),
        custom_data: Mapping[str, str] | None = None,
        file_name: str | None = None,
    ):
        self.bag_dir = Path(bag_dir)
        if self.bag_dir.exists() and any(self.bag_dir.iterdir()):
            raise BagError(f"output folder {self.bag_dir} already exists and is not empty")
        self.bag_dir.mkdir(parents=True, exist_ok=True)
        self.config = config
        self.custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self.file_name = file_name or mcap_file_name(self.bag_dir)
        self._stream = open(self.bag_dir / self.file_name, "wb")
        self._mcap = Writer(
            self._stream, chunk_size=config.chunk_size_bytes, compression=_COMPRESSION[config.compression]
        )
        self._mcap.start(profile="ros2", library=LIBRARY)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, _Channel] = {}
        self._span = _Span()
        self._last_flush = time.monotonic()
        self._unflushed = False
        self._closed = False
        write_metadata(self.bag_dir, self.metadata())

    def add_topic(self, info: TopicInfo) -> None:
        """Register a topic (idempotent for the same name and type); rewrites metadata.yaml."""
        existing = self._channels.get(info.name)
        if existing is not None:
            if existing.info.type != info.type:
                raise BagError(f"topic {info.name} already recorded as {existing.info.type}, not {info.type}")
            return
        if not info.type_description_hash:
            info = replace(info, type_description_hash=type_description_hash(info.type))
        if info.type not in self._schemas:
            self._schemas[info.type] = self._mcap.register_schema(
                name=info.type, encoding="ros2msg", data=message_definition(info.type).encode("utf-8")
            )
        channel_id = self._mcap.register_channel(
            topic=info.name,
            message_encoding="cdr",
            schema_id=self._schemas[info.type],
            metadata={
                "offered_qos_profiles": qos_list_to_yaml(info.offered_qos_profiles),
                "topic_type_hash": info.type_description_hash,
            },
        )
        self._channels[info.name] = _Channel(channel_id, info)
        write_metadata(self.bag_dir, self.metadata())

    @property
    def topics(self) -> tuple[str, ...]:
        return tuple(self._channels)

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """Append one serialized (CDR) message of a registered topic."""
        channel = self._channels.get(topic)
        if channel is None:
            raise BagError(f"topic {topic} was not added to the bag before writing")
        self._mcap.add_message(
            channel_id=channel.channel_id,
            log_time=log_time_ns,
            publish_time=log_time_ns if publish_time_ns is None else publish_time_ns,
            data=data,
            sequence=channel.sequence,
        )
        channel.sequence = (channel.sequence + 1) & 0xFFFFFFFF
        channel.count += 1
        self._span.add(log_time_ns)
        self._unflushed = True
        self.maybe_flush()

    def maybe_flush(self) -> None:
        """Flush if something was written since the last flush and ``flush_interval_s`` has passed."""
        if self._unflushed and time.monotonic() - self._last_flush >= self.config.flush_interval_s:
            self.flush()

    def flush(self) -> None:
        """Close the open chunk and hand everything written so far to the OS."""
        self._mcap.flush()
        self._last_flush = time.monotonic()
        self._unflushed = False

    def metadata(self) -> BagMetadata:
        """metadata.yaml's contents for what has been written so far."""
        first = self._span.first_ns or 0
        duration = self._span.last_ns - first if self._span.count else 0
        custom = dict(self.custom_data)
        custom.setdefault("mcap_chunk_compression", self.config.compression)
        return BagMetadata(
            topics=tuple(replace(c.info, message_count=c.count) for c in self._channels.values()),
            files=(FileInfo(self.file_name, first, duration, self._span.count),),
            starting_time_ns=first,
            duration_ns=duration,
            message_count=self._span.count,
            custom_data=custom,
        )

    def abandon(self) -> None:
        """Close the file as it stands, without summary or metadata.yaml (storage failed: nothing more can be
        written). Readers scan such a file up to its last complete chunk; ``reindex`` repairs it."""
        if self._closed:
            return
        self._closed = True
        try:
            self._stream.close()  # flushing the buffered tail may fail once more: what is on disk stays
        except OSError:
            pass

    def close(self) -> BagMetadata:
        """Write the summary and index, close the file and write the final metadata.yaml."""
        if self._closed:
            return self.metadata()
        metadata = self.metadata()
        info = metadata.to_yaml_dict()["rosbag2_bagfile_information"]
        self._mcap.add_metadata("rosbag2", {"serialized_metadata": yaml.safe_dump(info, sort_keys=False)})
        self._mcap.finish()
        self._stream.close()
        self._closed = True
        write_metadata(self.bag_dir, metadata)
        return metadata

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
