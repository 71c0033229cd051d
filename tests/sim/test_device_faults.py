"""Device-layer fault injection: the window, each F/T and camera fault on plain samples, both transports."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from facet0_sim.cell import Cell
from facet0_sim.devices.faults import FaultConfig, FaultInjector
from facet0_sim.devices.inprocess import in_process_devices
from facet0_sim.devices.interfaces import FrameSet, WrenchSample
from facet0_sim.devices.shm.clients import attach_cell_devices
from facet0_sim.devices.shm.server import ShmCellServer

RANGE = (100.0, 100.0, 200.0, 5.0, 5.0, 5.0)
DT = 0.005



def wrench(stamp: float, fz: float = -12.0) -> WrenchSample:
    return WrenchSample(stamp, np.array([1.0, -2.0, fz]), np.array([0.1, 0.0, -0.3]), False)


def frames(stamp: float) -> FrameSet:
    return FrameSet(stamp, {"top": np.full((2, 2, 3), int(stamp * 100) % 255, dtype=np.uint8)})


def run_ft(injector: FaultInjector, seconds: float, start: float = 0.0) -> list[WrenchSample]:
    return [injector.ft(wrench(start + k * DT)) for k in range(round(seconds / DT))]


@pytest.mark.parametrize("kwargs, message", [
    ({"ft": "drop"}, "ft"), ({"camera": "black"}, "camera"), ({"start_s": -1.0}, "start_s"),
    ({"duration_s": 0.0}, "duration_s"), ({"duration_s": float("inf")}, "duration_s"),
])
def test_config_names_the_bad_field_and_the_allowed_values(kwargs, message):
    with pytest.raises(ValueError, match=message):
        FaultConfig(**kwargs)


def test_the_window_is_half_open_in_device_time():
    config = FaultConfig(ft="nan", start_s=1.0, duration_s=0.5)
    assert [config.open_at(t) for t in (0.999, 1.0, 1.499, 1.5)] == [False, True, True, False]
    assert config.any and not FaultConfig().any


def test_no_fault_passes_every_sample_through_untouched():
    injector = FaultInjector(RANGE)
    sample = wrench(0.1)
    assert injector.ft(sample) is sample and injector.counts().ft_samples == 0


def test_a_stopped_stream_repeats_the_last_sample_until_the_window_closes():
    injector = FaultInjector(RANGE, FaultConfig(ft="stop", start_s=0.1, duration_s=0.05))
    out = run_ft(injector, 0.2)
    inside = out[20:30]  # stamps 0.100 .. 0.145
    assert {s.stamp for s in inside} == {out[19].stamp} and out[19].stamp == pytest.approx(0.095)
    assert out[30].stamp == pytest.approx(0.150)  # the stream returns with fresh samples
    assert injector.counts().ft_samples == 10


def test_nan_and_saturate_keep_the_stamps_and_corrupt_the_reading():
    nan = FaultInjector(RANGE, FaultConfig(ft="nan"))
    sample = nan.ft(wrench(0.3))
    assert sample.stamp == 0.3 and np.all(np.isnan(sample.force)) and np.all(np.isnan(sample.torque))
    saturated = FaultInjector(RANGE, FaultConfig(ft="saturate")).ft(wrench(0.3))
    assert saturated.saturated and saturated.stamp == 0.3
    np.testing.assert_array_equal(saturated.force, [100.0, -100.0, -200.0])  # full scale toward each true sign
    np.testing.assert_array_equal(saturated.torque, [5.0, 5.0, -5.0])


def test_a_clock_restart_forgets_the_held_sample_and_a_live_change_applies_at_once():
    injector = FaultInjector(RANGE)
    run_ft(injector, 1.0)
    injector.config = FaultConfig(ft="stop")  # a live change, from the first sample of the next trial
    first = injector.ft(wrench(0.0))
    assert first.stamp == 0.0  # the previous trial's last sample is not held into this one
    assert injector.ft(wrench(0.005)).stamp == 0.0
    injector.config = dataclasses.replace(injector.config, ft="none")
    assert injector.ft(wrench(0.010)).stamp == 0.010


def test_a_stalled_camera_holds_its_last_frame_set_and_says_so_without_a_render():
    injector = FaultInjector(RANGE, FaultConfig(camera="stall", start_s=0.2, duration_s=0.3))
    before = injector.frames(frames(1 / 15))
    assert injector.held_frames(0.1) is None  # before the window: render
    assert injector.held_frames(0.3) is before and injector.frames(frames(0.4)) is before
    assert injector.held_frames(0.6) is None and injector.frames(frames(0.6)).stamp == 0.6
    assert injector.counts().frame_reads == 2


def test_in_process_devices_read_through_the_injector(fresh_cell: Cell):
    injector = FaultInjector(fresh_cell.config.ft_sensor.saturation, FaultConfig(ft="stop", camera="stall"))
    devices = in_process_devices(fresh_cell, injector)
    first_wrench, first_frames = devices.ft_sensor.read(), devices.cameras.read_frames()
    fresh_cell.step(fresh_cell.substeps * 20)
    assert devices.ft_sensor.read() is first_wrench and devices.cameras.read_frames() is first_frames
    injector.config = FaultConfig()
    assert devices.ft_sensor.read().stamp == pytest.approx(fresh_cell.time)


def test_the_shm_server_publishes_nothing_new_while_a_fault_holds_a_sample(fresh_cell: Cell):
    injector = FaultInjector(fresh_cell.config.ft_sensor.saturation)
    with ShmCellServer(fresh_cell, faults=injector) as server, attach_cell_devices(server.name) as remote:
        server.step()
        assert remote.ft_sensor.read().stamp == pytest.approx(fresh_cell.time)
        injector.config = FaultConfig(ft="stop", camera="stall", start_s=fresh_cell.time + 1e-6, duration_s=0.1)
        frames_before = server.health().frames_published
        held = remote.ft_sensor.read().stamp
        for _ in range(15):  # 75 ms: one frame set falls due in it
            server.step()
        assert remote.ft_sensor.read().stamp == held  # the record was not rewritten
        assert server.health().frames_published == frames_before
        injector.config = FaultConfig(ft="nan")
        server.step()
        sample = remote.ft_sensor.read()
        assert sample.stamp == pytest.approx(fresh_cell.time) and np.all(np.isnan(sample.force))
        injector.config = FaultConfig()
        for _ in range(14):
            server.step()
        assert server.health().frames_published > frames_before  # the grid kept running through the stall
