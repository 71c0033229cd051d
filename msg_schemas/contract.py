"""The topic contract (``msg_schemas/topics.yaml``) as typed, validated records (light: yaml only).

Nodes, the recorder and the topic tools take topic names, types, QoS and the chunk layout from
here, so that each lives in one place; :func:`facet0_ros.plumbing.qos.profile` turns a QoS record into an
rclpy profile.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, Mapping

import yaml

from msg_schemas.share import contract_path

_RELIABILITY = ("reliable", "best_effort")
_DURABILITY = ("volatile", "transient_local")
_HISTORY = ("keep_last", "keep_all")


@dataclass(frozen=True)
class QosSpec:
    """A QoS profile by name, as the contract writes it."""

    name: str
    reliability: str
    durability: str
    history: str
    depth: int

    def __post_init__(self) -> None:
        for key, value, allowed in (
            ("reliability", self.reliability, _RELIABILITY),
            ("durability", self.durability, _DURABILITY),
            ("history", self.history, _HISTORY),
        ):
            if value not in allowed:
                raise ValueError(f"qos_profiles.{self.name}.{key} = {value!r}, allowed: {allowed}")
        if not 1 <= self.depth <= 10_000:
            raise ValueError(f"qos_profiles.{self.name}.depth = {self.depth}, allowed range [1, 10000]")


@dataclass(frozen=True)
class TopicSpec:
    """One topic of the contract.

    Args:
        name: absolute topic name.
        type: ``pkg/msg/Type``.
        rate_hz: nominal rate; 0 for event-driven or latched topics.
        qos: the QoS profile.
        publisher: the node that publishes it.
    """

    name: str
    type: str
    rate_hz: float
    qos: QosSpec
    publisher: str
    frame: str = ""
    units: Mapping[str, str] = field(default_factory=dict)
    layout: Any = None
    description: str = ""

    def msg_class(self) -> type:
        """Import and return the Python message class for ``type``."""
        return import_message_type(self.type)


@dataclass(frozen=True)
class ChunkLayout:
    """The H x 13 action–wrench chunk layout."""

    columns: tuple[str, ...]
    executable_columns: int
    horizon: int
    row_period_s: float
    frame: str

    def __post_init__(self) -> None:
        if not 0 < self.executable_columns <= len(self.columns):
            raise ValueError(
                f"chunk_layout.executable_columns = {self.executable_columns}, "
                f"allowed range [1, {len(self.columns)}]"
            )


@dataclass(frozen=True)
class Contract:
    version: int
    frames: Mapping[str, str]
    chunk_layout: ChunkLayout
    topics: tuple[TopicSpec, ...]
    services: tuple[Mapping[str, str], ...]
    bag_topics: tuple[TopicSpec, ...] = ()  # derived topics written into bags and served by viewers, never on DDS

    def topic(self, name: str) -> TopicSpec:
        for spec in self.topics:
            if spec.name == name:
                return spec
        raise KeyError(f"topic {name!r} is not in the contract {contract_path()}")

    def topic_names(self) -> tuple[str, ...]:
        return tuple(t.name for t in self.topics)


def import_message_type(type_name: str) -> type:
    """``'sensor_msgs/msg/Image'`` -> the ``sensor_msgs.msg.Image`` class."""
    parts = type_name.split("/")
    if len(parts) != 3 or parts[1] not in ("msg", "srv"):
        raise ValueError(f"type {type_name!r} is not of the form pkg/msg/Type")
    module = importlib.import_module(f"{parts[0]}.{parts[1]}")
    try:
        return getattr(module, parts[2])
    except AttributeError:
        raise ValueError(f"type {type_name!r}: no {parts[2]} in {parts[0]}.{parts[1]}") from None


def parse_contract(raw: Mapping[str, Any]) -> Contract:
    """Build a validated Contract from the YAML's mapping."""
    profiles = {
        name: QosSpec(name=name, **values) for name, values in raw["qos_profiles"].items()
    }
    topics = []
    seen: set[str] = set()
    for entry in (*raw["topics"], *raw.get("bag_topics", ())):
        entry = dict(entry)
        name = entry["name"]
        if name in seen:
            raise ValueError(f"topic {name!r} appears twice in the contract")
        seen.add(name)
        qos_name = entry.pop("qos")
        if qos_name not in profiles:
            raise ValueError(f"topic {name!r}: qos {qos_name!r} not in qos_profiles {sorted(profiles)}")
        if float(entry.get("rate_hz", 0)) < 0:
            raise ValueError(f"topic {name!r}: rate_hz {entry['rate_hz']} must be >= 0")
        topics.append(TopicSpec(qos=profiles[qos_name], **entry))
    chunk = raw["chunk_layout"]
    layout = ChunkLayout(
        columns=tuple(chunk["columns"]),
        executable_columns=int(chunk["executable_columns"]),
        horizon=int(chunk["horizon"]),
        row_period_s=float(chunk["row_period_s"]),
        frame=str(chunk["frame"]),
    )
    return Contract(
        version=int(raw["version"]),
        frames=dict(raw["frames"]),
        chunk_layout=layout,
        topics=tuple(topics[:len(raw["topics"])]),
        services=tuple(raw.get("services", ())),
        bag_topics=tuple(topics[len(raw["topics"]):]),
    )


@lru_cache(maxsize=4)
def load_contract(path: Path | None = None) -> Contract:
    """Read and validate the contract file (default: the shipped ``msg_schemas/topics.yaml``; cached per path)."""
    with open(path or contract_path(), encoding="utf-8") as stream:
        return parse_contract(yaml.safe_load(stream))
