"""Deterministic, non-default sample messages of any ROS type, for round-trip tests."""
from __future__ import annotations

from typing import Any

from facet0_ros.topic_tools.message_fields import element_type, fill_message
from msg_schemas.contract import import_message_type


def _sample_value(field_type: str, seed: int) -> Any:
    elem = element_type(field_type)
    if elem is not None:
        size = int(field_type.rsplit("[", 1)[1][:-1]) if field_type.endswith("]") else 3
        return [_sample_value(elem, seed + i) for i in range(size)]
    if "/" in field_type:
        package, name = field_type.split("/")[0], field_type.split("/")[-1]
        return sample_fields(f"{package}/msg/{name}", seed)
    base = field_type.split("<")[0]
    if base in ("float", "double"):
        return seed + 0.25
    if base == "boolean":
        return seed % 2 == 1
    if base in ("string", "wstring"):
        return f"s{seed}"
    return seed % 100 + 1


def sample_fields(type_name: str, seed: int = 1) -> dict[str, Any]:
    """Field values of ``pkg/msg/Type`` that differ from the defaults and from field to field."""
    cls = import_message_type(type_name)
    return {name: _sample_value(t, seed + i) for i, (name, t) in enumerate(cls.get_fields_and_field_types().items())}


def sample_message(type_name: str, seed: int = 1) -> Any:
    """A message of ``pkg/msg/Type`` filled with :func:`sample_fields`."""
    return fill_message(import_message_type(type_name)(), sample_fields(type_name, seed))
