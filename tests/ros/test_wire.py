"""The wire codecs: every payload round-trips through a real rclpy message and decodes from plain fields
(a SimpleNamespace standing in for a rosbags or mcap-ros2 decoded message); importing them loads no ROS."""
from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from facet0_ros.plumbing.messages import to_msg
from facet0_sim.tasks import TASKS
from msg_schemas import wire

YAW = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]) @ np.diag([1.0, -1.0, -1.0])
FLIP = np.diag([1.0, -1.0, -1.0])
STATS = wire.SubgoalStats(0.5, 3.25, 1.0, False)
METRICS = wire.TrialMetrics(True, False, 5, 41.5, 2.0, 0.07, 12.5)
RECORD = wire.TrialRecord("ram", 3, 7, "complete", 14.0, METRICS,
                          (wire.SubgoalResult("pick", True, STATS), wire.SubgoalResult("press", False, STATS)))


def as_fields(msg: Any) -> Any:
    """An rclpy message as nested SimpleNamespaces and lists: its fields only, no ROS type."""
    if hasattr(msg, "get_fields_and_field_types"):
        return SimpleNamespace(**{name: as_fields(getattr(msg, name)) for name in msg.get_fields_and_field_types()})
    if isinstance(msg, (list, tuple)) or type(msg).__name__ in ("array", "ndarray"):
        return [as_fields(item) for item in msg]
    return msg


def same(a: Any, b: Any) -> bool:
    """Equality through dataclasses, mappings, sequences and arrays (exact for floats, NaN equal to NaN)."""
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        return type(a) is type(b) and all(same(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a))
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(np.asarray(a), np.asarray(b))
    if isinstance(a, (tuple, list)):
        return isinstance(b, (tuple, list)) and len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a):
        return math.isnan(b)
    return a == b


def through_dds(msg: Any) -> Any:
    """The message after CDR serialisation, as a subscriber or the bag reader gets it."""
    return deserialize_message(serialize_message(msg), type(msg))


def _view(press_points: int = 2) -> wire.ExpertView:
    pose = (np.array([0.45, 0.1, 0.02]), YAW)
    return wire.ExpertView(
        stamp_s=1.25,
        part_pose=pose,
        part_held=True,
        part_goal_pose=(np.array([0.5, 0.07, 0.05]), FLIP),
        slot_frame=(np.array([0.5, 0.07, 0.06]), FLIP),
        press_points=tuple((np.array([0.5, 0.07 + 0.01 * i, 0.07]), FLIP) for i in range(press_points)),
        latches_clicked=tuple(i % 2 == 0 for i in range(press_points)),
    )


CHUNK = np.random.default_rng(0).normal(size=(50, 13))
CODECS = {  # name -> (value, encode(value) -> fields, decode(msg) -> value)
    "chunk": (CHUNK, wire.encode_chunk, wire.decode_chunk),
    "target": (CHUNK[0, :7], wire.encode_target, wire.decode_target),
    "subgoal": (
        wire.SubgoalCommand(2, 3, TASKS.get("ram").subgoals[3], YAW),
        lambda v: wire.encode_subgoal(v, "ram"),
        wire.decode_subgoal,
    ),
    "task_frames": (
        wire.TaskFrames("ram", 4, 9, {"world": (np.zeros(3), np.eye(3)), "ram_slot": (np.ones(3), YAW)}),
        wire.encode_task_frames,
        wire.decode_task_frames,
    ),
    "judge": (
        wire.JudgeVerdict(
            1,
            2.5,
            2,
            True,
            "insert",
            True,
            12.5,
            0.25,
            False,
            STATS,
            dataclasses.replace(METRICS, placement_error_mm=math.nan),
        ),
        lambda v: wire.encode_judge(v, "ram"),
        wire.decode_judge,
    ),
    "trial_record": (
        RECORD,
        lambda v: wire.encode_trial_event(wire.TrialEvent("result", v.task, v.trial, v.seed, record=v)),
        wire.decode_trial_record,
    ),
    "trial_start": (wire.TrialEvent("start", "ram", 3, 7), wire.encode_trial_event, wire.decode_trial_event),
    "trial_stop": (wire.TrialEvent("stop", "ram", 3, 7, "timeout"), wire.encode_trial_event, wire.decode_trial_event),
    "trial_result": (
        wire.TrialEvent("result", "ram", 3, 7, record=RECORD),
        wire.encode_trial_event,
        wire.decode_trial_event,
    ),
    "expert_view": (_view(), wire.encode_expert_view, wire.decode_expert_view),
    "expert_view_no_latches": (_view(0), wire.encode_expert_view, wire.decode_expert_view),
    "stop_state": (wire.StopState(True, "requested on /safety/stop", 12.345, 2), wire.encode_stop_state,
                   wire.decode_stop_state),
    "stop_state_ft_fault": (wire.StopState(True, "ft_fault: /ft/wrench missing 0.2 s", 3.5, 3, wire.STOP_FT_FAULT),
                            wire.encode_stop_state, wire.decode_stop_state),
    "stop_state_released": (wire.StopState(False, "reset on /safety/reset", 13.0, 2), wire.encode_stop_state,
                            wire.decode_stop_state),
}


@pytest.mark.parametrize("name", sorted(CODECS))
def test_each_codec_round_trips_through_an_rclpy_message(name):
    value, encode, decode = CODECS[name]
    assert same(decode(through_dds(to_msg(encode(value)))), value)


@pytest.mark.parametrize("name", sorted(CODECS))
def test_each_decoder_reads_plain_fields(name):
    value, encode, decode = CODECS[name]
    fields = as_fields(to_msg(encode(value)))
    assert isinstance(fields, SimpleNamespace)
    assert same(decode(fields), value)


def test_reset_reply_round_trips_and_names_a_bad_item():
    reply = wire.ResetReply(reset_id=3, seed=11)
    assert wire.encode_reset_reply(reply) == "reset_id=3 seed=11"  # the contract's layout
    assert wire.decode_reset_reply(wire.encode_reset_reply(reply)) == reply
    with pytest.raises(ValueError, match="reset_id: 'x', expected an integer"):
        wire.decode_reset_reply("reset_id=x seed=1")
    with pytest.raises(ValueError, match="item 'id=3'"):
        wire.decode_reset_reply("id=3 seed=1")
    with pytest.raises(ValueError, match="missing value 'seed'"):
        wire.decode_reset_reply("reset_id=3")


def test_a_decode_names_the_topic_and_the_missing_or_bad_value():
    status = as_fields(to_msg(wire.encode_judge(CODECS["judge"][0], "ram")))
    status.values = [kv for kv in status.values if kv.key != "time_s"]
    with pytest.raises(ValueError, match="/task/judge: missing value 'time_s'"):
        wire.decode_judge(status)
    subgoal = as_fields(to_msg(wire.encode_subgoal(CODECS["subgoal"][0], "ram")))
    next(kv for kv in subgoal.values if kv.key == "task_frame_rotation").value = "1 0 0"
    with pytest.raises(ValueError, match="task_frame_rotation.*9 finite numbers"):
        wire.decode_subgoal(subgoal)
    with pytest.raises(ValueError, match="not a result"):
        wire.decode_trial_record(to_msg(wire.encode_trial_event(wire.TrialEvent("start", "ram", 1, 1))))


def test_trial_event_refuses_an_unknown_event_and_a_record_without_a_result():
    with pytest.raises(ValueError, match="'begin' not one of"):
        wire.TrialEvent("begin", "ram", 1, 1)
    with pytest.raises(ValueError, match="record"):
        wire.TrialEvent("stop", "ram", 1, 1, "complete", RECORD)


def test_to_msg_refuses_a_stamp_on_a_type_without_a_header():
    with pytest.raises(ValueError, match="no header"):
        to_msg(wire.StatusFields("x", "", ""), object())


_HEAVY = ("rclpy", "mujoco", "torch", "pinocchio", "rosidl_runtime_py", "builtin_interfaces", "diagnostic_msgs",
          "std_msgs", "trajectory_msgs", "sensor_msgs", "geometry_msgs")
_PROBE = """
import json, sys
def heavy():
    return sorted({m.split('.')[0] for m in sys.modules} & set(%r))
import facet0_sim.tasks.spec
before = heavy()  # what SubGoal's own package loads (facet0_sim's business, not the wire layer's)
import msg_schemas.wire, msg_schemas.contract
msg_schemas.contract.load_contract().chunk_layout
print(json.dumps({"before": before, "after": heavy()}))
"""


def test_importing_the_wire_layer_and_the_contract_loads_no_ros_mujoco_or_torch():
    out = subprocess.run(
        [sys.executable, "-c", _PROBE % (_HEAVY,)], capture_output=True, text=True, timeout=60, check=True
    )
    loaded = json.loads(out.stdout.strip().splitlines()[-1])
    added = sorted(set(loaded["after"]) - set(loaded["before"]))
    assert added == [], f"msg_schemas.wire / msg_schemas.contract load {added}"
    if loaded["before"]:
        pytest.xfail(f"facet0_sim.tasks.spec (SubGoal) loads {loaded['before']} through the facet0_sim.tasks package")
    assert loaded["after"] == []
