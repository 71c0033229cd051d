"""The executor of the node processes, and their realtime priority."""
from __future__ import annotations

import os
import subprocess
import sys
import threading

import pytest
import rclpy
from std_msgs.msg import Float64

from facet0_ros.executors import executor_kind, make_executor, spin
from facet0_ros.lifecycle import apply_realtime_priority


def test_the_executor_kind_comes_from_the_environment_and_a_bad_one_is_named() -> None:
    assert executor_kind({}) == "events"
    assert executor_kind({"FACET0_EXECUTOR": "single"}) == "single"
    with pytest.raises(ValueError, match=r"FACET0_EXECUTOR = 'multi', allowed \('events', 'single'\)"):
        executor_kind({"FACET0_EXECUTOR": "multi"})


@pytest.mark.parametrize("kind", ["events", "single"])
def test_spin_dispatches_until_stopped(ros, kind) -> None:
    executor = make_executor(ros.context, kind)
    node = rclpy.create_node("spin_probe", context=ros.context)
    received: list[float] = []
    node.create_subscription(Float64, "/spin_probe", lambda msg: received.append(msg.data), 10)
    publisher = node.create_publisher(Float64, "/spin_probe", 10)
    node.create_timer(0.01, lambda: publisher.publish(Float64(data=1.0)))
    executor.add_node(node)
    stop = threading.Event()
    threading.Timer(0.5, stop.set).start()
    spin(executor, ros.context, stop)  # returns once stop is set
    count = len(received)
    executor.shutdown()
    node.destroy_node()
    assert stop.is_set() and 10 <= count <= 60


def test_realtime_priority_zero_keeps_the_normal_scheduler() -> None:
    assert not apply_realtime_priority(0, "probe")
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


def test_realtime_priority_sets_sched_fifo_or_warns_when_refused() -> None:
    code = ("import os, sys; from facet0_ros.lifecycle import apply_realtime_priority as a; "
            "ok = a(10, 'probe'); print(ok, os.sched_getscheduler(0) == os.SCHED_FIFO)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    applied, fifo = result.stdout.split()
    assert applied == fifo  # applied exactly when the process runs under SCHED_FIFO
    if applied == "False":
        assert "realtime_priority 10 refused" in result.stderr
