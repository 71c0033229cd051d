"""The executor of the node processes, and their realtime priority."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import pytest
import rclpy
from rclpy.qos import QoSProfile
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from facet0_ros.plumbing.executors import executor_kind, make_executor, spin
from facet0_ros.plumbing.lifecycle import apply_realtime_priority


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


@pytest.mark.parametrize("kind", ["events", "single"])
def test_a_service_answer_waits_behind_the_events_executors_backlog_not_behind_a_wait_set(ros, kind) -> None:
    """Why a process that waits on a service (facet0 run's client) spins the SingleThreadedExecutor: when the
    callbacks fall behind a stream, the EventsExecutor queues one event per arriving message, past what the
    reader's depth keeps, and serves the answer after all of them; a wait set offers each ready entity once
    per pass, so the answer comes within a pass."""
    server = rclpy.create_node("backlog_server", context=ros.context)
    server.create_service(Trigger, "/backlog_probe/trigger", lambda request, response: response)
    publisher = server.create_publisher(Float64, "/backlog_probe", QoSProfile(depth=10))
    server_executor = make_executor(ros.context, "single")
    server_executor.add_node(server)
    stop = threading.Event()
    threads = [threading.Thread(target=spin, args=(server_executor, ros.context, stop), daemon=True),
               threading.Thread(target=_flood, args=(publisher, stop), daemon=True)]
    client_node = rclpy.create_node("backlog_client", context=ros.context)
    received: list[float] = []

    def slow_callback(msg: Float64) -> None:  # 200 messages a second at most: the stream comes faster
        received.append(msg.data)
        time.sleep(0.005)

    client_node.create_subscription(Float64, "/backlog_probe", slow_callback, QoSProfile(depth=10))
    client = client_node.create_client(Trigger, "/backlog_probe/trigger")
    executor = make_executor(ros.context, kind)
    executor.add_node(client_node)
    try:
        for thread in threads:
            thread.start()
        deadline = time.monotonic() + 10.0
        while not (client.service_is_ready() and received) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        flooded = time.monotonic() + 1.0
        while time.monotonic() < flooded:
            executor.spin_once(timeout_sec=0.05)
        count = len(received)
        future = client.call_async(Trigger.Request())
        deadline = time.monotonic() + 60.0
        while not future.done() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert future.done()
        before_answer = len(received) - count
    finally:
        stop.set()
        for thread in threads:
            thread.join(5.0)
        server_executor.shutdown()
        executor.shutdown()
        client_node.destroy_node()
        server.destroy_node()
    if kind == "events":
        assert before_answer >= 50  # the backlog went first
    else:
        assert before_answer <= 20  # a message a pass, and the answer within a few passes


def _flood(publisher, stop: threading.Event) -> None:
    while not stop.is_set():
        publisher.publish(Float64(data=1.0))
        time.sleep(0.001)


def test_realtime_priority_zero_keeps_the_normal_scheduler() -> None:
    assert not apply_realtime_priority(0, "probe")
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


def test_realtime_priority_sets_sched_fifo_or_warns_when_refused() -> None:
    code = ("import os, sys; from facet0_ros.plumbing.lifecycle import apply_realtime_priority as a; "
            "ok = a(10, 'probe'); print(ok, os.sched_getscheduler(0) == os.SCHED_FIFO)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    applied, fifo = result.stdout.split()
    assert applied == fifo  # applied exactly when the process runs under SCHED_FIFO
    if applied == "False":
        assert "realtime_priority 10 refused" in result.stderr


def _stop_probe(body: str) -> subprocess.CompletedProcess:
    code = ("import os, signal, time\nfrom facet0_ros.plumbing.signals import stop_on_signals\n"
            "stop = stop_on_signals()\n" + body)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)


def test_the_first_stop_signal_sets_the_request_and_a_later_one_interrupts() -> None:
    result = _stop_probe(
        "os.kill(os.getpid(), signal.SIGTERM); print(stop.is_set())\n"
        "os.kill(os.getpid(), signal.SIGINT); print('one_request')\n"  # within the repeat window: the same request
        "time.sleep(0.6)\n"
        "try:\n    os.kill(os.getpid(), signal.SIGINT)\nexcept KeyboardInterrupt:\n    print('interrupted')")
    assert result.stdout.split() == ["True", "one_request", "interrupted"], result.stderr


def test_a_stop_request_arms_the_shutdown_deadline_that_ends_a_hung_process() -> None:
    # A shutdown stuck where no Python handler runs still ends: SIGALRM's default action, deadline_s after the request.
    code = ("import os, signal, time\nfrom facet0_ros.plumbing.signals import stop_on_signals\n"
            "stop = stop_on_signals(deadline_s=1.0)\nos.kill(os.getpid(), signal.SIGTERM)\n"
            "print('stopping', flush=True)\ntime.sleep(30)\nprint('still here')")
    started = time.monotonic()
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.returncode == -signal.SIGALRM and result.stdout.split() == ["stopping"], result
    assert time.monotonic() - started < 20.0


def test_a_burst_of_stop_signals_is_one_request_and_never_deadlocks() -> None:
    # What a SIGKILLed launcher sends each child: the parent-death signal once per thread of the launcher as each
    # exits. A handler taking a lock (threading.Event.set) deadlocked on the second signal arriving inside the
    # first; a node's main thread stayed stuck in it after its launcher was gone.
    child = subprocess.Popen(
        [sys.executable, "-c", "import time\nfrom facet0_ros.plumbing.signals import stop_on_signals\n"
         "stop = stop_on_signals()\nprint('ready', flush=True)\n"
         "while not stop.is_set():\n    time.sleep(0.0001)\n"
         "time.sleep(0.2)\nprint('stopped', flush=True)"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "ready"
        for _ in range(200):
            child.send_signal(signal.SIGTERM)
        out, err = child.communicate(timeout=30.0)
    finally:
        if child.poll() is None:
            child.kill()
    assert child.returncode == 0 and out.split() == ["stopped"], err


def test_sigterm_interrupts_a_command_once_as_ctrl_c_does_and_is_restored_after() -> None:
    code = ("import os, signal, time\nfrom facet0_ros.plumbing.signals import interrupt_on_sigterm\n"
            "with interrupt_on_sigterm():\n    try:\n        os.kill(os.getpid(), signal.SIGTERM)\n"
            "        time.sleep(5)\n    except KeyboardInterrupt:\n        print('interrupted')\n"
            "    os.kill(os.getpid(), signal.SIGTERM)\n    time.sleep(0.1)\n    print('ignored')\n"
            "print(signal.getsignal(signal.SIGTERM) == signal.SIG_DFL)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.stdout.split() == ["interrupted", "ignored", "True"], result.stderr


# A node process whose timer callback is 1 s long: the signal arrives in the middle of it. run_node checks the
# command line against a schema; any node's serves, the command line carries no parameters.
_SLOW_CALLBACK_NODE = """
import sys, time
import rclpy
from std_msgs.msg import Float64
from facet0_ros.plumbing.lifecycle import run_node
from facet0_ros.nodes.task_supervisor_node import SCHEMA

def build():
    node = rclpy.create_node("slow_callback")
    publisher = node.create_publisher(Float64, "slow_callback_out", 1)
    def callback():
        print("callback started", flush=True)
        time.sleep(1.0)
        publisher.publish(Float64(data=1.0))
        print("callback done", flush=True)
    node.create_timer(0.1, callback)
    return node

sys.exit(run_node(SCHEMA, build, args=["slow_callback"]))
"""


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_stop_signal_ends_a_node_process_between_callbacks_with_exit_code_zero(sig) -> None:
    node = subprocess.Popen([sys.executable, "-c", _SLOW_CALLBACK_NODE], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        assert node.stdout.readline().strip() == "callback started"
        node.send_signal(sig)
        output, _ = node.communicate(timeout=30.0)
    finally:
        if node.poll() is None:
            node.kill()
    # rclpy's own handler shut the context down under the running callback: its publish raised, exit code 1
    assert node.returncode == 0, output
    assert output.startswith("callback done") and "Traceback" not in output, output
