"""The CDR of rclpy messages for bags: exactly the bytes the middleware writes for each field, padding zeroed.

``rclpy.serialization.serialize_message`` returns the buffer the middleware sized from an estimate, not
the CDR it wrote: a ``trajectory_msgs/JointTrajectory`` target comes back 12 bytes too long, and the
tail and the alignment padding inside are uninitialised memory. A bag of those bytes leaks process
memory and fails every strict reader (``rosbags``: "CDR message size mismatch"). Here each rclpy
message is converted field by field, driven by ``rosbags``' definition of its type, into the
``rosbags`` message and serialised by ``rosbags`` (little endian, nothing after the last field): the
bytes a subscription takes off the wire, except that the alignment padding is zero where Fast DDS
leaves whatever its buffer held. No rclpy import: the conversion only reads attributes.
"""
from __future__ import annotations

from functools import lru_cache
from typing import Any, Callable

import numpy as np

from facet0_ros.bag.typestore import typestore

_Convert = Callable[[Any], Any]
_STRINGS = ("string", "wstring")


def type_name_of(msg: Any) -> str:
    """``pkg/msg/Type`` of an rclpy message (its class lives in ``pkg.msg._type``)."""
    package, interface = type(msg).__module__.split(".")[:2]
    return f"{package}/{interface}/{type(msg).__name__}"


def known_type(type_name: str) -> str:
    """``type_name``, registered in the store from its installed definition if ROS 2 Jazzy's store lacks it."""
    store = typestore()
    if type_name not in store.types:
        from rosbags.typesys import get_types_from_msg  # noqa: PLC0415 (with the store)

        from facet0_ros.bag.definitions import message_definition  # noqa: PLC0415 (only for a type outside the store)

        store.register(get_types_from_msg(message_definition(type_name), type_name))
    return type_name


def _signed_byte(value: Any) -> int:
    """An rclpy ``byte`` (``bytes`` of length 1) as ``rosbags`` packs it (a signed char: the same bit pattern)."""
    return int.from_bytes(value if isinstance(value, bytes) else bytes([value]), "little", signed=True)


def _bytes_array(values: Any) -> np.ndarray:
    """An rclpy ``byte[]`` (a list of 1-byte ``bytes``, or ``bytes``) as ``rosbags`` holds it: (N,) int8."""
    data = values if isinstance(values, (bytes, bytearray)) else b"".join(values)
    return np.frombuffer(data, dtype=np.int8)


def _numeric_array(dtype: str) -> _Convert:
    """rclpy numeric sequences and arrays (``array.array``, numpy arrays, lists) as (N,) numpy arrays."""
    return lambda values: np.asarray(values, dtype=dtype)


def _base(name: str) -> _Convert:
    return _signed_byte if name == "byte" else (lambda value: value)


def _field(desc: tuple[Any, Any]) -> _Convert:
    """The converter of one field, from its ``rosbags`` field description."""
    from rosbags.interfaces import Nodetype  # noqa: PLC0415 (with the store)

    kind, detail = desc
    if kind == Nodetype.NAME:
        return _converter(detail)
    if kind == Nodetype.BASE:
        return _base(detail[0])
    (item_kind, item), _ = detail  # an array or a sequence
    if item_kind == Nodetype.NAME:
        convert = _converter(item)
        return lambda values: [convert(value) for value in values]
    if item[0] in _STRINGS:
        return list
    if item[0] == "byte":
        return _bytes_array
    return _numeric_array({"bool": "bool", "char": "uint8"}.get(item[0], item[0]))


@lru_cache(maxsize=None)
def _converter(type_name: str) -> _Convert:
    """rclpy message of ``type_name`` -> the ``rosbags`` message with the same field values."""
    store = typestore()
    cls = store.types[known_type(type_name)]
    fields = tuple((name, _field(desc)) for name, desc in store.get_msgdef(type_name).fields)
    return lambda msg: cls(**{name: convert(getattr(msg, name)) for name, convert in fields})


def to_rosbags(msg: Any, type_name: str | None = None) -> Any:
    """The ``rosbags`` message equal field for field to the rclpy message ``msg``.

    Args:
        msg: an rclpy message (or any object with the type's fields).
        type_name: ``pkg/msg/Type``; derived from ``msg``'s class when None.
    """
    return _converter(type_name or type_name_of(msg))(msg)


def serialize(msg: Any, type_name: str | None = None) -> bytes:
    """The CDR of ``msg`` (encapsulation header included), as a subscription takes it off the wire.

    Args:
        msg: an rclpy message (or any object with the type's fields).
        type_name: ``pkg/msg/Type``; derived from ``msg``'s class when None.
    """
    name = type_name or type_name_of(msg)
    return bytes(typestore().serialize_cdr(to_rosbags(msg, name), name))
