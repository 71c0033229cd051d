"""The topic tools against nodes running in the test: list, echo, hz, bw, info, pub, check."""
from __future__ import annotations

import threading
import time
from contextlib import contextmanager
from typing import Iterator

import pytest
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from std_msgs.msg import String

from facet0_ros.plumbing import topics
from facet0_ros.topic_tools.cli import main as topic_main

JUDGE_HZ = 15.0


@contextmanager
def spinning(ros) -> Iterator[None]:
    """Spin the test's executor on a thread while a CLI command runs in the main thread."""
    stop = threading.Event()
    thread = threading.Thread(
        target=lambda: [ros.executor.spin_once(timeout_sec=0.01) for _ in iter(stop.is_set, True)]
    )
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()


def publish_judge(ros, rate_hz: float = JUDGE_HZ) -> None:
    """The probe publishes /task/judge verdicts at ``rate_hz`` from a timer."""
    publisher = topics.create_publisher(ros.probe, "/task/judge", managed=False)
    msg = DiagnosticStatus(
        name="judge", values=[KeyValue(key="phase", value="insert"), KeyValue(key="contact", value="1")]
    )
    ros.probe.create_timer(1.0 / rate_hz, lambda: publisher.publish(msg))


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = topic_main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_list_echo_and_info_see_the_running_publisher(ros, capsys) -> None:
    publish_judge(ros)
    with spinning(ros):
        code, out, _ = run(capsys, "list", "-t", "--spin-time", "2")
        assert code == 0 and "/task/judge [diagnostic_msgs/msg/DiagnosticStatus]" in out.splitlines()

        code, out, _ = run(capsys, "echo", "/task/judge", "--once", "--duration", "10")
        assert code == 0 and out.count("---") == 1
        assert "name: judge" in out and "- key: phase\n  value: insert" in out

        code, out, _ = run(
            capsys, "echo", "/task/judge", "--field", "values.0.value", "--count", "2", "--duration", "10"
        )
        assert code == 0 and out.split() == ["insert", "---", "insert", "---"]

        code, out, _ = run(capsys, "echo", "/task/judge", "--csv", "--once", "--duration", "10")
        assert code == 0 and out.strip().endswith("judge,,,phase,insert,contact,1")

        code, out, _ = run(capsys, "info", "/task/judge", "-v", "--spin-time", "5")
        assert code == 0 and "Type: diagnostic_msgs/msg/DiagnosticStatus" in out and "Publisher count: 1" in out
        assert "Node name: test_probe" in out and "Reliability: RELIABLE" in out


def test_hz_and_bw_measure_the_publishing_rate(ros, capsys) -> None:
    publish_judge(ros)
    with spinning(ros):
        code, out, _ = run(capsys, "hz", "/task/judge", "--duration", "3.0")
        rate = float([line for line in out.splitlines() if line.startswith("average rate:")][-1].split(":")[1])
        code_bw, out_bw, _ = run(capsys, "bw", "/task/judge", "--duration", "2.0")
    assert code == 0 and abs(rate - JUDGE_HZ) < 0.3 * JUDGE_HZ  # shared machine: a generous band
    assert code_bw == 0 and "B/s from" in out_bw and "Message size mean:" in out_bw


def test_pub_once_reaches_a_subscriber_with_the_yaml_fields(ros, capsys) -> None:
    received = ros.collect("/task/instruction")
    with spinning(ros):
        code, out, _ = run(
            capsys, "pub", "/task/instruction", "std_msgs/msg/String", "{data: press the RAM until it clicks}", "--once"
        )
        assert code == 0 and "publishing #1" in out
        assert _wait(lambda: len(received) == 1)
    assert received == [String(data="press the RAM until it clicks")]


def _wait(predicate, timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while not predicate() and time.monotonic() < deadline:
        time.sleep(0.01)
    return predicate()


def test_check_passes_on_a_matching_graph_and_fails_on_rate_type_and_missing(ros, capsys) -> None:
    publish_judge(ros)
    topics.create_publisher(ros.probe, "/task/instruction", managed=False).publish(String(data="x"))
    with spinning(ros):
        code, out, _ = run(
            capsys, "check", "/task/judge", "/task/instruction", "--duration", "2.0", "--spin-time", "0.5"
        )
        assert code == 0 and "graph matches the contract" in out

        slow = topics.create_publisher(ros.probe, "/camera/wrist/image_raw", managed=False)
        ros.probe.create_timer(0.2, lambda: slow.publish(topics.topic_spec("/camera/wrist/image_raw").msg_class()()))
        ros.probe.create_publisher(String, "/gripper/command", 1)  # the wrong type on a contract name
        code, out, _ = run(
            capsys,
            "check",
            "/task/judge",
            "/camera/wrist/image_raw",
            "/gripper/command",
            "/safety/target",
            "--duration",
            "2.0",
            "--spin-time",
            "0.5",
        )
    assert code == 1
    lines = {line.split()[0]: line for line in out.splitlines() if line.startswith("/")}
    assert lines["/task/judge"].endswith("ok")
    assert "RATE:" in lines["/camera/wrist/image_raw"]
    assert "TYPE: graph has std_msgs/msg/String" in lines["/gripper/command"]
    assert "MISSING" in lines["/safety/target"]


@pytest.mark.parametrize(
    "argv, message",
    [
        (("echo", "/no/such/topic", "--spin-time", "0.2"), "not in the contract and has no publisher"),
        (("pub", "/x", "std_msgs/msg/Nope", "{}"), "unknown message type 'std_msgs/msg/Nope'"),
        (("pub", "/x", "std_msgs/msg/String", "{nope: 1}"), "field 'nope' does not exist in String"),
        (("pub", "/x", "std_msgs/msg/String", "{data: [unclosed"), "values are not valid YAML"),
        (("info", "/no/such/topic", "--spin-time", "0.2"), "unknown topic /no/such/topic"),
        (("check", "/not/in/contract"), "not contract topics: /not/in/contract"),
    ],
)
def test_bad_input_exits_non_zero_with_one_line(capsys, argv, message) -> None:
    code, _, err = run(capsys, *argv)
    assert code == 1 and message in err and err.count("\n") == 1 and "Traceback" not in err
