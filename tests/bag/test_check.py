"""`facet0 bag check` and the sink's CDR: a plain-loop bag passes the strict reader; bytes after a message's CDR
fail it, naming the topic and the count; the sink's bytes read back as the messages it was given."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from rclpy.serialization import deserialize_message
from rosbags.serde import SerdeError
from samples import sample_message
from std_msgs.msg import String
from synthetic_bags import edited_copy

from facet0_ros.bag.cdr import serialize
from facet0_ros.bag.check import check_bag, trailing_bytes
from facet0_ros.bag.cli import main as bag_main
from facet0_ros.bag.reader import BagReader
from facet0_ros.bag.sink import MessageBag
from facet0_ros.bag.typestore import typestore
from facet0_ros.cores.camera_driver import image_msg
from facet0_ros.plumbing.messages import to_msg
from facet0_sim.tasks import TASKS
from msg_schemas.contract import import_message_type, load_contract
from msg_schemas.wire import SubgoalCommand, encode_chunk, encode_subgoal, encode_target

TARGET, SUBGOAL = "/safety/target", "/task/subgoal"


def cell_messages() -> dict[str, list]:
    """Messages as the cell builds them (the safety target rclpy's buffer padded, a subgoal with a byte level,
    a real image), then a sample of every contract type."""
    rng = np.random.default_rng(3)
    stamp = Time(sec=12, nanosec=345)
    command = SubgoalCommand(trial=1, index=2, subgoal=TASKS.get("disk").subgoals[2], task_rotation=np.eye(3))
    out = {spec.name: [sample_message(spec.type, seed) for seed in range(2)] for spec in load_contract().topics}
    out[TARGET] += [to_msg(encode_target(rng.normal(size=7)), stamp)]
    out["/policy/coarse_chunk"] += [to_msg(encode_chunk(rng.normal(size=(50, 13))), stamp)]
    out[SUBGOAL] += [to_msg(encode_subgoal(command, "disk"))]
    out["/camera/wrist/image_raw"] += [image_msg(rng.integers(0, 256, (96, 128, 3), dtype=np.uint8), stamp, "wrist")]
    return out


def plain_bag(bag_dir: Path, sent: dict[str, list]) -> Path:
    bag = MessageBag(bag_dir, sent)
    for topic, msgs in sent.items():
        for i, msg in enumerate(msgs):
            bag.write(topic, msg, 1.0 + i)
    bag.close()
    return bag_dir


def test_a_plain_loop_bag_passes_the_check_and_reads_back_as_the_messages_written(tmp_path: Path, capsys) -> None:
    sent = cell_messages()
    bag = plain_bag(tmp_path / "plain", sent)
    assert bag_main(["check", str(bag)]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0] == f"{bag}: OK ({len(sent)} topics, {sum(map(len, sent.values()))} messages)"
    rows = {line.split()[0]: line.split()[1:] for line in out.splitlines()[1:]}
    assert rows[TARGET] == ["trajectory_msgs/msg/JointTrajectory", "3", "OK"]
    assert rows.keys() == sent.keys()
    types = {spec.name: spec.type for spec in load_contract().topics}
    for message in BagReader(bag).messages():
        assert trailing_bytes(message.data, message.type) == 0
    received: dict[str, list] = {}
    for message in BagReader(bag).messages():
        received.setdefault(message.topic, []).append(
            deserialize_message(message.data, import_message_type(types[message.topic])))
    assert received == sent


def test_a_message_padded_by_trailing_bytes_fails_the_check_naming_the_topic_and_the_count(tmp_path: Path,
                                                                                             capsys) -> None:
    sent = {TARGET: cell_messages()[TARGET], SUBGOAL: cell_messages()[SUBGOAL]}
    good = plain_bag(tmp_path / "good", sent)
    bad = edited_copy(good, tmp_path / "bad", TARGET, lambda data: data + bytes(12), every=2)  # messages 0, 2 of 3
    assert bag_main(["check", str(good), str(bad)]) == 1
    captured = capsys.readouterr()
    assert f"{good}: OK" in captured.out
    assert f"{TARGET}: 2 of 3 messages have 12 trailing bytes after their CDR" in "\n".join(check_bag(bad).errors)
    assert "2 of 3 messages have 12 trailing bytes" in captured.out.split(f"{bad}:", 1)[1]
    assert "1 of 2 bag(s) failed the check" in captured.err
    subgoal_line = next(line for line in captured.out.split(f"{bad}:", 1)[1].splitlines() if SUBGOAL in line)
    assert subgoal_line.endswith("OK")
    with pytest.raises(SerdeError, match="size mismatch"):  # what rosbags (and the dataset reader) says of them
        typestore().deserialize_cdr(next(BagReader(bad).messages([TARGET])).data, "trajectory_msgs/msg/JointTrajectory")


@pytest.mark.parametrize("text, extra, trailing", [
    ("ab", b"", 0),  # 11 bytes of CDR
    ("ab", bytes(1), 0),  # padded to 12, as Fast DDS pads a payload it sends to another process
    ("ab", bytes(2), 2),  # 13: not padding (rosbags lets up to 3 bytes pass, the check does not)
    ("abc", bytes(4), 4),  # 12 + 4: its CDR was a multiple of 4 already
    ("ab", bytes(13), 13),
])
def test_only_padding_to_a_multiple_of_4_bytes_may_follow_the_cdr(text, extra, trailing) -> None:
    assert trailing_bytes(serialize(String(data=text)) + extra, "std_msgs/msg/String") == trailing


def test_a_message_that_does_not_decode_and_a_missing_bag_are_errors(tmp_path: Path, capsys) -> None:
    good = plain_bag(tmp_path / "good", {SUBGOAL: cell_messages()[SUBGOAL]})
    cut = edited_copy(good, tmp_path / "cut", SUBGOAL, lambda data: data[:40], every=3)  # message 0 of 3
    (error,) = check_bag(cut).errors
    assert error.startswith(f"{SUBGOAL}: 1 of 3 messages do not decode as diagnostic_msgs/msg/DiagnosticStatus")
    assert bag_main(["check", str(tmp_path / "nope")]) == 1
    assert f"{tmp_path / 'nope'}: 1 error(s)" in capsys.readouterr().out
