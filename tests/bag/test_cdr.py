"""The bags' serialiser on every kind of field: rclpy reads back the message it was given, from exactly its CDR."""
from __future__ import annotations

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.msg import ParameterValue
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CameraInfo
from std_msgs.msg import Byte, ByteMultiArray, Char

from facet0_ros.bag.cdr import serialize, type_name_of
from facet0_ros.bag.check import cdr_size

MESSAGES = {
    "sequences of every primitive": ParameterValue(
        type=9, bool_value=True, integer_value=-5, double_value=2.5, string_value="hé",
        byte_array_value=[b"\x00", b"\xff", b"\x80"], bool_array_value=[True, False, True],
        integer_array_value=[1, -2], double_array_value=[0.5], string_array_value=["a", "bcd"]),
    "byte[] above 127": ByteMultiArray(data=[b"\x01", b"\xfe"]),
    "char": Char(data=200),
    "byte": Byte(data=b"\xff"),
    "byte level, empty sequence": DiagnosticStatus(level=b"\x02", name="n"),
    "fixed arrays, nested message": CameraInfo(width=4, k=np.arange(9.0), d=[0.1] * 5),
}


@pytest.mark.parametrize("msg", MESSAGES.values(), ids=MESSAGES.keys())
def test_rclpy_reads_back_the_message_from_exactly_its_cdr(msg) -> None:
    data = serialize(msg)
    assert len(data) == cdr_size(data, type_name_of(msg))
    assert deserialize_message(data, type(msg)) == msg
