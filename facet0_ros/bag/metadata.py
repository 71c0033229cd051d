"""``metadata.yaml`` of a rosbag2 bag (format version 9, as ROS 2 Jazzy writes it)."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml

from facet0_ros.bag.errors import BagError
from facet0_ros.bag.qos import parse_qos_list

METADATA_FILE = "metadata.yaml"
METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
STORAGE_ID = "mcap"
# custom_data key naming the topic-contract version a bag was recorded against.
CONTRACT_VERSION_KEY = "facet0_contract_version"


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag: name, type, count and the recorded publishers' QoS."""

    name: str
    type: str
    message_count: int = 0
    offered_qos_profiles: tuple[Mapping[str, Any], ...] = ()
    type_description_hash: str = ""
    serialization_format: str = "cdr"


@dataclass(frozen=True)
class FileInfo:
    """One storage file of a bag (relative path, time span in ns, message count)."""

    path: str
    starting_time_ns: int
    duration_ns: int
    message_count: int


@dataclass(frozen=True)
class BagMetadata:
    """The contents of metadata.yaml."""

    topics: tuple[TopicInfo, ...]
    files: tuple[FileInfo, ...]
    starting_time_ns: int = 0
    duration_ns: int = 0
    message_count: int = 0
    compression_format: str = ""
    compression_mode: str = ""
    custom_data: Mapping[str, str] = field(default_factory=dict)
    version: int = METADATA_VERSION
    storage_identifier: str = STORAGE_ID
    ros_distro: str = ROS_DISTRO

    def to_yaml_dict(self) -> dict[str, Any]:
        """The mapping rosbag2 writes, under ``rosbag2_bagfile_information``."""
        return {
            "rosbag2_bagfile_information": {
                "version": self.version,
                "storage_identifier": self.storage_identifier,
                "duration": {"nanoseconds": self.duration_ns},
                "starting_time": {"nanoseconds_since_epoch": self.starting_time_ns},
                "message_count": self.message_count,
                "topics_with_message_count": [
                    {
                        "topic_metadata": {
                            "name": t.name,
                            "type": t.type,
                            "serialization_format": t.serialization_format,
                            "offered_qos_profiles": [dict(q) for q in t.offered_qos_profiles],
                            "type_description_hash": t.type_description_hash,
                        },
                        "message_count": t.message_count,
                    }
                    for t in self.topics
                ],
                "compression_format": self.compression_format,
                "compression_mode": self.compression_mode,
                "relative_file_paths": [f.path for f in self.files],
                "files": [
                    {
                        "path": f.path,
                        "starting_time": {"nanoseconds_since_epoch": f.starting_time_ns},
                        "duration": {"nanoseconds": f.duration_ns},
                        "message_count": f.message_count,
                    }
                    for f in self.files
                ],
                "custom_data": dict(self.custom_data) or None,
                "ros_distro": self.ros_distro,
            }
        }


def write_metadata(bag_dir: Path, metadata: BagMetadata) -> None:
    """Write metadata.yaml atomically (a crash leaves the old or the new file, never half of one)."""
    target = Path(bag_dir) / METADATA_FILE
    tmp = target.with_suffix(".yaml.tmp")
    tmp.write_text(yaml.safe_dump(metadata.to_yaml_dict(), sort_keys=False), encoding="utf-8")
    tmp.replace(target)


def _nested_int(info: Mapping[str, Any], key: str, inner: str) -> int:
    value = info.get(key) or {}
    return int(value.get(inner, 0)) if isinstance(value, Mapping) else 0


def parse_metadata(raw: Any, source: str = METADATA_FILE) -> BagMetadata:
    """Validate the YAML mapping of a metadata.yaml; a BagError names what is wrong."""
    if not isinstance(raw, Mapping) or not isinstance(raw.get("rosbag2_bagfile_information"), Mapping):
        raise BagError(f"{source}: no rosbag2_bagfile_information mapping; not a rosbag2 bag")
    info = raw["rosbag2_bagfile_information"]
    version = int(info.get("version", 0))
    if not 1 <= version <= METADATA_VERSION:
        raise BagError(f"{source}: rosbag2 metadata version {version}, this reader supports 1..{METADATA_VERSION}")
    storage = str(info.get("storage_identifier", ""))
    if storage != STORAGE_ID:
        raise BagError(f"{source}: storage {storage!r}; only {STORAGE_ID!r} bags are supported")
    topics = []
    for entry in info.get("topics_with_message_count") or ():
        meta = entry.get("topic_metadata", {})
        topics.append(
            TopicInfo(
                name=str(meta["name"]),
                type=str(meta["type"]),
                message_count=int(entry.get("message_count", 0)),
                offered_qos_profiles=tuple(parse_qos_list(meta.get("offered_qos_profiles"))),
                type_description_hash=str(meta.get("type_description_hash", "")),
                serialization_format=str(meta.get("serialization_format", "cdr")),
            )
        )
    files = info.get("files") or [{"path": p} for p in info.get("relative_file_paths") or ()]
    return BagMetadata(
        topics=tuple(topics),
        files=tuple(
            FileInfo(
                path=str(f["path"]),
                starting_time_ns=_nested_int(f, "starting_time", "nanoseconds_since_epoch"),
                duration_ns=_nested_int(f, "duration", "nanoseconds"),
                message_count=int(f.get("message_count", 0)),
            )
            for f in files
        ),
        starting_time_ns=_nested_int(info, "starting_time", "nanoseconds_since_epoch"),
        duration_ns=_nested_int(info, "duration", "nanoseconds"),
        message_count=int(info.get("message_count", 0)),
        compression_format=str(info.get("compression_format") or ""),
        compression_mode=str(info.get("compression_mode") or ""),
        custom_data={str(k): str(v) for k, v in (info.get("custom_data") or {}).items()},
        version=version,
        storage_identifier=storage,
        ros_distro=str(info.get("ros_distro") or ""),
    )


def read_metadata(bag_dir: Path) -> BagMetadata:
    """Read and validate ``bag_dir/metadata.yaml``."""
    path = Path(bag_dir) / METADATA_FILE
    try:
        raw = yaml.safe_load(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise BagError(f"{bag_dir}: no {METADATA_FILE}; not a rosbag2 bag directory") from None
    except yaml.YAMLError as exc:
        raise BagError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    try:
        return parse_metadata(raw, str(path))
    except (KeyError, TypeError, ValueError) as exc:
        raise BagError(f"{path}: malformed rosbag2 metadata ({exc!r})") from None
