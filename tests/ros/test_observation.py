"""Policy observation: each message transform, the causal wrench history on the 15 Hz timeline, masks and staleness."""
from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from policy_helpers import command

from facet0_ros.observation import (
    GripperToOpening,
    ImageToArray,
    ObservationAssembler,
    ObservationConfig,
    ObservationError,
    PoseToTcp,
    StatusToSubgoal,
    WrenchRing,
    WrenchToArray,
    data_ticks,
    kinematic_state,
)
from facet0_ros.plumbing.messages import to_msg
from facet0_sim.robot import GRIPPER_MAX_WIDTH
from facet0_sim.tasks import TASKS
from msg_schemas.wire import ExpertView, encode_expert_view

RATE = 15.0
FLIP = np.diag([1.0, -1.0, -1.0])  # tool z pointing down


def ramp_stream(ring: WrenchRing, start_s: float, stop_s: float, rate_hz: float = 500.0) -> np.ndarray:
    """Append a wrench whose fx equals its stamp (s) at ``rate_hz``; the stamps."""
    stamps = start_s + np.arange(int(round((stop_s - start_s) * rate_hz))) / rate_hz
    for stamp in stamps:
        ring.append(float(stamp), np.array([stamp, 0.0, 0.0, 0.0, 0.0, 0.0]))
    return stamps


def test_image_round_trips_and_strips_row_padding() -> None:
    image = np.random.default_rng(0).integers(0, 255, size=(4, 5, 3), dtype=np.uint8)
    transform = ImageToArray()
    assert np.array_equal(transform(transform.to_msg(image, 1.0)), image)
    padded = transform.to_msg(image, 1.0)
    rows = np.zeros((4, 16), np.uint8)
    rows[:, :15] = image.reshape(4, 15)
    padded.step, padded.data = 16, rows.tobytes()
    assert np.array_equal(transform(padded), image)
    padded.encoding = "bgr8"
    with pytest.raises(ObservationError, match="encoding 'bgr8'"):
        transform(padded)


def test_pose_gripper_and_wrench_round_trip() -> None:
    rotation = pin.exp3(np.array([0.1, -0.2, 0.3])) @ FLIP
    pose = (np.array([0.5, -0.1, 0.3]), rotation)
    got = PoseToTcp()(PoseToTcp().to_msg(pose, 2.0))
    assert np.allclose(got[0], pose[0]) and np.allclose(got[1], rotation, atol=1e-12)
    state = kinematic_state(got, 0.25)
    assert state.shape == (7,) and np.allclose(pin.exp3(state[3:6]), rotation)
    gripper = GripperToOpening()
    assert gripper(gripper.to_msg(0.25, 2.0)) == pytest.approx(0.25)
    msg = gripper.to_msg(1.0, 2.0)
    msg.position = [2.0 * GRIPPER_MAX_WIDTH]  # wider than the gripper opens: clipped
    assert gripper(msg) == 1.0
    wrench = np.array([1.0, -2.0, 3.0, 0.1, -0.2, 0.3])
    stamp, value = WrenchToArray()(WrenchToArray().to_msg(3.25, wrench))
    assert stamp == pytest.approx(3.25) and np.array_equal(value, wrench)


def test_pose_with_nan_or_zero_quaternion_is_rejected() -> None:
    msg = PoseToTcp().to_msg((np.zeros(3), np.eye(3)), 0.0)
    msg.pose.orientation.w = 0.0
    with pytest.raises(ObservationError, match="unit quaternion"):
        PoseToTcp()(msg)
    msg.pose.orientation.w, msg.pose.position.x = 1.0, math.nan
    with pytest.raises(ObservationError):
        PoseToTcp()(msg)


@pytest.mark.parametrize("task", TASKS.names())
def test_every_subgoal_of_every_task_round_trips(task: str) -> None:
    transform = StatusToSubgoal(task)
    rotation = pin.exp3(np.array([0.0, 0.0, 0.4])) @ FLIP
    for index, goal in enumerate(TASKS.get(task).subgoals):
        state = transform(transform.to_msg(command(task, index, rotation)))
        assert state.index == index and state.subgoal == goal and np.array_equal(state.task_rotation, rotation)
        assert state.subgoal.contact_critical == (goal.verb in ("align", "place", "push", "press"))


def test_data_ticks_are_on_the_15hz_grid_and_never_after_the_decision() -> None:
    ticks = data_ticks(2.01, 10)
    assert ticks.shape == (10,) and ticks[-1] <= 2.01 and ticks[-1] == pytest.approx(30 / RATE)
    assert np.allclose(np.diff(ticks), 1.0 / RATE)
    assert data_ticks(2.0, 1)[-1] == pytest.approx(2.0)  # a decision on a tick counts that tick


def test_history_takes_the_sample_at_or_before_each_tick() -> None:
    ring = WrenchRing(1000)
    ramp_stream(ring, 0.0, 1.5)
    ticks = data_ticks(1.3, 10)
    history, mask = ring.resample(ticks, max_gap_s=0.01)
    assert mask.all()
    # fx = the stamp of the sample used: never after the tick, within one 2 ms sample period of it.
    assert np.all(history[:, 0] <= ticks + 1e-12) and np.all(ticks - history[:, 0] < 1.0 / 500.0 + 1e-9)
    assert np.all(history[:, 1:] == 0.0)


def test_history_is_causal_a_sample_newer_than_the_decision_is_never_used() -> None:
    config = ObservationConfig(wrench_max_gap_s=0.1)
    assembler = ObservationAssembler(config)
    for stamp in np.arange(0.0, 1.0, 0.002):
        assembler.on_wrench(WrenchToArray().to_msg(float(stamp), np.full(6, 1.0)))
    # A spike stamped after the decision time (a sensor clock ahead of the node) must not appear.
    assembler.on_wrench(WrenchToArray().to_msg(1.01, np.full(6, 500.0)))
    observation = assembler.build(now_s=1.005)
    assert observation.wrench_history.shape == (10, 6) and observation.wrench_mask.all()
    assert np.all(observation.wrench_history == 1.0)
    assert observation.wrench_ticks_s[-1] <= 1.005
    later = assembler.build(now_s=1.07)  # once a tick (16 / 15 s) passes the spike, it is used
    assert later.wrench_history[-1, 0] == 500.0


def test_gaps_in_the_stream_are_masked_not_read_as_zero_force() -> None:
    ring = WrenchRing(2000)
    ramp_stream(ring, 0.0, 0.3)
    ramp_stream(ring, 0.6, 1.0)  # the sensor drops out for 0.3 s
    ticks = data_ticks(0.95, 14)  # 0.1333 .. 0.9333 s
    history, mask = ring.resample(ticks, max_gap_s=0.01)
    in_gap = (ticks > 0.3 + 0.01) & (ticks < 0.6)
    assert in_gap.sum() >= 4
    assert np.array_equal(mask, ~in_gap)
    assert np.all(history[in_gap] == 0.0) and np.all(history[~in_gap, 0] > 0.0)


def test_ring_is_allocated_once_keeps_the_newest_and_masks_what_it_dropped() -> None:
    ring = WrenchRing(50)
    stamps_before = ring._stamps
    ramp_stream(ring, 0.0, 1.0)  # 500 samples through a 50-sample ring
    assert len(ring) == 50 and ring._stamps is stamps_before
    assert ring.latest_stamp() == pytest.approx(0.998)
    history, mask = ring.resample(np.array([0.5, 0.95, 0.998]), max_gap_s=0.01)
    assert mask.tolist() == [False, True, True]  # 0.5 s was overwritten: unknown, masked
    assert history[1, 0] == pytest.approx(0.95) and history[2, 0] == pytest.approx(0.998)


def test_ring_rejects_non_finite_and_out_of_order_samples() -> None:
    ring = WrenchRing(10)
    assert ring.append(1.0, np.zeros(6))
    assert not ring.append(0.5, np.zeros(6))  # older than the last
    assert not ring.append(1.1, np.array([math.nan, 0, 0, 0, 0, 0]))
    assert len(ring) == 1 and ring.rejected == 2


def test_config_capacity_covers_the_history_at_the_stream_rate() -> None:
    config = ObservationConfig(wrench_history_length=10, wrench_stream_rate_hz=500.0)
    assert config.ring_capacity >= 500.0 * 11 / RATE
    with pytest.raises(ValueError, match="wrench_history_length = 0"):
        ObservationConfig(wrench_history_length=0)
    with pytest.raises(ValueError, match=r"image_max_age_s = -1.0 s, allowed \(0.0, 10.0\]"):
        ObservationConfig(image_max_age_s=-1.0)


def _fill_state(assembler: ObservationAssembler, stamp_s: float) -> tuple[np.ndarray, np.ndarray]:
    pose = (np.array([0.5, 0.0, 0.3]), FLIP.copy())
    assembler.on_pose(PoseToTcp().to_msg(pose, stamp_s))
    assembler.on_gripper(GripperToOpening().to_msg(1.0, stamp_s))
    return pose


def test_assembled_observation_tracks_image_and_state_staleness() -> None:
    assembler = ObservationAssembler(ObservationConfig(image_max_age_s=0.2, state_max_age_s=0.05))
    image = np.full((4, 6, 3), 7, np.uint8)
    for view, stamp in (("scene_left", 1.0), ("scene_right", 1.0), ("wrist", 0.7)):
        assembler.on_image(view, ImageToArray().to_msg(image, stamp))
    pose = _fill_state(assembler, 1.0)
    assembler.on_subgoal(StatusToSubgoal("ram").to_msg(command("ram", 2)))
    observation = assembler.build(now_s=1.02)
    assert observation.image_mask.tolist() == [True, True, False]
    assert observation.stale_views() == ("wrist",) and observation.image_age_s["wrist"] == pytest.approx(0.32)
    assert np.array_equal(observation.images["scene_left"], image)
    assert observation.state_valid and np.allclose(observation.kinematic_state[:3], pose[0])
    assert observation.kinematic_state[6] == pytest.approx(1.0)
    assert observation.subgoal_index == 2 and observation.subgoal.contact_critical
    assert np.array_equal(observation.task_rotation, FLIP)
    assert not observation.wrench_mask.any()  # no wrench yet: every tick masked
    stale = assembler.build(now_s=1.2)
    assert not stale.state_valid and np.all(stale.kinematic_state == 0.0)


def _expert_view_msg(stamp_s: float) -> object:
    part = (np.array([0.45, 0.1, 0.02]), np.eye(3))
    return to_msg(encode_expert_view(ExpertView(
        stamp_s=stamp_s, part_pose=part, part_held=False, part_goal_pose=(np.array([0.5, 0.07, 0.05]), FLIP),
        slot_frame=(np.array([0.5, 0.07, 0.06]), FLIP), press_points=(), latches_clicked=())))


def test_privileged_view_is_completed_with_subgoal_tcp_pose_and_time_and_ages_out() -> None:
    assembler = ObservationAssembler(ObservationConfig(expert_view_max_age_s=0.1), privileged=True)
    pose = _fill_state(assembler, 5.0)
    assembler.on_subgoal(StatusToSubgoal("ram").to_msg(command("ram", 0)))
    assembler.on_expert_view(_expert_view_msg(stamp_s=123.0), received_s=5.0)  # sim-time stamp: not the age
    view = assembler.build(now_s=5.02).privileged
    assert view is not None and view.time == 5.02 and view.subgoal_index == 0
    assert np.allclose(view.tcp_pose[0], pose[0]) and view.gripper_opening == 1.0 and not view.part_held
    assert assembler.build(now_s=5.2).privileged is None  # older than expert_view_max_age_s
    plain = ObservationAssembler(ObservationConfig())
    with pytest.raises(ObservationError, match="does not accept the privileged"):
        plain.on_expert_view(_expert_view_msg(0.0), received_s=0.0)


def test_clear_forgets_streamed_inputs_and_keeps_the_latched_subgoal() -> None:
    assembler = ObservationAssembler(ObservationConfig())
    _fill_state(assembler, 1.0)
    assembler.on_wrench(WrenchToArray().to_msg(1.0, np.ones(6)))
    assembler.on_subgoal(StatusToSubgoal("ram").to_msg(command("ram", 3)))
    assembler.clear()
    observation = assembler.build(now_s=1.0)
    assert not observation.state_valid and not observation.wrench_mask.any()
    assert observation.subgoal_index == 3  # latched: it is not sent again, so it is kept


def test_observation_arrays_are_writable_and_owned_by_each_observation() -> None:
    """A policy may work in place: no array is read-only, and none is shared with the next observation."""
    assembler = ObservationAssembler(ObservationConfig())
    image = np.full((4, 6, 3), 7, np.uint8)
    for view in ("scene_left", "scene_right", "wrist"):
        assembler.on_image(view, ImageToArray().to_msg(image, 1.0))
    _fill_state(assembler, 1.0)
    assembler.on_wrench(WrenchToArray().to_msg(1.0, np.ones(6)))
    assembler.on_subgoal(StatusToSubgoal("ram").to_msg(command("ram", 2)))
    first = assembler.build(now_s=1.01, coarse_chunk=np.zeros((50, 13)))
    arrays = {"image_mask": first.image_mask, "task_rotation": first.task_rotation,
              "kinematic_state": first.kinematic_state, "wrench_ticks_s": first.wrench_ticks_s,
              "wrench_history": first.wrench_history, "wrench_mask": first.wrench_mask,
              "coarse_chunk": first.coarse_chunk, **{f"images[{v}]": a for v, a in first.images.items()}}
    for name, array in arrays.items():
        assert array.flags.writeable, name
    assert first.images["wrist"].dtype == np.uint8 and first.images["wrist"].shape == (4, 6, 3)
    for array in arrays.values():
        array[...] = 0
    second = assembler.build(now_s=1.01)
    assert np.all(second.images["wrist"] == 7) and second.kinematic_state[6] == pytest.approx(1.0)
    assert np.array_equal(second.task_rotation, FLIP)
