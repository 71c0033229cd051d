"""Message definitions as rosbag2 stores them: full ``ros2msg`` text and RIHS01 type hashes.

The ``.msg`` and type-description ``.json`` files come from the ament index: ``share/<pkg>/msg/``
under each prefix of ``AMENT_PREFIX_PATH``, falling back to the running interpreter's prefix (the
venv, where the ROS 2 wheels install them).
"""
from __future__ import annotations

import json
import os
import re
import sys
from functools import lru_cache
from pathlib import Path

from facet0_ros.bag.errors import BagError

DEFINITION_DELIMITER = "=" * 80
# A field's type at the start of a .msg line: "std_msgs/Header header", "Point[] points", "float64[36] c".
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = frozenset(
    "bool byte char float32 float64 int8 uint8 int16 uint16 int32 uint32 int64 uint64 string wstring".split()
)


def ament_prefixes() -> tuple[Path, ...]:
    """The install prefixes searched for ``share/<pkg>``: AMENT_PREFIX_PATH, then sys.prefix."""
    listed = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    return tuple(dict.fromkeys([*listed, Path(sys.prefix)]))


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """``'sensor_msgs/msg/Image'`` or ``'sensor_msgs/Image'`` -> ``('sensor_msgs', 'msg', 'Image')``."""
    parts = type_name.split("/")
    if len(parts) == 2:
        parts.insert(1, "msg")
    if len(parts) != 3 or not all(parts):
        raise BagError(f"type {type_name!r} is not of the form pkg/msg/Type")
    return parts[0], parts[1], parts[2]


def _interface_file(type_name: str, suffix: str) -> Path:
    package, namespace, name = split_type_name(type_name)
    for prefix in ament_prefixes():
        candidate = prefix / "share" / package / namespace / f"{name}{suffix}"
        if candidate.is_file():
            return candidate
    raise BagError(
        f"unknown type {type_name!r}: no share/{package}/{namespace}/{name}{suffix} under "
        f"{', '.join(str(p) for p in ament_prefixes())} (set AMENT_PREFIX_PATH)"
    )


def _dependencies(text: str, package: str) -> list[str]:
    """Non-primitive field types of a .msg text as sorted ``pkg/msg/Type`` names (rosbag2's order)."""
    found = set()
    for match in _FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in _PRIMITIVES:
            continue
        found.add(normalise_type_name(field_type if "/" in field_type else f"{package}/{field_type}"))
    return sorted(found)


def normalise_type_name(type_name: str) -> str:
    """``'std_msgs/Header'`` -> ``'std_msgs/msg/Header'``."""
    return "/".join(split_type_name(type_name))


@lru_cache(maxsize=256)
def message_definition(type_name: str) -> str:
    """The complete ``ros2msg`` definition of a type, as rosbag2's MCAP writer builds it.

    The type's own .msg text comes first; each dependency follows, depth first in sorted order and
    once only, after a line of 80 ``=`` and a line ``MSG: pkg/msg/Type``.
    """
    seen: set[str] = set()

    def expand(name: str, depth: int) -> str:
        if depth > 50:
            raise BagError(f"definition of {type_name!r} nests deeper than 50 levels")
        text = _interface_file(name, ".msg").read_text(encoding="utf-8")
        parts = [text]
        for dependency in _dependencies(text, split_type_name(name)[0]):
            if dependency not in seen:
                seen.add(dependency)
                parts.append(f"\n{DEFINITION_DELIMITER}\nMSG: {dependency}\n")
                parts.append(expand(dependency, depth + 1))
        return "".join(parts)

    name = normalise_type_name(type_name)
    try:
        _interface_file(name, ".msg")
    except BagError:
        return _store_definition(name)  # a type with no installed .msg (tf2_msgs: no wheel)
    return expand(name, 0)


def _store_definition(type_name: str) -> str:
    """The ``ros2msg`` definition ``rosbags`` generates from its ROS 2 Jazzy type store (BagError if it lacks it)."""
    from facet0_ros.bag.typestore import typestore  # noqa: PLC0415 (builds the store: only for a type with no .msg)

    store = typestore()
    if type_name not in store.types:
        raise BagError(f"no definition of {type_name!r}: no installed .msg and not in rosbags' ROS 2 Jazzy store")
    return store.generate_msgdef(type_name, ros_version=2)[0]


@lru_cache(maxsize=256)
def type_description_hash(type_name: str) -> str:
    """The type's RIHS01 hash (REP 2011) from its installed ``.json`` type description, or ''."""
    try:
        path = _interface_file(type_name, ".json")
    except BagError:
        return ""
    hashes = json.loads(path.read_text(encoding="utf-8")).get("type_hashes", [])
    wanted = normalise_type_name(type_name)
    return next((h["hash_string"] for h in hashes if h.get("type_name") == wanted), "")
