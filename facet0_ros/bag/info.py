"""``facet0 bag info``: what ``ros2 bag info`` prints, plus per-topic frequency and chunk compression."""
from __future__ import annotations

from datetime import datetime, timezone
from pathlib import Path

from facet0_ros.bag.reader import BagReader


def _size(n_bytes: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n_bytes < 1024 or unit == "GiB":
            return f"{n_bytes:.1f} {unit}" if unit != "B" else f"{int(n_bytes)} B"
        n_bytes /= 1024
    return f"{n_bytes:.1f} GiB"


def _stamp(ns: int) -> str:
    moment = datetime.fromtimestamp(ns / 1e9, tz=timezone.utc)
    return f"{moment:%b %d %Y %H:%M:%S}.{moment.microsecond // 1000:03d} UTC ({ns // 10**9}.{ns % 10**9:09d})"


def chunk_compression(reader: BagReader) -> str:
    """The MCAP chunks' compression(s), e.g. ``zstd``, from the chunk index (or custom_data)."""
    kinds = reader.chunk_compressions()
    if kinds:
        return ", ".join(kinds)
    return reader.metadata().custom_data.get("mcap_chunk_compression", "unknown")


def format_bag_info(bag: Path) -> str:
    """The info text of one bag."""
    reader = BagReader(Path(bag))
    meta = reader.metadata()
    duration_s = meta.duration_ns * 1e-9
    lines = [
        f"Files:             {reader.mcap_path.name}",
        f"Bag size:          {_size(reader.size_bytes)}",
        f"Storage id:        {meta.storage_identifier}",
        f"ROS Distro:        {meta.ros_distro or 'unknown'}",
        f"Indexed:           {'yes' if reader.indexed else 'no (unfinished recording: run facet0 bag reindex)'}",
        f"Compression:       {chunk_compression(reader)} (MCAP chunks)",
        f"Duration:          {duration_s:.9f}s",
        f"Start:             {_stamp(meta.starting_time_ns)}",
        f"End:               {_stamp(meta.starting_time_ns + meta.duration_ns)}",
        f"Messages:          {meta.message_count}",
    ]
    width = max((len(t.name) for t in meta.topics), default=0)
    type_width = max((len(t.type) for t in meta.topics), default=0)
    for index, topic in enumerate(sorted(meta.topics, key=lambda t: t.name)):
        frequency = (topic.message_count - 1) / duration_s if duration_s > 0 and topic.message_count > 1 else 0.0
        label = "Topic information: " if index == 0 else " " * 19
        lines.append(
            f"{label}Topic: {topic.name:<{width}} | Type: {topic.type:<{type_width}} | Count: "
            f"{topic.message_count:>7d} | "
            f"Frequency: {frequency:8.2f} Hz | Serialization Format: {topic.serialization_format}"
        )
    if not meta.topics:
        lines.append("Topic information: ")
    if reader.truncated:
        lines.append("Note:              the file ends in a torn record; counts are up to the last complete chunk")
    return "\n".join(lines)
