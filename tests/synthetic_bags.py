"""Synthetic episode bags with known values, written with the cell's BagWriter and its CDR serialiser.

Every stream encodes its own time so a test can tell which message a sample used: the TCP x of
``/arm/ee_pose`` is its stamp, ``fx`` of ``/ft/wrench`` is its stamp, ``x`` of a ``/safety/target``
is its log time (the time it was applied; its header stamp is ``target_lag_s`` earlier, the
observation time), a frame's pixels are its index mod 256, the part's x in a ``/sim/expert_view``
(20 Hz, with ``expert_view``) is its stamp, and a ``/policy/coarse_chunk`` (10 Hz from CHUNKS_FROM_S, with
``coarse_chunks``) has row k's x at its stamp + k row periods and a predicted fz of -(100 + its stamp).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
from std_msgs.msg import String

from facet0_ros.bag.cdr import serialize
from facet0_ros.bag.metadata import TopicInfo
from facet0_ros.bag.reader import BagReader
from facet0_ros.bag.writer import BagWriter
from facet0_ros.observation import GripperToOpening, ImageToArray, PoseToTcp, WrenchToArray, time_msg
from facet0_ros.plumbing import messages
from facet0_sim.tasks import TASKS
from msg_schemas.wire import (
    ExpertView,
    JudgeVerdict,
    Perturbation,
    SubgoalCommand,
    SubgoalStats,
    TrialEvent,
    TrialMetrics,
    TrialRecord,
    encode_chunk,
    encode_expert_view,
    encode_judge,
    encode_perturbation,
    encode_subgoal,
    encode_target,
    encode_trial_event,
)

TYPES = {
    "/camera/scene_left/image_raw": "sensor_msgs/msg/Image", "/camera/scene_right/image_raw": "sensor_msgs/msg/Image",
    "/camera/wrist/image_raw": "sensor_msgs/msg/Image", "/arm/ee_pose": "geometry_msgs/msg/PoseStamped",
    "/gripper/state": "sensor_msgs/msg/JointState", "/ft/wrench": "geometry_msgs/msg/WrenchStamped",
    "/safety/target": "trajectory_msgs/msg/JointTrajectory", "/task/instruction": "std_msgs/msg/String",
    "/task/subgoal": "diagnostic_msgs/msg/DiagnosticStatus", "/task/judge": "diagnostic_msgs/msg/DiagnosticStatus",
    "/task/trial": "diagnostic_msgs/msg/DiagnosticStatus", "/demo/perturbation": "diagnostic_msgs/msg/DiagnosticStatus",
    "/sim/expert_view": "std_msgs/msg/Float64MultiArray", "/policy/coarse_chunk": "trajectory_msgs/msg/JointTrajectory",
}
OPTIONAL = ("/demo/perturbation", "/sim/expert_view", "/policy/coarse_chunk")  # only when the spec asks for them
CHUNKS_FROM_S, CHUNK_PERIOD_S, ROW_PERIOD_S = 0.5, 0.1, 1.0 / 15.0
VIEW_PERIOD_S = 0.05  # /sim/expert_view at 20 Hz, as cell_sim publishes it
SIZES = {"scene_left": 96, "scene_right": 96, "wrist": 128}  # the wrist view a different size on purpose
OPENING = 0.5
CONTACT_FROM_S = 1.5  # the judge reports contact (phase "insert") from here on


@dataclass(frozen=True)
class BagSpec:
    """What a synthetic bag holds (times s, on the cell clock; log time = stamp except for the targets).

    Args:
        start_s, stop_s: the trial's start and stop events; end_s: the last message.
        target_period_s: s between targets; target_offset_s: the first one's log time; target_lag_s: how much
            earlier its header stamp (the chunk's observation time) is.
        frame_offset_s: each frame's stamp is this much before its 15 Hz tick.
        wrench_gap: [from, to) s with no /ft/wrench sample; image_gap: [from, to) with no frame of any view.
        perturbation: a /demo/perturbation window, or None.
        success: the result's verdict; reason: why the trial ended; skip: topics not written; seed: the trial's seed.
        expert_view: also write ``/sim/expert_view`` (the part, not held, at x = the view's stamp).
        coarse_chunks: also write ``/policy/coarse_chunk`` (a rollout's proposals).
    """

    start_s: float = 0.2
    stop_s: float = 2.8
    end_s: float = 3.0
    target_period_s: float = 0.05
    target_offset_s: float = 0.03
    target_lag_s: float = 0.05
    frame_offset_s: float = 0.01
    wrench_gap: tuple[float, float] | None = None
    image_gap: tuple[float, float] | None = None
    perturbation: tuple[float, float] | None = None
    success: bool = True
    reason: str = "complete"
    skip: tuple[str, ...] = ()
    seed: int = 7
    views: dict[str, int] = field(default_factory=lambda: dict(SIZES))
    expert_view: bool = False
    coarse_chunks: bool = False


def _ns(seconds: float) -> int:
    return int(round(seconds * 1e9))


def _inside(window: tuple[float, float] | None, time_s: float) -> bool:
    return window is not None and window[0] <= time_s < window[1]


def _sensor_messages(spec: BagSpec) -> list[tuple[float, str, object]]:
    out = []
    for step in range(int(round(spec.end_s / 0.005)) + 1):
        t = step * 0.005
        rotation = np.array([[np.cos(t), -np.sin(t), 0.0], [np.sin(t), np.cos(t), 0.0], [0.0, 0.0, 1.0]])
        out.append((t, "/arm/ee_pose", PoseToTcp().to_msg((np.array([t, 0.1, 0.2]), rotation), t)))
        out.append((t, "/gripper/state", GripperToOpening().to_msg(OPENING, t)))
        if not _inside(spec.wrench_gap, t):
            out.append((t, "/ft/wrench", WrenchToArray().to_msg(t, np.array([t, 0.0, -1.0, 0.0, 0.0, 0.0]))))
    for n in range(1, int(spec.end_s * 15.0) + 1):
        t = n / 15.0 - spec.frame_offset_s
        if _inside(spec.image_gap, t):
            continue
        for view, size in spec.views.items():
            image = np.full((size, size, 3), n % 256, dtype=np.uint8)
            out.append((t, f"/camera/{view}/image_raw", ImageToArray().to_msg(image, t)))
    return out


def _target_messages(spec: BagSpec) -> list[tuple[float, str, object]]:
    out, log_s = [], spec.target_offset_s
    while log_s <= spec.end_s:
        msg = messages.to_msg(encode_target(np.array([log_s, 0.1, 0.2, 0.0, 0.0, 0.0, 1.0])))
        msg.header.stamp = time_msg(log_s - spec.target_lag_s)
        out.append((log_s, "/safety/target", msg))
        log_s = round(log_s + spec.target_period_s, 9)
    return out


def _event_messages(spec: BagSpec) -> list[tuple[float, str, object]]:
    task = TASKS.get("ram")
    out: list[tuple[float, str, object]] = [(0.0, "/task/instruction", String(data=task.instruction))]
    for index, at in ((0, spec.start_s), (1, 1.5)):
        command = SubgoalCommand(1, index, task.subgoals[index], np.eye(3))
        out.append((at, "/task/subgoal", messages.to_msg(encode_subgoal(command, "ram"))))
    metrics = TrialMetrics(spec.success, False, 2, 1.0, 0.1, 0.1, spec.stop_s - spec.start_s)
    for n in range(int(spec.end_s * 15.0) + 1):
        t = n / 15.0
        contact = t >= CONTACT_FROM_S
        verdict = JudgeVerdict(1, t, int(t >= 1.5), False, "insert" if contact else "approach", contact, 1.0, 0.0,
                               False, SubgoalStats(0.0, 0.0, 0.0, False), metrics)
        out.append((t, "/task/judge", messages.to_msg(encode_judge(verdict, "ram"))))
    record = TrialRecord("ram", 1, spec.seed, spec.reason, spec.stop_s - spec.start_s, metrics, ())
    for at, event in ((spec.start_s, TrialEvent("start", "ram", 1, spec.seed)),
                      (spec.stop_s, TrialEvent("stop", "ram", 1, spec.seed, spec.reason)),
                      (spec.stop_s, TrialEvent("result", "ram", 1, spec.seed, spec.reason, record))):
        out.append((at, "/task/trial", messages.to_msg(encode_trial_event(event))))
    if spec.perturbation is not None:
        mark = Perturbation(spec.perturbation[0], spec.perturbation[1], (0.01, 0.0, 0.0, 0.0, 0.0, 0.0), 0, "pick")
        out.append((spec.perturbation[0], "/demo/perturbation", messages.to_msg(encode_perturbation(mark))))
    return out


def _view_messages(spec: BagSpec) -> list[tuple[float, str, object]]:
    if not spec.expert_view:
        return []
    out, slot = [], (np.array([0.4, 0.0, 0.1]), np.eye(3))
    for n in range(int(round(spec.end_s / VIEW_PERIOD_S)) + 1):
        t = n * VIEW_PERIOD_S
        view = ExpertView(t, (np.array([t, -0.1, 0.05]), np.eye(3)), False, slot, slot,
                          ((np.array([0.4, 0.02, 0.1]), np.eye(3)), (np.array([0.4, -0.02, 0.1]), np.eye(3))),
                          (False, t > 2.0))
        out.append((t, "/sim/expert_view", messages.to_msg(encode_expert_view(view))))
    return out


def _chunk_messages(spec: BagSpec) -> list[tuple[float, str, object]]:
    if not spec.coarse_chunks:
        return []
    out = []
    for n in range(int(round((spec.end_s - CHUNKS_FROM_S) / CHUNK_PERIOD_S)) + 1):
        t = CHUNKS_FROM_S + n * CHUNK_PERIOD_S
        chunk = np.zeros((50, 13))
        chunk[:, 0], chunk[:, 1], chunk[:, 2], chunk[:, 6] = t + ROW_PERIOD_S * np.arange(50), 0.1, 0.2, 1.0
        chunk[:, 9] = -(100.0 + t)
        msg = messages.to_msg(encode_chunk(chunk))
        msg.header.stamp = time_msg(t)
        out.append((t + 0.01, "/policy/coarse_chunk", msg))
    return out


def write_bag(bag_dir: Path, spec: BagSpec = BagSpec()) -> Path:
    """Write one synthetic episode bag; returns its directory."""
    writer = BagWriter(bag_dir)
    rows = sorted(_sensor_messages(spec) + _target_messages(spec) + _event_messages(spec) + _view_messages(spec)
                  + _chunk_messages(spec), key=lambda r: r[0])
    wanted = {"/demo/perturbation": spec.perturbation is not None, "/sim/expert_view": spec.expert_view,
              "/policy/coarse_chunk": spec.coarse_chunks}
    topics = [t for t in TYPES if t not in spec.skip and (t not in OPTIONAL or wanted[t])]
    for topic in topics:
        writer.add_topic(TopicInfo(topic, TYPES[topic]))
    for log_s, topic, msg in rows:
        if topic in topics:
            writer.write(topic, serialize(msg), _ns(log_s))
    writer.close()
    return Path(bag_dir)


def edited_copy(bag_dir: Path, out_dir: Path, topic: str, edit: Callable[[bytes], bytes], every: int = 1) -> Path:
    """A copy of a bag with ``edit`` applied to the bytes of every ``every``-th message on ``topic`` (from the
    first): e.g. 12 bytes appended after its CDR, as rclpy's serialiser left them after a safety target."""
    reader = BagReader(bag_dir)
    seen = 0
    with BagWriter(out_dir, custom_data=reader.metadata().custom_data) as writer:
        for info in reader.topics().values():
            writer.add_topic(info)
        for message in reader.messages():
            data = message.data
            if message.topic == topic:
                data = edit(data) if seen % every == 0 else data
                seen += 1
            writer.write(message.topic, data, message.log_time_ns, message.publish_time_ns)
    return Path(out_dir)
