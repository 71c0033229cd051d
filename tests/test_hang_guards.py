"""A hung test fails and names itself; a blocked ROS teardown fails the test instead of hanging the suite."""
from __future__ import annotations

import shutil
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import pytest
from ros_harness import RosHarness, TeardownBlocked

TESTS = Path(__file__).resolve().parent


def _run_pytest(tmp_path: Path, body: str, *options: str) -> subprocess.CompletedProcess:
    """Run one generated test file under this suite's conftest (copied beside it)."""
    for name in ("conftest.py", "ros_harness.py", "watchdog_relay.py"):
        (tmp_path / name).write_text((TESTS / name).read_text())
    (tmp_path / "test_generated.py").write_text(textwrap.dedent(body))
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--rootdir", str(tmp_path),
                           "-o", "timeout=1", *options, str(tmp_path)],
                          capture_output=True, text=True, timeout=60, cwd=tmp_path)


def test_a_test_sleeping_past_its_timeout_fails_by_name_and_the_next_test_runs(tmp_path) -> None:
    result = _run_pytest(tmp_path, """
        import time
        def test_sleeps():
            time.sleep(30)
        def test_after():
            pass
    """)
    assert result.returncode == 1
    assert "FAILED test_generated.py::test_sleeps - Failed: Timeout" in result.stdout
    assert "1 failed, 1 passed" in result.stdout


def test_a_hang_the_timeout_cannot_interrupt_is_dumped_naming_the_test_and_ends_the_run(tmp_path) -> None:
    # SIGALRM blocked in the main thread stands in for a C call that never returns to Python.
    result = _run_pytest(tmp_path, """
        import signal, time
        def test_blocks_in_c():
            signal.pthread_sigmask(signal.SIG_BLOCK, [signal.SIGALRM])
            time.sleep(30)
    """, "-o", "watchdog_margin_s=1")
    assert result.returncode != 0
    assert "Timeout" in result.stderr and "<test test_generated.py::test_blocks_in_c>" in result.stderr
    assert "in test_blocks_in_c" in result.stderr
    # the relay's summary comes last, where a CI log's tail keeps it: the main thread's innermost frames, the test
    tail = result.stderr.rstrip().splitlines()
    assert tail[-1] == ("==== watchdog: test_generated.py::test_blocks_in_c hung past its timeout; "
                        "the run was ended ====")
    assert any(line.startswith("python ") and "test_blocks_in_c (test_generated.py:" in line for line in tail[-12:])
    if shutil.which("gdb"):  # the native stacks: the main thread sleeping in the C library
        assert any(line.startswith("native thread 1 ") for line in tail[-12:])


class _BlockingNode:
    """Stands in for a node whose destroy never returns while ``release`` is unset."""

    def __init__(self) -> None:
        self.release = threading.Event()

    def get_name(self) -> str:
        return "stuck"

    def destroy_node(self) -> None:
        self.release.wait(30.0)


def test_a_teardown_that_blocks_raises_with_every_stack_instead_of_hanging(ros, capfd) -> None:
    stuck = _BlockingNode()
    harness = RosHarness(ros.context, ros.executor)
    harness.nodes.append(stuck)
    with pytest.raises(TeardownBlocked, match=r"destroying nodes \['stuck'\] blocked for over 0.5 s"):
        harness.close(timeout_s=0.5)
    stuck.release.set()
    assert "in destroy_node" in capfd.readouterr().err


def _participant_threads() -> int:
    """Fast DDS event threads of this process: one per live DomainParticipant."""
    names = []
    for task in Path("/proc/self/task").iterdir():
        try:
            names.append((task / "comm").read_text().strip())
        except OSError:  # the thread ended while listed
            pass
    return sum(name.startswith("dds.ev") for name in names)


def test_a_closed_harness_leaves_no_participant_behind_even_with_its_node_in_a_reference_cycle() -> None:
    from rclpy.lifecycle import LifecycleNode  # noqa: PLC0415 (ROS only in the tests that use it)
    from ros_harness import _make_harness  # noqa: PLC0415 (the harness's own constructor, which the fixtures use)

    before = _participant_threads()
    harness = _make_harness("single")
    node = harness.add(LifecycleNode("cyclic", context=harness.context))  # its state machine calls back into it
    assert _participant_threads() == before + 1
    del node  # as the test's frame is gone when its fixtures are torn down
    harness.close()
    assert _participant_threads() <= before
