"""Per-decision cost of the policy path: scripted backend infer(), observation assembly, chunk encode/decode."""
from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from bench.timing import time_us
from facet0_policy.interface import BackendConfig
from facet0_ros.cores.refinement_expert import RefinementCore, StampedChunk
from facet0_ros.nodes.refinement_expert_node import RefinementConfig
from facet0_ros.observation import (
    VIEWS,
    GripperToOpening,
    ImageToArray,
    ObservationAssembler,
    ObservationConfig,
    PoseToTcp,
    StatusToSubgoal,
    WrenchToArray,
)
from facet0_ros.plumbing.messages import to_msg
from facet0_ros.policy_backend import ScriptedBackend
from facet0_sim.expert import ExpertObservation
from facet0_sim.tasks import TASKS
from msg_schemas.wire import SubgoalCommand, decode_chunk, encode_chunk

STEPS = 1000
WARMUP = 50
IMAGE_SHAPE = (96, 96, 3)  # the cell's default camera size
FLIP = np.diag([1.0, -1.0, -1.0])


def _time_us(step: Callable[[int], object], steps: int = STEPS) -> np.ndarray:
    return time_us(step, steps, WARMUP)


def _command(index: int) -> SubgoalCommand:
    """RAM sub-goal ``index`` with the slot's z-down task frame."""
    return SubgoalCommand(trial=0, index=index, subgoal=TASKS.get("ram").subgoals[index], task_rotation=FLIP)


def _filled_assembler(now_s: float) -> ObservationAssembler:
    """An assembler holding 1 s of 500 Hz wrench, three 96x96 views, state and the RAM align sub-goal."""
    assembler = ObservationAssembler(ObservationConfig())
    for stamp in now_s - 1.0 + np.arange(500) / 500.0:
        assembler.on_wrench(WrenchToArray().to_msg(float(stamp), np.array([0.0, 0.0, -5.0, 0.0, 0.0, 0.0])))
    image = np.zeros(IMAGE_SHAPE, np.uint8)
    for view in VIEWS:
        assembler.on_image(view, ImageToArray().to_msg(image, now_s))
    assembler.on_pose(PoseToTcp().to_msg((np.array([0.5, 0.07, 0.12]), FLIP), now_s))
    assembler.on_gripper(GripperToOpening().to_msg(0.05, now_s))
    assembler.on_subgoal(StatusToSubgoal("ram").to_msg(_command(2)))
    return assembler


def _view(now_s: float) -> ExpertObservation:
    slot = (np.array([0.5, 0.07, 0.06]), FLIP)
    return ExpertObservation(time=now_s, subgoal_index=2, tcp_pose=(np.array([0.5, 0.07, 0.12]), FLIP),
                             gripper_opening=0.05, part_pose=(np.array([0.5, 0.07, 0.085]), np.eye(3)),
                             part_held=True, part_goal_pose=(slot[0] + [0.0, 0.0, 0.02], np.eye(3)), slot_frame=slot,
                             press_points=tuple((slot[0] + [x, 0.0, 0.0], FLIP) for x in (-0.04, 0.04)),
                             latches_clicked=(False, False))


def run() -> list[tuple[str, float, str]]:
    now = 100.0
    assembler = _filled_assembler(now)
    build = _time_us(lambda i: assembler.build(now + 1e-4 * i))
    wrench_msgs = [WrenchToArray().to_msg(now + 1.0 + i / 500.0, np.ones(6)) for i in range(STEPS + WARMUP)]
    ingest = _time_us(lambda i: assembler.on_wrench(wrench_msgs[i]))
    observation = assembler.build(now)
    backend = ScriptedBackend(BackendConfig(task="ram"))
    observations = [dataclasses.replace(observation, privileged=_view(now + 0.05 * i))
                    for i in range(STEPS + WARMUP)]
    infer = _time_us(lambda i: backend.infer(observations[i]))
    chunk = backend.infer(observations[0])
    encode = _time_us(lambda i: to_msg(encode_chunk(chunk)))
    msg = to_msg(encode_chunk(chunk))
    decode = _time_us(lambda i: decode_chunk(msg))
    core = RefinementCore(RefinementConfig(), backend)
    free = dataclasses.replace(observation, subgoal=TASKS.get("ram").subgoals[1], subgoal_index=1)
    coarse = StampedChunk(now - 0.1, chunk)
    pass_through = _time_us(lambda i: core.step(free, coarse))
    return [
        ("scripted backend infer() p50 (RAM align, expert act + chunk)", float(np.median(infer)), "µs"),
        ("scripted backend infer() p99", float(np.percentile(infer, 99)), "µs (coarse <= 100 ms, refine <= 25 ms)"),
        ("observation assembly p50 (3 views, state, K=10 wrench)", float(np.median(build)), "µs"),
        ("observation assembly p99", float(np.percentile(build, 99)), "µs"),
        ("wrench sample ingest p50 (msg -> ring, 500 Hz stream)", float(np.median(ingest)), "µs"),
        ("chunk encode p50 (50 x 13 -> JointTrajectory)", float(np.median(encode)), "µs"),
        ("chunk decode p50 (JointTrajectory -> 50 x 13, checked)", float(np.median(decode)), "µs"),
        ("refinement pass-through step p50 (advance rows)", float(np.median(pass_through)), "µs"),
    ]
