"""The realtime cell fails loudly: a node that dies ends the run at once, naming it, and no node outlives
its launcher, however the launcher died."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from facet0_ros.bag.reader import BagReader
from facet0_ros.commands.run import (
    CellFailure,
    RunOptions,
    realtime_description,
    run_realtime,
)
from facet0_ros.plumbing.lifecycle import attach_with_retry
from facet0_ros.plumbing.signals import SHUTDOWN_DEADLINE_S
from msg_schemas.share import params_dir

FACET0 = [sys.executable, "-m", "facet0_ros.commands.cli"]


def _children(pid: int) -> list[int]:
    """Processes whose parent is ``pid``."""
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                found.append(int(entry))
    return found


def _alive(pids) -> list[int]:
    alive = []
    for pid in pids:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            continue
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        if state != "Z":
            alive.append(pid)
    return alive


def _in_sessions(sessions) -> list[tuple[int, str]]:
    """(pid, state) of every process, zombies included, in one of ``sessions`` (a node is its session's leader)."""
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                fields = Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[3]) in sessions:
                found.append((int(entry), fields[0]))
    return found


def _wait_for_line(process: subprocess.Popen, text: str, timeout_s: float) -> list[str]:
    lines, deadline = [], time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        line = process.stderr.readline()
        if not line and process.poll() is not None:
            break
        lines.append(line)
        if text in line:
            return lines
    raise AssertionError(f"{text!r} not seen within {timeout_s} s: {''.join(lines)[-3000:]}")


def _node_pid(parent: int, executable: str) -> int:
    for pid in _children(parent):
        if f"/{executable}\0" in Path(f"/proc/{pid}/cmdline").read_text():
            return pid
    raise AssertionError(f"no {executable} child of {parent}")


def test_attaching_retries_with_a_log_line_until_the_segment_appears_and_names_it_when_it_never_does(capsys):
    now = [0.0]
    attempts = []

    def attach(segment: str):
        attempts.append(now[0])
        if now[0] < 5.0:
            raise FileNotFoundError(f"no segment /dev/shm/{segment}")
        return "devices"

    def sleep(seconds: float) -> None:
        now[0] += seconds

    assert attach_with_retry(attach, "cell", 60.0, "arm_driver", clock=lambda: now[0], sleep=sleep) == "devices"
    assert len(attempts) == 21 and "waiting for device segment 'cell'" in capsys.readouterr().err
    now[0], attempts[:] = 0.0, []
    with pytest.raises(FileNotFoundError, match=r"arm_driver: no device segment 'cell' after 2 s"):
        attach_with_retry(attach, "cell", 2.0, "arm_driver", clock=lambda: now[0], sleep=sleep)


def test_attaching_gives_up_at_once_when_a_stop_is_requested():
    # A node whose launcher died while it waited for the sim's segment: it stops, instead of waiting out the timeout.
    now, attempts = [0.0], []

    def attach(segment: str):
        attempts.append(now[0])
        raise FileNotFoundError(f"no segment /dev/shm/{segment}")

    def sleep(seconds: float) -> None:
        now[0] += seconds

    stopped = lambda: now[0] >= 1.0  # noqa: E731
    assert attach_with_retry(attach, "cell", 60.0, "arm_driver", clock=lambda: now[0], sleep=sleep,
                             stopped=stopped) is None
    assert len(attempts) == 4 and now[0] == 1.0


@pytest.mark.slow
def test_a_node_that_cannot_attach_ends_the_run_at_once_naming_it(tmp_path):
    description = yaml.safe_load((params_dir() / "cell.yaml").read_text())
    for entry in description["cell"]["nodes"]:
        entry["params_file"] = str(params_dir().parent / entry["params_file"])
        if entry["name"] == "arm_driver":  # -p overrides win over the run's params file
            entry["args"] = ["--ros-args", "-p", f"device_segment:=facet0_absent_{os.getpid()}",
                             "-p", "device_attach_timeout_s:=1.0"]
    path = tmp_path / "cell.yaml"
    path.write_text(yaml.safe_dump(description))
    start = time.monotonic()
    with pytest.raises(CellFailure) as failure:
        run_realtime(RunOptions(task="ram", mode="realtime", record=False), tmp_path, path)
    took = time.monotonic() - start
    assert failure.value.node == "arm_driver" and failure.value.exit_code not in (None, 0)
    assert any("no device segment" in line for line in failure.value.log_tail)
    assert took < 30.0  # without the check it ran out the 40 s trial timeout; measured here: about 5 s


# Every node under the normal scheduler: on a machine too slow to hold the 200 Hz chain, SCHED_FIFO gave the
# chain both cores and the coarse policy never reported at start-up (seen on a 2-core CI machine). These tests
# are about failures and shutdown, not the schedule.
REALTIME = ["--mode", "realtime", "--no-realtime-priority"]


def _start(tmp_path: Path, command: list[str]) -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            cwd=tmp_path, start_new_session=True)


@pytest.mark.slow
# a driver, and the policy whose chunks the safety operator follows
@pytest.mark.parametrize("victim", ["arm_driver", "refinement_expert"])
def test_a_node_killed_mid_trial_ends_the_run_non_zero_naming_it_and_the_bag_opens(tmp_path, victim):
    # A trial timeout far beyond the wait below: a run that waited for the trial to end would not exit in time.
    run = _start(tmp_path, [*FACET0, "run", "--task", "ram", *REALTIME, "--timeout", "600",
                            "--runs-dir", str(tmp_path)])
    try:
        _wait_for_line(run, "cell ready", 120.0)
        time.sleep(3.0)  # the trial is under way
        nodes = _children(run.pid)
        os.kill(_node_pid(run.pid, victim), signal.SIGKILL)
        _, err = run.communicate(timeout=90.0)
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGKILL)
    assert run.returncode == 1, err[-3000:]
    assert f"node {victim} died (signal SIGKILL)" in err and "during trial 1" in err
    run_dir = next(tmp_path.glob("2*"))
    error = json.loads((run_dir / "results.json").read_text())["error"]
    assert error["node"] == victim and error["exit_code"] == -signal.SIGKILL and error["trial"] == 1
    bag = BagReader(run_dir / "bag_trial1")
    assert bag.indexed and bag.topics()["/joint_states"].message_count > 0
    assert not _alive(nodes)
    # nothing of the nodes' sessions is left, not even a zombie: the launcher reaped what the killed node had
    # started (multiprocessing's resource tracker stayed, defunct, under the host's init)
    assert not _in_sessions(nodes), _in_sessions(nodes)


def _kill_and_wait(launcher: subprocess.Popen, nodes: list[int]) -> float:
    """SIGKILL the launcher; s until every node in ``nodes`` is gone (the shutdown deadline and 5 s at most)."""
    os.kill(launcher.pid, signal.SIGKILL)
    killed = time.monotonic()
    while _alive(nodes) and time.monotonic() < killed + SHUTDOWN_DEADLINE_S + 5.0:
        time.sleep(0.05)
    launcher.wait(timeout=10.0)
    return time.monotonic() - killed


def _describe(pids: list[int]) -> list[str]:
    described = []
    for pid in pids:
        try:
            described.append(Path(f"/proc/{pid}/cmdline").read_text().replace("\0", " "))
        except OSError:
            pass
    return described


# Points of the cell's start-up at which the launcher dies: its first child started, three, all nine, the sim's
# segment in place, and every node up and spinning (2 s later). A node there may be in Python's start-up, parsing
# parameters, waiting for the segment, building itself or spinning.
_KILL_POINTS = (1, 3, 9, "segment", "spinning")


@pytest.mark.slow
def test_sigkill_of_the_launcher_at_any_point_of_start_up_leaves_no_node_and_no_segment(tmp_path):
    for point in _KILL_POINTS:
        segment = f"facet0_kill_{os.getpid()}_{point}"
        (tmp_path / str(point)).mkdir()
        cell = realtime_description(RunOptions(mode="realtime", realtime_priority=False), tmp_path / str(point),
                                    params_dir() / "cell.yaml", segment)
        launcher = _start(tmp_path, [*FACET0, "launch", str(cell)])
        try:
            seen: set[int] = set()
            deadline = time.monotonic() + 120.0
            while not _reached(point, launcher.pid, segment, seen):
                assert time.monotonic() < deadline and launcher.poll() is None, f"the cell never reached {point}"
                time.sleep(0.002)
            if point == "spinning":
                time.sleep(2.0)
            nodes = sorted(seen | set(_children(launcher.pid)))
            gone_after = _kill_and_wait(launcher, nodes)
        finally:
            if launcher.poll() is None:
                launcher.kill()
        assert not _alive(nodes), (point, _describe(_alive(nodes)))
        assert gone_after < 5.0, (point, gone_after)
        assert not os.path.exists(f"/dev/shm/{segment}"), point


def _reached(point: int | str, launcher: int, segment: str, seen: set[int]) -> bool:
    seen.update(_children(launcher))
    if isinstance(point, int):
        return len(seen) >= point
    return len(seen) == 9 and os.path.exists(f"/dev/shm/{segment}")


@pytest.mark.slow
def test_sigkill_of_a_running_facet0_run_leaves_no_node_and_no_segment(tmp_path):
    launcher = _start(tmp_path, [*FACET0, "run", "--task", "ram", *REALTIME, "--no-record",
                                 "--runs-dir", str(tmp_path)])
    try:
        _wait_for_line(launcher, "cell ready", 120.0)
        nodes = _children(launcher.pid)
        own = f"facet0_run_{launcher.pid}_"  # the run's session segment (new_session_name), not another test's
        segments_before = [name for name in os.listdir("/dev/shm") if name.startswith(own)]
        gone_after = _kill_and_wait(launcher, nodes)
    finally:
        if launcher.poll() is None:
            launcher.kill()
    assert len(nodes) == 9 and not _alive(nodes), _describe(_alive(nodes))
    # within a few seconds as a rule; a node whose shutdown stalls in native code is ended by its SIGALRM deadline
    # (seen once, in a CI run of 2026-12-24: every node gone after 15.03 s)
    assert gone_after < SHUTDOWN_DEADLINE_S + 1.0
    assert len(segments_before) == 1
    assert not [name for name in os.listdir("/dev/shm") if name.startswith(own)]
