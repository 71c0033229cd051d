"""ROS message <-> plain data: dicts, YAML as ``ros2 topic echo`` prints it, CSV rows, field paths."""
from __future__ import annotations

import array
import re
from typing import Any, Iterator, Mapping

import numpy as np
import yaml

from msg_schemas.contract import import_message_type

_ELEMENT_TYPE = re.compile(r"^(?:sequence<([^,>]+)(?:,\s*\d+)?>|([^\[]+)\[\d*\])$")
_FLOAT_TYPES = ("float", "double", "float32", "float64")
_INTEGER_TYPES = ("char", "uint8", "int8", "uint16", "int16", "uint32", "int32", "uint64", "int64", "byte")


class FieldError(ValueError):
    """A field path or value that does not fit a message type; one line for the user."""


def is_message(value: Any) -> bool:
    return hasattr(value, "get_fields_and_field_types")


def element_type(field_type: str) -> str | None:
    """``'sequence<geometry_msgs/Point>'`` -> ``'geometry_msgs/Point'``; None for a scalar field."""
    match = _ELEMENT_TYPE.match(field_type)
    return None if match is None else (match.group(1) or match.group(2)).strip()


def _message_type_name(short: str) -> str:
    package, name = short.split("/")[0], short.split("/")[-1]
    return f"{package}/msg/{name}"


def to_plain(value: Any) -> Any:
    """A message, sequence or scalar as dicts, lists and Python scalars."""
    if is_message(value):
        return {name: to_plain(getattr(value, name)) for name in value.get_fields_and_field_types()}
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (array.array, list, tuple)):
        return [to_plain(v) for v in value]
    if isinstance(value, bytes):
        return value[0] if len(value) == 1 else list(value)
    if isinstance(value, np.generic):
        return value.item()
    return value


def message_to_yaml(msg: Any, truncate_length: int = 128) -> str:
    """YAML of a message as ``ros2 topic echo`` prints it; arrays longer than ``truncate_length``
    (image data) are cut to that many items and a ``...``, on one line (0: never cut)."""

    def compact(value: Any) -> Any:
        if isinstance(value, dict):
            return {k: compact(v) for k, v in value.items()}
        if isinstance(value, list) and truncate_length and len(value) > truncate_length:
            return _Flow([*value[:truncate_length], "..."])
        if isinstance(value, list):
            return [compact(v) for v in value]
        return value

    return yaml.dump(compact(to_plain(msg)), Dumper=_Dumper, sort_keys=False, default_flow_style=False, width=1 << 20)


class _Flow(list):
    """A list YAML writes in flow style."""


class _Dumper(yaml.SafeDumper):
    pass


_Dumper.add_representer(
    _Flow, lambda dumper, data: dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=True)
)


def flatten(value: Any, prefix: str = "") -> Iterator[tuple[str, Any]]:
    """``(dotted.name, scalar)`` pairs of a plain value, sequences indexed (``points.0.positions.2``)."""
    if isinstance(value, dict):
        for key, item in value.items():
            yield from flatten(item, f"{prefix}.{key}" if prefix else key)
    elif isinstance(value, list):
        for index, item in enumerate(value):
            yield from flatten(item, f"{prefix}.{index}" if prefix else str(index))
    else:
        yield prefix, value


def message_to_csv(msg: Any) -> str:
    """One CSV row of every scalar of a message, as ``ros2 topic echo --csv`` prints it."""
    return ",".join("" if v is None else str(v) for _, v in flatten(to_plain(msg)))


def get_field(msg: Any, path: str) -> Any:
    """The value at ``a.b.0.c`` of a message."""
    value = msg
    for part in path.split("."):
        if part.isdigit() and not is_message(value):
            try:
                value = value[int(part)]
            except (IndexError, TypeError):
                raise FieldError(f"field {path!r}: index {part} out of range") from None
        elif is_message(value) and part in value.get_fields_and_field_types():
            value = getattr(value, part)
        else:
            fields = sorted(value.get_fields_and_field_types()) if is_message(value) else []
            raise FieldError(f"field {path!r}: no {part!r} (fields here: {', '.join(fields) or 'none'})")
    return value


def _convert(field_type: str, value: Any, path: str) -> Any:
    elem = element_type(field_type)
    if elem is not None:
        if not isinstance(value, (list, tuple)):
            raise FieldError(f"field {path!r} ({field_type}) needs a list, got {value!r}")
        return [_convert(elem, v, f"{path}.{i}") for i, v in enumerate(value)]
    base = field_type.split("<")[0]
    if "/" in field_type:
        if not isinstance(value, Mapping):
            raise FieldError(f"field {path!r} ({field_type}) needs a mapping, got {value!r}")
        return fill_message(import_message_type(_message_type_name(field_type))(), value, path)
    if base in _FLOAT_TYPES:
        return float(value)
    if base in _INTEGER_TYPES:
        return int(value)
    if base == "boolean":
        return bool(value)
    if base == "octet":  # a ROS ``byte``: rclpy holds it as a length-1 bytes
        return bytes([int(value)]) if isinstance(value, int) else bytes(value)
    if base in ("string", "wstring"):
        return str(value)
    return value


def fill_message(msg: Any, values: Mapping[str, Any] | None, path: str = "") -> Any:
    """Set fields of ``msg`` from a (YAML-parsed) mapping, recursively; returns ``msg``.

    Args:
        msg: a message instance.
        values: field name -> value; nested messages as mappings, sequences as lists.
        path: prefix used in error messages.
    """
    if not values:
        return msg
    if not isinstance(values, Mapping):
        raise FieldError(f"{path or 'message'}: expected a mapping of fields, got {values!r}")
    fields = msg.get_fields_and_field_types()
    for name, value in values.items():
        where = f"{path}.{name}" if path else str(name)
        if name not in fields:
            raise FieldError(f"field {where!r} does not exist in {type(msg).__name__} (fields: {', '.join(fields)})")
        try:
            setattr(msg, name, _convert(fields[name], value, where))
        except (AssertionError, TypeError, ValueError) as exc:
            if isinstance(exc, FieldError):
                raise
            raise FieldError(f"field {where!r} ({fields[name]}): cannot take {value!r}") from None
    return msg
