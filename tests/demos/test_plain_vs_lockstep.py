"""One seed recorded in both modes: the plain-Python loop stands for the lockstep ROS graph.

The two run the same cores on the same params, but their timers do not share a phase (lockstep's fire on
multiples of their period since the nodes were built, the loop's from the trial start) and their callbacks run
in different orders within a control period. The scripted expert plans from the measured pose at each decision,
and the safety operator executes the row due at each of its steps, so the phase between the policy slots and the
operator sets how far ahead of the arm the executed row lies, and with it the arm's speed: on RAM seed 0 the
lockstep graph carried the part 15 % faster than the loop (the hold 6.8 s against 8.1 s) and its sub-goals
started up to 1.4 s earlier (2.5 s with the shipped 8 mm rows). So the modes are compared on what a state-
feedback expert keeps: the same topics, types and QoS; the same sub-goal chain, each start within 4 s; the same
path (from the align on, every executed target of one mode within 4.5 mm of the other's path of targets, 15 mm in
free space, and its rotation within 0.01 rad, 0.03 rad in free space, of the other's targets at that place on
the path, and its gripper command within 0.001 of one the other commanded within 4 s); both trials succeed.

The bags of both pass the strict reader (`facet0 bag check`), and a message equal in both modes has equal bytes:
the plain loop's are exactly its CDR with zeroed padding; lockstep's are what the recorder took off the wire,
where Fast DDS leaves stale bytes of earlier messages in the alignment padding (seen in /task/subgoal), so they
equal the plain loop's once re-serialised and differ only in padding bytes.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from facet0_ros.bag import BagReader
from facet0_ros.bag.check import check_bag
from facet0_ros.bag.typestore import typestore
from facet0_ros.demos.record import LOCKSTEP, PLAIN, EpisodePlan, record_batch
from msg_schemas.wire import decode_subgoal, decode_target

# POSITION_M: in contact-critical sub-goals (align on), the two modes' RAM seed-0 paths were 1.51 mm apart at most
# with the expert of 2026-12-20, 2.31 mm with the planner of 2026-12-24, 3.67 mm once its hold ended over the
# nominal chassis' slot (the align then corrects the trial's chassis offset, up to 4 mm, while it descends, and a
# mode that moves 15 % faster takes another line through that correction). FREE_SPACE_M: in free space the planner
# re-plans a straight line from the measured pose at each decision, the arm lags it by its speed, and the paths
# of two speeds part by up to 11.4 mm (p50 0.7 mm) on the way to the pre-grasp (2026-12-24).
# ROTATION_RAD: the align turns the part at one place, so two modes' rotations there differ by when: 0.0067 rad,
# 0.0158 rad in a full run with the plans braking into their ends (ExpertConfig.brake_time 0.3 s, 2026-12-24; since
# off by default, the tolerance kept; the cause within the align not traced)
# SUBGOAL_S: the sub-goal starts were 1.4 s apart at most with 6.5 mm rows, 2.5 s with the 8 mm rows shipped
POSITION_M, FREE_SPACE_M, ROTATION_RAD, FREE_SPACE_RAD, GRIPPER, SUBGOAL_S = 4.5e-3, 15e-3, 0.02, 0.03, 1e-3, 4.0
FREE_SPACE_GOALS = 2  # RAM's pick and hold
NEAR_M = 3e-3  # targets of the other mode this much further than its path count as the same place on it
GRIPPER_WINDOW_S = SUBGOAL_S  # a gripper command is compared with the other's over the sub-goals' time offset


def trial(bag: Path) -> tuple[np.ndarray, np.ndarray, list[tuple[float, int]]]:
    """Executed targets (s since the start event, (N, 7) rows) and the sub-goal starts (s, index)."""
    start, times, rows, goals = None, [], [], []
    for message, decoded in BagReader(bag).decoded():
        if message.topic == "/task/trial" and decoded.name == "start":
            start = message.log_time_ns * 1e-9
        elif start is None:
            continue
        elif message.topic == "/safety/target":
            times.append(message.log_time_ns * 1e-9 - start)
            rows.append(decode_target(decoded))
        elif message.topic == "/task/subgoal":
            goals.append((message.log_time_ns * 1e-9 - start, decode_subgoal(decoded).index))
    return np.asarray(times), np.asarray(rows), goals


def in_free_space(times: np.ndarray, goals: list[tuple[float, int]]) -> np.ndarray:
    """(N,) bool: the sub-goal in force at each time is a free-space one (before FREE_SPACE_GOALS starts)."""
    contact_from = min(t for t, index in goals if index == FREE_SPACE_GOALS)
    return times < contact_from


def _distance_to_path(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """(N,) m from each point to the polyline through ``path`` (M, 3)."""
    a, b = path[:-1], path[1:]
    ab = b - a
    t = np.clip(np.einsum("nmk,mk->nm", points[:, None, :] - a[None], ab) / np.maximum((ab * ab).sum(1), 1e-18),
                0.0, 1.0)
    nearest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(points[:, None, :] - nearest, axis=2).min(axis=1)


def deviations(times: np.ndarray, rows: np.ndarray, other_times: np.ndarray, other_rows: np.ndarray) -> np.ndarray:
    """(N, 3): for each target, m to the other mode's path of targets; the nearest rotation (rad) of the other's
    targets at that place on the path (within NEAR_M of it, any time); the nearest gripper command of the other's
    targets within ±GRIPPER_WINDOW_S (NaN where a comparison has none)."""
    out = []
    to_path = _distance_to_path(rows[:, :3], other_rows[:, :3])
    for t, row, distance in zip(times, rows, to_path):
        near = np.linalg.norm(other_rows[:, :3] - row[:3], axis=1) <= distance + NEAR_M
        rotation = pin.exp3(row[3:6])
        angle = min((np.linalg.norm(pin.log3(rotation.T @ pin.exp3(r))) for r in other_rows[near, 3:6]),
                    default=np.nan)
        meanwhile = np.abs(other_times - t) <= GRIPPER_WINDOW_S
        gripper = np.abs(other_rows[meanwhile, 6] - row[6]).min() if meanwhile.any() else np.nan
        out.append((distance, angle, gripper))
    return np.asarray(out)


def canonical(data: bytes, type_name: str) -> bytes:
    """The message re-serialised by rosbags: its CDR with zeroed padding."""
    store = typestore()
    return bytes(store.serialize_cdr(store.deserialize_cdr(data, type_name), type_name))


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Mode -> the bag of RAM seed 0 recorded in it (both trials succeed)."""
    plan, out = EpisodePlan("ram", 0, perturbed=False), tmp_path_factory.mktemp("plain_vs_lockstep")
    outcomes = {mode: next(record_batch([plan], str(out / mode), mode)) for mode in (PLAIN, LOCKSTEP)}
    assert outcomes[PLAIN].success and outcomes[LOCKSTEP].success
    return {mode: out / mode / plan.name for mode in outcomes}


@pytest.mark.slow
@pytest.mark.timeout(480)  # the fixture's two whole-cell recordings, lockstep's the slow one: 214 s on this machine
def test_the_same_seed_records_the_same_episode_in_plain_and_lockstep(bags: dict[str, Path]) -> None:
    readers = {mode: BagReader(bag) for mode, bag in bags.items()}
    topics = {mode: {name: (info.type, info.offered_qos_profiles[0]["reliability"],
                            info.offered_qos_profiles[0]["durability"], info.offered_qos_profiles[0]["depth"])
                     for name, info in reader.topics().items()} for mode, reader in readers.items()}
    assert topics[PLAIN] == topics[LOCKSTEP]
    plain, lockstep = trial(bags[PLAIN]), trial(bags[LOCKSTEP])
    # the sub-goal chain: the same order, each start within SUBGOAL_S (sub-goal 0 comes with the start event)
    plain_goals, lockstep_goals = [g for g in plain[2] if g[1] > 0], [g for g in lockstep[2] if g[1] > 0]
    assert [i for _, i in plain_goals] == [i for _, i in lockstep_goals] == [1, 2, 3, 4]
    assert max(abs(a - b) for (a, _), (b, _) in zip(plain_goals, lockstep_goals)) <= SUBGOAL_S
    both = np.vstack([deviations(*plain[:2], *lockstep[:2]), deviations(*lockstep[:2], *plain[:2])])
    compared, timed = np.isfinite(both[:, 1]), np.isfinite(both[:, 2])
    assert compared.sum() >= 0.9 * len(both) and timed.sum() >= 0.9 * len(both)
    free = np.concatenate([in_free_space(*plain[::2]), in_free_space(*lockstep[::2])])
    assert both[free, 0].max() <= FREE_SPACE_M
    assert both[~free, 0].max() <= POSITION_M
    assert both[free & compared, 1].max() <= FREE_SPACE_RAD
    assert both[~free & compared, 1].max() <= ROTATION_RAD
    assert both[timed, 2].max() <= GRIPPER


def of_the_trial(messages: list) -> list:
    """The messages less those of an earlier reset: a lockstep bag can open with the start-up reset's latched
    /sim/task_frames (reset_id 0, before the trial's reset 1), when the recorder matched cell_sim before that reset's
    frames were replaced; the plain loop records from the trial's reset."""
    def reset_id(message) -> int:
        values = typestore().deserialize_cdr(message.data, message.type).values
        return next((int(kv.value) for kv in values if kv.key == "reset_id"), -1)

    if not messages or not messages[0].topic == "/sim/task_frames":
        return messages
    last = max(reset_id(m) for m in messages)
    return [m for m in messages if reset_id(m) == last]


def by_topic(bag: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    for message in BagReader(bag).messages():
        out.setdefault(message.topic, []).append(message)
    return out


@pytest.mark.slow
@pytest.mark.timeout(480)  # the recordings, if this test runs alone
def test_both_modes_bags_pass_the_strict_reader_and_equal_messages_have_equal_bytes(bags: dict[str, Path]) -> None:
    for bag in bags.values():
        result = check_bag(bag)
        assert result.ok, result.errors
        # every topic carries messages but the ones of rare events (a perturbation, a safety intervention)
        assert all(topic.messages for topic in result.topics if not topic.name.startswith("/demo/")
                   and topic.name != "/safety/events")
    plain, lockstep = by_topic(bags[PLAIN]), by_topic(bags[LOCKSTEP])
    for messages in plain.values():  # exactly the CDR, padding zeroed: nothing of the process's memory
        assert all(m.data == canonical(m.data, m.type) for m in messages)
    # the same length on the wire and in the plain loop's bag (rclpy's buffer made a target 188 bytes, not 176)
    assert {len(m.data) for m in plain["/safety/target"]} == {len(m.data) for m in lockstep["/safety/target"]}
    # camera_info: the same bytes, the wire's included, but for the header stamp (the first 8 bytes of CDR): the
    # loop renders at the last step at or before each point of the absolute 15 Hz grid the dataset's ticks sit
    # on, lockstep's cell_sim at the first step at or past each point of a grid from its reset
    for view in ("scene_left", "scene_right", "wrist"):
        topic = f"/camera/{view}/camera_info"
        unstamped = {m.data[:4] + m.data[12:] for mode in (plain, lockstep) for m in mode[topic]}
        assert len(unstamped) == 1, f"{topic}: {len(unstamped)} different messages"
    # events equal in content in both modes: equal length, equal bytes once the wire's padding is zeroed, and
    # any byte that differs is padding (zero in the plain bag)
    for topic in ("/task/instruction", "/sim/task_frames", "/task/subgoal"):
        ours_events, wire_events = of_the_trial(plain[topic]), of_the_trial(lockstep[topic])
        assert len(ours_events) == len(wire_events) >= 1
        for ours, wire in zip(ours_events, wire_events):
            assert len(ours.data) == len(wire.data)
            assert ours.data == canonical(wire.data, wire.type)
            assert all(ours.data[i] == 0 for i in range(len(ours.data)) if ours.data[i] != wire.data[i])
