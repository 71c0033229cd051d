"""Shared-memory device transport: torn-free reads across processes, commands, lifetime, staleness."""
from __future__ import annotations

import multiprocessing
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from facet0_sim.cell import Cell
from facet0_sim.devices.layout import ARM_STATE_DTYPE, CellLayout
from facet0_sim.devices.shm.clients import (
    ShmArm,
    ShmCameras,
    ShmFTSensor,
    ShmGripper,
    attach_cell_devices,
)
from facet0_sim.devices.shm.segment import (
    CellSegment,
    DeviceDisconnected,
    new_session_name,
)
from facet0_sim.devices.shm.seqlock import SeqlockRecord, SeqlockTimeout
from facet0_sim.devices.shm.server import ShmCellServer, ShmServerConfig

LAYOUT = CellLayout(view_names=("scene_left", "scene_right", "wrist"), height=96, width=96)
SHM_DIR = Path("/dev/shm")


def _write_counter(segment: CellSegment, k: int) -> None:
    """Every field of the arm state and of the frame set set to the counter ``k``."""
    value = np.full(7, float(k))
    segment.records["arm_state"].write({"stamp": float(k), "position": value, "velocity": value, "effort": value})
    segment.records["frames"].write(
        {"stamp": float(k), "images": np.full((3, 96, 96, 3), k % 256, dtype=np.uint8)}
    )


@pytest.fixture
def segment() -> Iterator[CellSegment]:
    with CellSegment(LAYOUT, new_session_name("test")) as segment:
        _write_counter(segment, 0)
        segment.open()
        yield segment


def _read_until_done(name: str, n_reads: int, results: multiprocessing.Queue) -> None:
    """Child process: read the arm state and the frame set ``n_reads`` times; report what it saw.

    The writer rewrites both records in a tight loop, so on a loaded machine it is often preempted
    mid-write; the reads get 5 s (not a driver's 50 ms) to find a consistent copy: tearing is tested here,
    not latency.
    """
    with ShmArm(name, read_timeout=5.0) as arm, ShmCameras(name, read_timeout=5.0) as cameras:
        torn, arm_values, frame_values = 0, set(), set()
        for i in range(n_reads):
            state = arm.read_state()
            fields = np.concatenate([[state.stamp], state.position, state.velocity, state.effort])
            torn += int(np.any(fields != state.stamp))
            arm_values.add(state.stamp)
            if i % 4 == 0:
                frames = cameras.read_frames()
                pixels = np.stack([frames.images[v] for v in cameras.view_names()])
                torn += int(np.any(pixels != int(frames.stamp) % 256))
                frame_values.add(frames.stamp)
        results.put((torn, len(arm_values), len(frame_values), arm.read_retries + cameras.read_retries))


def test_reader_in_another_process_never_sees_a_torn_sample(segment: CellSegment) -> None:
    context = multiprocessing.get_context("spawn")
    results = context.Queue()
    reader = context.Process(target=_read_until_done, args=(segment.name, 20_000, results))
    reader.start()
    k = 0
    try:
        while results.empty() and reader.is_alive():
            k += 1
            _write_counter(segment, k)
        torn, distinct_arm, distinct_frames, retries = results.get(timeout=60)
    finally:
        reader.join(timeout=60)
    assert reader.exitcode == 0
    assert torn == 0
    # the reader really ran concurrently with the writer: it saw the values change many times (how
    # many depends on how the shared cores interleave the two processes, so the bar is low)
    assert distinct_arm > 20 and distinct_frames > 10, (distinct_arm, distinct_frames, k)


def _read_one_arm_state(name: str, results: multiprocessing.Queue) -> None:
    with ShmArm(name) as arm:
        results.put(arm.read_state().stamp)


def test_client_process_exit_leaves_the_segment_to_the_server(segment: CellSegment) -> None:
    # an independent interpreter has its own resource tracker, as a driver node started by the launcher
    script = (
        "import sys; from facet0_sim.devices.shm.clients import ShmArm; "
        "arm = ShmArm(sys.argv[1]); print(arm.read_state().stamp); arm.close()"
    )
    done = subprocess.run([sys.executable, "-c", script, segment.name], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert float(done.stdout) == 0.0
    # a spawned child shares this process's tracker: it must not drop the server's registration either
    context = multiprocessing.get_context("spawn")
    results = context.Queue()
    child = context.Process(target=_read_one_arm_state, args=(segment.name, results))
    child.start()
    assert results.get(timeout=60) == 0.0
    child.join(timeout=60)
    assert (SHM_DIR / segment.name).exists()
    _write_counter(segment, 7)
    with ShmArm(segment.name) as arm:
        assert arm.read_state().stamp == 7.0


def test_a_plain_shared_memory_attach_would_destroy_the_segment() -> None:
    """The hazard the client's untracked attach avoids: shows the test above can fail."""
    with CellSegment(LAYOUT, new_session_name("test")) as segment:
        script = (
            "import sys; from multiprocessing.shared_memory import SharedMemory; "
            "SharedMemory(sys.argv[1]).close()"
        )
        subprocess.run([sys.executable, "-c", script, segment.name], capture_output=True, timeout=60)
        assert not (SHM_DIR / segment.name).exists()
    # and the owner's close() copes with a segment someone else removed


def test_command_round_trip_carries_a_sequence_that_tells_fresh_from_stale(segment: CellSegment) -> None:
    record = segment.records["arm_command"]
    assert record.sequence() == 0  # never written
    with ShmArm(segment.name) as arm, ShmGripper(segment.name) as gripper:
        torque = np.array([1.0, -2.0, 3.0, -4.0, 0.5, -0.5, 0.25])
        arm.write_torque(torque)
        gripper.command(0.3)
        snapshot, first = record.try_read()
        np.testing.assert_array_equal(snapshot["torque"], torque)
        assert segment.records["gripper_command"].try_read()[0]["opening"] == 0.3
        assert record.try_read()[1] == first  # nothing new written: the same counter, a stale command
        arm.write_torque(2 * torque)
        snapshot, second = record.try_read()
        assert second > first
        np.testing.assert_array_equal(snapshot["torque"], 2 * torque)
        with pytest.raises(ValueError, match="non-finite"):
            arm.write_torque(np.full(7, np.nan))
        with pytest.raises(ValueError, match="shape"):
            arm.write_torque(np.zeros(6))
        with pytest.raises(ValueError, match="opening"):
            gripper.command(1.5)
        assert record.try_read()[1] == second  # refused commands never reach the record


def test_close_leaves_nothing_in_dev_shm_and_disconnects_clients() -> None:
    segment = CellSegment(LAYOUT, new_session_name("test"))
    _write_counter(segment, 3)
    segment.open()
    path = SHM_DIR / segment.name
    arm = ShmArm(segment.name)
    assert path.exists() and arm.read_state().stamp == 3.0
    segment.close()
    segment.close()  # idempotent
    assert not path.exists()
    with pytest.raises(DeviceDisconnected):
        arm.read_state()
    arm.close()
    arm.close()
    with pytest.raises(FileNotFoundError, match="ShmCellServer"):
        ShmArm(segment.name, attach_timeout=0.0)


def test_an_exception_inside_the_context_still_unlinks() -> None:
    name = new_session_name("test")
    with pytest.raises(RuntimeError, match="boom"):
        with CellSegment(LAYOUT, name):
            assert (SHM_DIR / name).exists()
            raise RuntimeError("boom")
    assert not (SHM_DIR / name).exists()


def test_a_segment_is_not_attachable_before_its_header_is_written() -> None:
    with CellSegment(LAYOUT, new_session_name("test")) as segment:
        with pytest.raises(ValueError, match="not a ready Facet-0 cell segment"):
            ShmArm(segment.name, attach_timeout=0.0)
        with pytest.raises(FileExistsError, match="exists"):
            CellSegment(LAYOUT, segment.name)


def test_staleness_grows_while_the_writer_is_stopped(segment: CellSegment) -> None:
    with ShmArm(segment.name) as arm:
        _write_counter(segment, 1)
        fresh = arm.staleness()
        time.sleep(0.05)
        stopped = arm.staleness()
        _write_counter(segment, 2)
        resumed = arm.staleness()
    assert stopped >= fresh + 0.05
    assert resumed < stopped


def test_a_writer_stuck_mid_write_gives_a_bounded_clear_error() -> None:
    buffer = bytearray(ARM_STATE_DTYPE.itemsize)
    record = SeqlockRecord(buffer, 0, ARM_STATE_DTYPE, "arm_state")
    record.write({"stamp": 1.0})
    record._seq[()] = record.sequence() + 1  # what a writer killed mid-write leaves behind
    start = time.monotonic()
    with pytest.raises(SeqlockTimeout, match="odd counter means the writer stopped mid-write"):
        record.read(timeout=0.01)
    assert time.monotonic() - start < 1.0
    assert record.retries > 0
    # a new writer starts from the odd counter and still leaves it even when done
    assert record.write({"stamp": 2.0}) % 2 == 0
    snapshot, _ = record.read(timeout=0.01)
    assert snapshot["stamp"] == 2.0


def test_names_are_validated() -> None:
    with pytest.raises(ValueError, match="name"):
        CellSegment(LAYOUT, "../escape")
    assert new_session_name("a") != new_session_name("a")
    with pytest.raises(ValueError, match="view_names"):
        CellLayout(view_names=("a", "a"), height=96, width=96)
    with pytest.raises(ValueError, match="height: 0 px"):
        CellLayout(view_names=("a",), height=0, width=96)


# The server on a real Cell.



def _command_from_another_process(name: str, torque: np.ndarray, results: multiprocessing.Queue) -> None:
    """Child process: a driver that commands torque and a closing gripper, then waits to see them applied."""
    with attach_cell_devices(name) as devices:
        devices.arm.write_torque(torque)
        devices.gripper.command(0.0)
        deadline = time.monotonic() + 30.0
        while not np.array_equal(devices.arm.read_state().effort, torque) and time.monotonic() < deadline:
            time.sleep(0.001)
        results.put((devices.arm.read_state().effort, devices.gripper.read_state().width))


def test_commands_from_another_process_reach_the_cell(fresh_cell: Cell) -> None:
    torque = np.array([1.5, -1.0, 0.5, 0.25, 0.1, -0.1, 0.05])
    context = multiprocessing.get_context("spawn")
    results = context.Queue()
    with ShmCellServer(fresh_cell) as server:
        opened = fresh_cell.gripper_width()
        driver = context.Process(target=_command_from_another_process, args=(server.name, torque, results))
        driver.start()
        try:
            while results.empty() and driver.is_alive():
                server.step()
            effort, _ = results.get(timeout=60)
        finally:
            driver.join(timeout=60)
        np.testing.assert_array_equal(effort, torque)
        np.testing.assert_array_equal(fresh_cell.arm_applied_torque(), torque)
        health = server.health()
        assert health.arm_commands == 1 and health.gripper_commands == 1  # each applied once, then stale
        for _ in range(40):
            server.step()
        assert fresh_cell.gripper_width() < opened
        assert server.health().arm_commands == 1


def test_the_torque_watchdog_zeroes_a_command_that_is_not_refreshed(fresh_cell: Cell) -> None:
    config = ShmServerConfig(torque_timeout=0.02)
    with ShmCellServer(fresh_cell, config=config) as server, ShmArm(server.name) as arm:
        arm.write_torque(np.full(7, 0.5))
        periods = round(0.02 / fresh_cell.config.control_period)
        for _ in range(periods):
            server.step()
            arm.write_torque(np.full(7, 0.5))  # refreshed every period: held
        assert np.all(arm.read_state().effort == 0.5)
        for _ in range(periods + 2):
            server.step()  # no refresh for longer than the timeout
        assert np.all(fresh_cell.arm_applied_torque() == 0.0)
        assert server.health().torque_timeouts == 1
    with ShmCellServer(fresh_cell) as server, ShmArm(server.name) as arm:  # default: held forever
        arm.write_torque(np.full(7, 0.5))
        for _ in range(2 * periods + 2):
            server.step()
        assert np.all(fresh_cell.arm_applied_torque() == 0.5)
        assert server.health().torque_timeouts == 0


def test_frames_are_published_every_frame_period_and_states_every_control_period(fresh_cell: Cell) -> None:
    config = ShmServerConfig(frame_period=0.02)
    with ShmCellServer(fresh_cell, config=config) as server, ShmCameras(server.name) as cameras:
        start = fresh_cell.time
        frame_stamps = set()
        for _ in range(round(0.1 / fresh_cell.config.control_period)):
            server.step()
            frame_stamps.add(cameras.read_frames().stamp)
        health = server.health()
    assert health.publishes == round(0.1 / fresh_cell.config.control_period) + 1  # + the constructor's
    assert health.frames_published == 6  # at start and each 0.02 s over 0.1 s
    assert np.diff(sorted(frame_stamps)) == pytest.approx(np.full(5, 0.02))
    assert min(frame_stamps) == pytest.approx(start)


def test_frames_keep_their_average_rate_when_the_period_is_not_a_whole_number_of_control_periods(
    fresh_cell: Cell,
) -> None:
    with ShmCellServer(fresh_cell, config=ShmServerConfig(frame_period=1.0 / 15.0)) as server:
        for _ in range(round(1.0 / fresh_cell.config.control_period)):
            server.step()
        assert server.health().frames_published == 16  # t = 0 and 15 more in 1 s: 15 Hz, not 14.3


def test_a_reset_through_the_server_republishes_at_the_new_device_time(fresh_cell: Cell) -> None:
    with ShmCellServer(fresh_cell, config=ShmServerConfig(frame_period=0.02)) as server:
        with ShmArm(server.name) as arm, ShmCameras(server.name) as cameras:
            for _ in range(10):
                server.step()
            server.reset(seed=1)
            assert arm.read_state().stamp == cameras.read_frames().stamp == pytest.approx(fresh_cell.time)
            frames_before = server.health().frames_published
            for _ in range(4):
                server.step()
            assert server.health().frames_published == frames_before + 1  # the schedule restarted too


def test_a_server_that_fails_while_starting_leaves_nothing(fresh_cell: Cell, monkeypatch: pytest.MonkeyPatch) -> None:
    def broken_sensor() -> None:
        raise RuntimeError("sensor offline")

    name = new_session_name("test")
    monkeypatch.setattr(fresh_cell, "ft_sample", broken_sensor)
    with pytest.raises(RuntimeError, match="sensor offline"):
        ShmCellServer(fresh_cell, name)
    assert not (SHM_DIR / name).exists()


def test_a_closed_server_refuses_to_step_and_its_clients_disconnect(fresh_cell: Cell) -> None:
    server = ShmCellServer(fresh_cell)
    with ShmFTSensor(server.name) as sensor:
        assert np.all(np.isfinite(sensor.read().force))
        server.close()
        with pytest.raises(DeviceDisconnected):
            sensor.read()
    with pytest.raises(ValueError, match="closed"):
        server.step()
    assert not (SHM_DIR / server.name).exists()


def _wait_for_arm_sample(name: str, results: multiprocessing.Queue) -> None:
    with ShmArm(name) as arm:
        arm.wait_for_sample(0.0)  # start listening
        results.put("listening")
        results.put((arm.wait_for_sample(10.0), arm.read_state().stamp))


def test_a_driver_in_another_process_wakes_when_the_server_publishes(fresh_cell: Cell) -> None:
    context = multiprocessing.get_context("spawn")
    results = context.Queue()
    with ShmCellServer(fresh_cell) as server:
        reader = context.Process(target=_wait_for_arm_sample, args=(server.name, results))
        reader.start()
        assert results.get(timeout=30.0) == "listening"
        server.step()
        woke, stamp = results.get(timeout=10.0)
        reader.join(timeout=10.0)
    assert woke and stamp == pytest.approx(fresh_cell.time)


def test_each_channel_signals_its_own_samples_and_a_backlog_is_one_wake(fresh_cell: Cell) -> None:
    config = ShmServerConfig(frame_period=0.02)
    with ShmCellServer(fresh_cell, config=config) as server, attach_cell_devices(server.name) as devices:
        for device in (devices.arm, devices.ft_sensor, devices.cameras):
            assert not device.wait_for_sample(0.0)  # listening now; nothing published since
        server.step()  # a state set, no frame set (the next is due at 0.02 s)
        assert devices.arm.wait_for_sample(1.0) and devices.ft_sensor.wait_for_sample(1.0)
        assert not devices.cameras.wait_for_sample(0.0)
        for _ in range(4):  # the frame set at 0.02 s, and four state sets behind the reader
            server.step()
        assert devices.cameras.wait_for_sample(1.0)
        assert devices.arm.wait_for_sample(1.0)
        assert not devices.arm.wait_for_sample(0.0)  # the backlog was drained by the one wake


def test_a_second_listener_on_a_device_is_refused_by_name(fresh_cell: Cell) -> None:
    with ShmCellServer(fresh_cell) as server, ShmArm(server.name) as arm, ShmArm(server.name) as other:
        arm.wait_for_sample(0.0)
        with pytest.raises(OSError, match=rf"cannot listen for 'arm' samples of segment '{server.name}'"):
            other.wait_for_sample(0.0)
        arm.close()
        assert not other.wait_for_sample(0.0)  # the address is free once the first listener closed
        with pytest.raises(DeviceDisconnected, match="is closed"):
            arm.wait_for_sample(0.0)  # a loop around a closed device ends; it does not spin
