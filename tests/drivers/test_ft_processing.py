"""F/T processing: tare, tool-gravity compensation in every orientation, low-pass filter, validity."""
from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from facet0_ros.drivers.ft_processing import FTConfig, FTProcessor, LowPassFilter
from facet0_sim.cell import Cell, CellConfig
from facet0_sim.devices.interfaces import WrenchSample
from facet0_sim.robot import FT_SITE, HOME_POSTURE
from facet0_sim.sensors import FTSensorConfig

TOOL = dict(tool_mass=0.86, tool_com=(-0.008, 0.0, 0.045))
RATE = 500.0
DT = 1.0 / RATE
BIAS = np.array([1.5, -0.8, 2.2, 0.05, -0.03, 0.02])


def free_tool_reading(config: FTConfig, rotation: np.ndarray, contact: np.ndarray = np.zeros(6)) -> np.ndarray:
    """(6,) raw "load" reading of the tool at rest: its weight plus the contact wrench on it, plus the bias."""
    weight = config.tool_mass * rotation.T @ np.asarray(config.gravity)
    gravity = np.concatenate([weight, np.cross(config.tool_com, weight)])
    return gravity + contact + BIAS


def sample(stamp: float, raw: np.ndarray, saturated: bool = False) -> WrenchSample:
    return WrenchSample(stamp=stamp, force=raw[:3].copy(), torque=raw[3:].copy(), saturated=saturated)


def tared(config: FTConfig, rotation: np.ndarray) -> tuple[FTProcessor, float]:
    processor = FTProcessor(config)
    processor.request_tare()
    stamp = 0.0
    for _ in range(config.tare_samples):
        stamp += DT
        processor.process(sample(stamp, free_tool_reading(config, rotation)), rotation)
    return processor, stamp


def random_rotations(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [pin.exp3(v) for v in rng.uniform(-np.pi, np.pi, size=(n, 3))]


@pytest.mark.parametrize("field, value", [("tool_mass", -1.0), ("cutoff_hz", 300.0), ("filter_kind", "bessel"),
                                          ("raw_convention", "push"), ("tare_samples", 0), ("tool_com", (0.0, 0.0))])
def test_config_rejects_bad_values_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        FTConfig(**{field: value})


def test_tare_removes_the_bias():
    config = FTConfig(**TOOL, filter_kind="none")
    processor = FTProcessor(config)
    rotation = pin.exp3(np.array([np.pi, 0.0, 0.0]))
    before = processor.process(sample(DT, free_tool_reading(config, rotation)), rotation)
    np.testing.assert_allclose(before.wrench, BIAS, atol=1e-9)  # untared: the bias shows
    processor, stamp = tared(config, rotation)
    np.testing.assert_allclose(processor.bias, BIAS, atol=1e-9)
    after = processor.process(sample(stamp + DT, free_tool_reading(config, rotation)), rotation)
    assert after.tared and after.valid
    np.testing.assert_allclose(after.wrench, 0.0, atol=1e-9)


def test_gravity_compensation_gives_zero_for_a_free_tool_in_every_orientation():
    config = FTConfig(**TOOL, filter_kind="none")
    processor, stamp = tared(config, np.eye(3))  # tared in one orientation ...
    for rotation in random_rotations(50):  # ... free in every other
        stamp += DT
        out = processor.process(sample(stamp, free_tool_reading(config, rotation)), rotation)
        np.testing.assert_allclose(out.wrench, 0.0, atol=1e-9)
    raw_weight = np.linalg.norm(free_tool_reading(config, np.eye(3))[:3] - BIAS[:3])
    assert raw_weight == pytest.approx(0.86 * 9.81)  # what compensation removed


def test_contact_wrench_is_recovered_with_the_environment_on_tool_sign():
    config = FTConfig(**TOOL, filter_kind="none")
    rotation = random_rotations(1, seed=3)[0]
    processor, stamp = tared(config, rotation)
    contact = np.array([0.0, 0.0, -12.0, 0.1, 0.0, 0.0])  # a surface pushing the tool back along -z
    out = processor.process(sample(stamp + DT, free_tool_reading(config, rotation, contact)), rotation)
    np.testing.assert_allclose(out.wrench, contact, atol=1e-9)


def test_support_convention_reads_the_same_contact():
    load = FTConfig(**TOOL, filter_kind="none")
    support = FTConfig(**TOOL, filter_kind="none", raw_convention="support")
    rotation = random_rotations(1, seed=5)[0]
    contact = np.array([3.0, -1.0, -8.0, 0.0, 0.2, 0.0])
    raw = free_tool_reading(load, rotation, contact) - BIAS
    a = FTProcessor(load).process(sample(DT, raw), rotation)
    b = FTProcessor(support).process(sample(DT, -raw), rotation)
    np.testing.assert_allclose(a.wrench, b.wrench, atol=1e-12)
    np.testing.assert_allclose(a.wrench, contact, atol=1e-9)


@pytest.mark.parametrize("kind", ["first_order", "butterworth"])
def test_filter_attenuates_high_frequency_noise_and_keeps_the_mean(kind):
    cutoff = 20.0
    filt = LowPassFilter(kind, cutoff, RATE, channels=1)
    t = np.arange(2000) * DT
    fast = np.sin(2 * np.pi * 200.0 * t)  # 200 Hz, ten times the cutoff, on a 5 N mean
    out = np.array([filt(np.array([x]))[0] for x in 5.0 + fast])[500:]
    design_gain = {"first_order": 1.0 / np.sqrt(1 + (200.0 / cutoff) ** 2),  # |H| at 10x cutoff
                   "butterworth": 1.0 / np.sqrt(1 + (200.0 / cutoff) ** 4)}[kind]
    amplitude = np.abs(out - 5.0).max()
    assert amplitude < 1.5 * design_gain
    assert abs(out.mean() - 5.0) < 1e-3


def test_butterworth_attenuates_more_than_first_order_above_the_cutoff():
    rng = np.random.default_rng(1)
    noise = rng.normal(0.0, 1.0, size=(3000, 6))
    spread = {}
    for kind in ("first_order", "butterworth"):
        filt = LowPassFilter(kind, 30.0, RATE)
        spread[kind] = np.std([filt(x) for x in noise][100:])
    assert spread["butterworth"] < spread["first_order"] < 0.5


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_nonfinite_input_is_invalid_and_never_zero(bad):
    processor, stamp = tared(FTConfig(**TOOL), np.eye(3))
    raw = free_tool_reading(processor.config, np.eye(3))
    raw[2] = bad
    out = processor.process(sample(stamp + DT, raw), np.eye(3))
    assert not out.valid and not out.usable
    assert np.all(np.isnan(out.wrench))


def test_stale_and_out_of_order_samples_are_invalid():
    config = FTConfig(**TOOL)
    processor, stamp = tared(config, np.eye(3))
    raw = free_tool_reading(config, np.eye(3))
    assert not processor.process(sample(stamp, raw), np.eye(3), now=stamp + 2 * config.stale_timeout).valid
    assert not processor.process(sample(stamp - 5 * DT, raw), np.eye(3)).valid
    assert processor.process(sample(stamp + DT, raw), np.eye(3)).valid


def test_a_restarted_device_clock_restarts_the_stream_and_keeps_a_tare_in_progress():
    config = FTConfig(**TOOL, filter_kind="none", tare_samples=5)
    processor, _ = tared(config, np.eye(3))
    assert processor.process(sample(30.0, free_tool_reading(config, np.eye(3))), np.eye(3)).valid  # a trial ends
    raw = free_tool_reading(config, np.eye(3), contact=np.array([0.0, 0.0, 3.0, 0.0, 0.0, 0.0]))
    processor.request_tare()  # a trial start: the sim resets (device time back to 0) and the driver tares
    outputs = [processor.process(sample(k * DT, raw), np.eye(3)) for k in range(1, 7)]
    assert all(out.valid for out in outputs)  # not "out of order" until device time passes the old stamps
    assert not processor.taring and outputs[-1].tared
    np.testing.assert_allclose(outputs[-1].wrench, 0.0, atol=1e-9)  # the new bias took the 3 N in


def test_saturation_is_flagged_and_makes_the_wrench_unusable():
    processor, stamp = tared(FTConfig(**TOOL), np.eye(3))
    out = processor.process(
        sample(stamp + DT, free_tool_reading(processor.config, np.eye(3)), saturated=True), np.eye(3)
    )
    assert out.valid and out.saturated and not out.usable


def test_filter_restarts_after_a_gap_instead_of_following_stale_state():
    config = FTConfig(**TOOL)
    rotation = np.eye(3)
    processor, stamp = tared(config, rotation)
    contact = np.array([0.0, 0.0, -20.0, 0.0, 0.0, 0.0])
    stamp += 1.0  # the stream stopped for a second, then contact is there
    out = processor.process(sample(stamp, free_tool_reading(config, rotation, contact)), rotation)
    np.testing.assert_allclose(out.wrench, contact, atol=1e-9)



def test_free_tool_in_the_cell_reads_zero_in_every_posture():
    cell = Cell(CellConfig(ft_sensor=FTSensorConfig(noise_std=(0.0,) * 6)))  # the cell's bias, no noise
    try:
        config = FTConfig(
            tool_mass=cell.tool_mass(), tool_com=tuple(cell.tool_com()), filter_kind="none", tare_samples=1
        )
        processor = FTProcessor(config)
        processor.request_tare()
        processor.process(cell.ft_sample(), cell.site_pose(FT_SITE)[1])
        rng = np.random.default_rng(2)
        for k in range(1, 11):
            cell.set_arm_configuration(HOME_POSTURE + rng.uniform(-0.8, 0.8, size=7))
            raw = dataclasses.replace(cell.ft_sample(), stamp=k * DT)  # posed without stepping: stamp it
            out = processor.process(raw, cell.site_pose(FT_SITE)[1])
            assert out.valid and out.stamp == k * DT
            assert np.abs(out.wrench[:3]).max() < 1e-3 and np.abs(out.wrench[3:]).max() < 1e-4
            assert np.linalg.norm(raw.force - processor.bias[:3]) == pytest.approx(cell.tool_mass() * 9.81, rel=1e-3)
    finally:
        cell.close()
