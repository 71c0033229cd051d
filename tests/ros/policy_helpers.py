"""Policy-node test helpers: a sim clock the test advances, and the cell's inputs to the policy nodes stamped on it."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from rosgraph_msgs.msg import Clock

from facet0_ros.lockstep import spin_until_idle
from facet0_ros.observation import (
    VIEWS,
    GripperToOpening,
    ImageToArray,
    PoseToTcp,
    StatusToSubgoal,
    WrenchToArray,
    time_msg,
)
from facet0_ros.plumbing.messages import to_msg
from facet0_sim.expert import ExpertObservation
from facet0_sim.tasks import TASKS
from msg_schemas.wire import ExpertView, SubgoalCommand, encode_chunk, encode_expert_view
from msg_schemas.wire.camera import image_topic

FLIP = np.diag([1.0, -1.0, -1.0])  # tool z pointing down
SLOT = (np.array([0.5, 0.07, 0.06]), FLIP)
SIM_TIME = {"use_sim_time": True, "autostart": True}


def command(task: str, index: int, task_rotation: np.ndarray = FLIP) -> SubgoalCommand:
    """Sub-goal ``index`` of ``task`` as /task/subgoal carries it (task frame z down by default)."""
    return SubgoalCommand(trial=0, index=index, subgoal=TASKS.get(task).subgoals[index], task_rotation=task_rotation)


@dataclass
class RamScene:
    """A RAM cell as the teleoperator sees it: the part on the feeder or held, the tool above it."""

    tcp_pose: tuple[np.ndarray, np.ndarray] = (np.array([0.45, -0.1, 0.15]), FLIP)
    part_pose: tuple[np.ndarray, np.ndarray] = (np.array([0.45, -0.1, 0.02]), np.eye(3))
    part_held: bool = False
    gripper_opening: float = 1.0
    press_points: tuple = field(default_factory=lambda: tuple(
        (SLOT[0] + np.array([x, 0.0, 0.0]), FLIP) for x in (-0.04, 0.04)))

    def view(self, subgoal_index: int, time: float) -> ExpertObservation:
        """What the scripted expert is given for this scene."""
        return ExpertObservation(time=time, subgoal_index=subgoal_index, tcp_pose=self.tcp_pose,
                                 gripper_opening=self.gripper_opening, part_pose=self.part_pose,
                                 part_held=self.part_held, part_goal_pose=(SLOT[0] + [0.0, 0.0, 0.02], np.eye(3)),
                                 slot_frame=SLOT, press_points=self.press_points, latches_clicked=(False, False))

    def view_msg(self, stamp_s: float) -> Any:
        view = self.view(0, stamp_s)
        return to_msg(encode_expert_view(ExpertView(
            stamp_s=stamp_s, part_pose=view.part_pose, part_held=view.part_held, part_goal_pose=view.part_goal_pose,
            slot_frame=view.slot_frame, press_points=view.press_points, latches_clicked=view.latches_clicked)))


class PolicyInputs:
    """Drives the policy nodes' world on sim time: each ``advance`` publishes /clock and the inputs.

    Args:
        ros: the test's RosHarness.
        scene: what the state and the expert view show.
        task: the task whose sub-goals ``set_subgoal`` publishes.
        step_s: s of sim time per advance step (also the state/wrench/expert-view period).
        image_size: (height, width) px of the frames it publishes.
    """

    def __init__(self, ros: Any, scene: RamScene | None = None, task: str = "ram", step_s: float = 0.01,
                 image_size: tuple[int, int] = (8, 12)) -> None:
        self.ros = ros
        self.scene = scene or RamScene()
        self.task = task
        self.step_s = step_s
        self.now = 1.0
        self.images_on = True
        self.state_on = True
        self.force_n = 0.0  # along tool z, what the wrench stream reads
        self._next_frame = self.now
        self._image = np.full((*image_size, 3), 90, np.uint8)

    def set_subgoal(self, index: int) -> None:
        self.ros.publish("/task/subgoal", StatusToSubgoal(self.task).to_msg(command(self.task, index)))

    def publish(self, topic: str, msg: Any) -> None:
        self.ros.publish(topic, msg)

    def feed_coarse(self, chunk: np.ndarray, count: int = 5, period_s: float = 0.1) -> None:
        """Publish ``chunk`` on /policy/coarse_chunk ``count`` times, stamped now, advancing ``period_s`` after each."""
        for _ in range(count):
            self.publish("/policy/coarse_chunk", to_msg(encode_chunk(chunk), time_msg(self.now)))
            self.advance(period_s)

    def wait_for(self, node_count: int = 1, privileged: bool = True) -> None:
        """Until every input topic has matched ``node_count`` subscriptions (``/sim/expert_view`` only if
        ``privileged``: a learned backend never subscribes it)."""
        topics = ("/clock", "/arm/ee_pose", "/gripper/state", "/ft/wrench", "/task/subgoal")
        for topic in topics + (("/sim/expert_view",) if privileged else ()):
            assert self.ros.wait_for_subscribers(topic, node_count), topic

    def advance(self, seconds: float) -> None:
        """Advance sim time by ``seconds``: each step publishes the inputs stamped with the new time, then the
        tick; spins until every sim-time node's clock reads the tick, then until no callback is ready (the
        timers the tick made due). A fixed 5 ms spin fell behind on a loaded machine: the node judged its
        inputs stale, or its loop skipped a period and its diagnostics warned of a low rate."""
        for _ in range(int(round(seconds / self.step_s))):
            self.now = round(self.now + self.step_s, 9)
            self._publish_inputs()
            tick = Clock(clock=time_msg(self.now))
            self.ros.publish("/clock", tick)
            tick_ns = tick.clock.sec * 1_000_000_000 + tick.clock.nanosec
            nodes = [n for n in self.ros.nodes if n.get_parameter("use_sim_time").value]
            assert self.ros.spin_until(lambda: all(n.get_clock().now().nanoseconds >= tick_ns for n in nodes),
                                       10.0), f"the /clock tick {self.now} s never reached the nodes"
            spin_until_idle(self.ros.executor)

    def _publish_inputs(self) -> None:
        scene, now = self.scene, self.now
        if self.state_on:
            self.ros.publish("/arm/ee_pose", PoseToTcp().to_msg(scene.tcp_pose, now))
            self.ros.publish("/gripper/state", GripperToOpening().to_msg(scene.gripper_opening, now))
            self.ros.publish("/ft/wrench", WrenchToArray().to_msg(now, np.array([0, 0, self.force_n, 0, 0, 0.0])))
            self.ros.publish("/sim/expert_view", scene.view_msg(now))
        if self.images_on and now >= self._next_frame - 1e-9:
            self._next_frame += 1.0 / 15.0
            for view in VIEWS:
                self.ros.publish(image_topic(view), ImageToArray().to_msg(self._image, now, f"{view}_optical"))


def latest_status(diagnostics: list[Any], node_name: str) -> Any:
    """The newest DiagnosticStatus a node published on /diagnostics (None if none)."""
    for array in reversed(diagnostics):
        for status in array.status:
            if status.name == node_name:
                return status
    return None


def status_values(status: Any) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}
