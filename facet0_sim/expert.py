"""The force-aware scripted expert: stands in for force-feedback teleoperation on every task.

It emits what a policy emits, a 7-D absolute target ``[x y z rx ry rz gripper]`` (TCP position m
and rotation vector rad in the base frame, gripper opening fraction) once per decision, from the
privileged state of the fixture. It never sets the controller mode: the force-regulated axes, the
setpoints and F_max come from the sub-goal in force, as they do in the runtime. On a
force-regulated axis the expert's target only says which way to go: a target beyond the surface
(``press_overshoot``) lets the force law drive the contact, a target behind the tool retracts it.

Each sub-goal verb is a short script (a generator) of waypoints: approach, align with the part's
measured pose in the gripper, insert under compliance, press each latch until it clicks, retract.
The expert sees the cell through an ``ExpertObservation`` (what a teleoperator sees), so it runs
the same in the plain-Python loop and behind a ROS policy node.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Iterator

import mujoco
import numpy as np
import pinocchio as pin

from facet0_sim.fixtures.assembly import AssemblyFixture
from facet0_sim.robot import ArmKinematics

Pose = tuple[np.ndarray, np.ndarray]  # (p (3,) m, R (3, 3)) in the base frame
_HALF_TURN = pin.exp3(np.array([0.0, 0.0, math.pi]))
OPEN, CLOSED = 1.0, 0.0


@dataclass(frozen=True)
class ExpertConfig:
    """Waypoint geometry and tolerances of the scripted expert.

    Args:
        approach_height: m, the pre-grasp pose is this far above the grasp pose.
        lift_height: m, a picked part is lifted this far above the feeder.
        transport_clearance: m, the part's bottom edge is this far above the slot entrance while held.
        align_clearance: m, the part's bottom edge stops this far above the entrance to align.
        press_overshoot: m, a target on a force-regulated axis lies this far beyond the surface.
        release_clearance: m, after releasing a part the tool backs off this far along its axis, so
            the fingers clear the part's grip tab before they close again.
        release_opening: how much wider (opening fraction) the gripper opens than the grasp to release.
        transit_clearance: m, the tool travels between press points this far above them, clear of
            grip tabs and of a lever still standing open.
        position_tolerance: m, a waypoint is reached within this distance ...
        angle_tolerance: rad, ... and this rotation.
        guarded_speed: m/s, the target's speed on moves that end in contact (insert, press).
        waypoint_timeout: s, a waypoint not reached within this time is left anyway.
    """

    approach_height: float = 0.05
    lift_height: float = 0.04
    transport_clearance: float = 0.04
    align_clearance: float = 0.0008
    press_overshoot: float = 0.01
    release_clearance: float = 0.035
    release_opening: float = 0.2
    transit_clearance: float = 0.06
    position_tolerance: float = 0.0015
    angle_tolerance: float = 0.03
    guarded_speed: float = 0.008
    waypoint_timeout: float = 3.0

    def __post_init__(self) -> None:
        for name, low, high in (("approach_height", 0.005, 0.2), ("lift_height", 0.005, 0.2),
                                ("transport_clearance", 0.005, 0.1), ("align_clearance", 0.0, 0.005),
                                ("press_overshoot", 0.001, 0.05), ("release_clearance", 0.005, 0.2),
                                ("release_opening", 0.05, 1.0), ("transit_clearance", 0.005, 0.2),
                                ("position_tolerance", 1e-4, 0.02), ("angle_tolerance", 1e-3, 0.3),
                                ("guarded_speed", 1e-4, 0.1), ("waypoint_timeout", 0.1, 30.0)):
            value = getattr(self, name)
            if not (math.isfinite(value) and low <= value <= high):
                raise ValueError(f"ExpertConfig.{name} = {value} out of range [{low}, {high}]")


@dataclass(frozen=True)
class ExpertObservation:
    """The cell as the teleoperator sees it at one decision (poses in the base frame).

    Args:
        time: s.
        subgoal_index: the sub-goal in force.
        tcp_pose: the measured TCP pose.
        gripper_opening: the measured opening fraction [0 closed, 1 open].
        part_pose: the part's pose; part_held: whether the gripper holds it.
        part_goal_pose: the part's installed pose.
        slot_frame: the task frame at the slot entrance (z into the slot).
        press_points: TCP poses to press each latch stage, in click order.
        latches_clicked: one flag per latch stage, in click order.
    """

    time: float
    subgoal_index: int
    tcp_pose: Pose
    gripper_opening: float
    part_pose: Pose
    part_held: bool
    part_goal_pose: Pose
    slot_frame: Pose
    press_points: tuple[Pose, ...]
    latches_clicked: tuple[bool, ...]


def observe(fixture: AssemblyFixture, data: mujoco.MjData, subgoal_index: int, tcp_pose: Pose,
            gripper_opening: float, now: float) -> ExpertObservation:
    """The expert's observation from the fixture's privileged read-outs."""
    return ExpertObservation(time=now, subgoal_index=subgoal_index, tcp_pose=tcp_pose,
                             gripper_opening=gripper_opening,
                             part_pose=fixture.part_pose(data), part_held=fixture.part_held(data),
                             part_goal_pose=fixture.part_goal_pose(data), slot_frame=fixture.slot_frame(data),
                             press_points=fixture.press_points(data), latches_clicked=fixture.latches_clicked(data))


def pose_to_target(pose: Pose, gripper: float) -> np.ndarray:
    """(p, R) and a gripper opening -> the 7-D target [x y z rx ry rz gripper]."""
    return np.concatenate([pose[0], pin.log3(pose[1]), [gripper]])


def _angle_between(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(pin.log3(a.T @ b)))


def _closest_symmetric(rotation: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """``rotation`` or its half-turn about its own z, whichever is closer to ``reference``."""
    flipped = rotation @ _HALF_TURN
    return rotation if _angle_between(rotation, reference) <= _angle_between(flipped, reference) else flipped


class ScriptedExpert:
    """Scripted demonstrations for one task, through the same 7-D target interface as a policy.

    Args:
        fixture: the task's fixture, bound to the cell's model.
        config: waypoint geometry and tolerances.
    """

    def __init__(self, fixture: AssemblyFixture, config: ExpertConfig | None = None) -> None:
        self.fixture = fixture
        self.config = config or ExpertConfig()
        # The wrist orientation every trial starts in (the cell resets the arm to its home posture), from the
        # model rather than the first observation: an expert first asked mid-trial (the refinement slot's, on
        # the first contact-critical sub-goal) must choose the same grasp and goal twins as one asked from the
        # start (with the wrist at the align's start as its reference it stalled in the align of RAM seeds 60, 90).
        self._nominal_tcp = ArmKinematics.from_mjcf().tcp_pose()[1]
        self.reset()

    def reset(self) -> None:
        """Forget the trial: the next act() starts the script of the sub-goal it is given."""
        self._obs: ExpertObservation | None = None
        self._subgoal = -1
        self._script: Iterator[np.ndarray] | None = None
        self._last = np.zeros(7)
        self._part_in_tcp: Pose | None = None

    def act(self, observation: ExpertObservation) -> np.ndarray:
        """The next 7-D target [x y z rx ry rz gripper] for the sub-goal in force."""
        self._obs = observation
        if self._script is None:
            self._last = pose_to_target(observation.tcp_pose, OPEN)
        if observation.part_held:
            self._part_in_tcp = self._relative_part_pose()
        if observation.subgoal_index != self._subgoal:
            self._subgoal = observation.subgoal_index
            self._script = self._script_for(observation.subgoal_index)
        self._last = next(self._script, self._last)
        return self._last.copy()

    # ----- scripts per verb --------------------------------------------------------------
    def _script_for(self, index: int) -> Iterator[np.ndarray]:
        goals = self.fixture.spec.subgoals
        if index >= len(goals):
            return self._retreat()
        verb = goals[index].verb
        rotate_follows = any(g.verb == "rotate" for g in goals[index + 1:])
        scripts: dict[str, Callable[[], Iterator[np.ndarray]]] = {
            "pick": self._pick,
            "hold": lambda: self._transport(keep_yaw=rotate_follows),
            "rotate": lambda: self._transport(keep_yaw=False),
            "align": self._align,
            "place": self._place,
            "push": lambda: self._press(index),
            "press": lambda: self._press(index),
        }
        return scripts[verb]()

    def _pick(self) -> Iterator[np.ndarray]:
        cfg = self.config
        grasp = self._grasp_pose()
        yield from self._move_to(self._raised(grasp, cfg.approach_height), OPEN)
        yield from self._move_to(grasp, OPEN)
        yield from self._wait(lambda: self._obs.part_held, grasp, CLOSED)
        yield from self._hold_at(self._raised(grasp, cfg.lift_height), CLOSED)

    def _transport(self, keep_yaw: bool) -> Iterator[np.ndarray]:
        """Carry the part to above the slot entrance; keep its feeder yaw if a rotate sub-goal follows."""
        p_slot, r_slot = self._obs.slot_frame
        above = p_slot - r_slot[:, 2] * self.config.transport_clearance
        rotation = self._goal_rotation()
        if keep_yaw:
            rotation = self._yaw_preserved(rotation)
        yield from self._hold_at(self._tcp_for_part((above, rotation)), CLOSED)

    def _align(self) -> Iterator[np.ndarray]:
        """Square up over the slot at the transport height, then lower the part to just above it."""
        p_slot, r_slot = self._obs.slot_frame
        transport = p_slot - r_slot[:, 2] * self.config.transport_clearance
        yield from self._move_to(self._tcp_for_part((transport, self._goal_rotation())), CLOSED,
                                 tolerance_scale=0.2)
        above = p_slot - r_slot[:, 2] * self.config.align_clearance
        # re-aim every decision from the part's measured pose in the gripper
        yield from self._guarded(lambda: self._tcp_for_part((above, self._goal_rotation())), CLOSED,
                                 lambda: False, timeout=math.inf)

    def _place(self) -> Iterator[np.ndarray]:
        """Insert at the guarded speed toward a point past the seat; the force law takes over on contact."""
        def beyond() -> Pose:
            p_goal = self._obs.part_goal_pose[0]
            r_slot = self._obs.slot_frame[1]
            return self._tcp_for_part((p_goal + r_slot[:, 2] * self.config.press_overshoot, self._goal_rotation()))

        yield from self._guarded(beyond, CLOSED, lambda: False, timeout=math.inf)

    def _press(self, index: int) -> Iterator[np.ndarray]:
        """Release what is held, then press each latch of this sub-goal's group until it clicks."""
        cfg = self.config
        if self._obs.part_held:
            yield from self._release()
        group = self.fixture.latch_group(index)
        for latch in group:
            point = self._obs.press_points[latch]
            axis = point[1][:, 2]
            rotation = _closest_symmetric(point[1], self._obs.tcp_pose[1])
            transit = (point[0] - axis * cfg.transit_clearance, rotation)  # clear of grip tabs and open levers
            yield from self._close_gripper((self._obs.tcp_pose[0].copy(), self._obs.tcp_pose[1].copy()))
            yield from self._move_over(transit, CLOSED)
            beyond = (point[0] + axis * cfg.press_overshoot, rotation)
            yield from self._guarded(lambda: beyond, CLOSED, lambda: self._obs.latches_clicked[latch],
                                     timeout=4.0 * cfg.waypoint_timeout)
            yield from self._move_to(transit, CLOSED)
        yield from self._hold_at(self._obs.tcp_pose, CLOSED)

    def _release(self) -> Iterator[np.ndarray]:
        """Open the gripper on the part and back off along the tool axis until the fingers clear it."""
        here = (self._obs.tcp_pose[0].copy(), self._obs.tcp_pose[1].copy())
        # open just past the part, not fully: wide-open fingers would strike the walls of a socket
        opening = min(OPEN, self._obs.gripper_opening + self.config.release_opening)
        yield from self._wait(lambda: not self._obs.part_held and self._obs.gripper_opening > opening - 0.02,
                              here, opening)
        clear = (here[0] - here[1][:, 2] * self.config.release_clearance, here[1])
        yield from self._move_to(clear, opening)

    def _close_gripper(self, pose: Pose) -> Iterator[np.ndarray]:
        yield from self._wait(lambda: self._obs.gripper_opening < 0.02, pose, CLOSED)

    def _retreat(self) -> Iterator[np.ndarray]:
        here = (self._obs.tcp_pose[0].copy(), self._obs.tcp_pose[1].copy())
        gripper = CLOSED if self._obs.part_held else OPEN
        yield from self._hold_at(self._raised(here, self.config.approach_height), gripper)

    # ----- waypoint primitives ---------------------------------------------------------------
    def _move_to(self, pose: Pose, gripper: float, tolerance_scale: float = 1.0) -> Iterator[np.ndarray]:
        """Yield ``pose`` until the TCP reaches it within the tolerances (times ``tolerance_scale``)."""
        cfg = self.config
        yield from self._wait(
            lambda: (np.linalg.norm(self._obs.tcp_pose[0] - pose[0]) < cfg.position_tolerance * tolerance_scale
                     and _angle_between(self._obs.tcp_pose[1], pose[1]) < cfg.angle_tolerance * tolerance_scale),
            pose, gripper)

    def _guarded(self, goal: Callable[[], Pose], gripper: float, done: Callable[[], bool],
                 timeout: float) -> Iterator[np.ndarray]:
        """Move the target from the TCP toward ``goal()`` at the guarded speed until ``done()``.

        The force-regulated axis follows the target until it meets the surface, then regulates
        the sub-goal's force (the target lies past the surface); so the speed chosen here is the
        contact speed."""
        start, t0 = self._obs.tcp_pose[0].copy(), self._obs.time
        while self._obs.time < t0 + timeout and not done():
            p_goal, r_goal = goal()
            delta = p_goal - start
            distance = float(np.linalg.norm(delta))
            travelled = min(self.config.guarded_speed * (self._obs.time - t0), distance)
            yield pose_to_target((start + delta * (travelled / distance if distance > 0.0 else 0.0), r_goal), gripper)

    def _move_over(self, pose: Pose, gripper: float) -> Iterator[np.ndarray]:
        """Reach ``pose`` from above: level with the higher of the TCP and ``pose``, then straight down."""
        level = (np.array([pose[0][0], pose[0][1], max(pose[0][2], self._obs.tcp_pose[0][2])]), pose[1])
        yield from self._move_to(level, gripper)
        yield from self._move_to(pose, gripper)

    def _wait(self, done: Callable[[], bool], pose: Pose, gripper: float,
              timeout: float | None = None) -> Iterator[np.ndarray]:
        target = pose_to_target(pose, gripper)
        deadline = self._obs.time + (self.config.waypoint_timeout if timeout is None else timeout)
        while self._obs.time < deadline and not done():
            yield target

    def _hold_at(self, pose: Pose, gripper: float) -> Iterator[np.ndarray]:
        target = pose_to_target(pose, gripper)
        while True:
            yield target

    # ----- geometry ------------------------------------------------------------------------
    def _raised(self, pose: Pose, height: float) -> Pose:
        return pose[0] + np.array([0.0, 0.0, height]), pose[1]

    def _grasp_pose(self) -> Pose:
        """TCP pose for grasping the part where it lies: of the two symmetric grasps, the one whose
        wrist orientation at the installed pose is nearer the nominal one (keeps joint 7 in range)."""
        p_part, r_part = self._obs.part_pose
        p_grasp, r_grasp = self.fixture.grasp_pose_on_part
        candidates = (r_part @ r_grasp, r_part @ r_grasp @ _HALF_TURN)
        rotation = min(candidates, key=lambda r_tcp: _angle_between(
            self._goal_rotation(r_tcp.T @ r_part) @ (r_tcp.T @ r_part).T, self._nominal_tcp))
        return p_part + r_part @ p_grasp, rotation

    def _relative_part_pose(self) -> Pose:
        """The part's pose in the TCP frame, as it is held now."""
        p_part, r_part = self._obs.part_pose
        p_tcp, r_tcp = self._obs.tcp_pose
        return r_tcp.T @ (p_part - p_tcp), r_tcp.T @ r_part

    def _tcp_for_part(self, part_pose: Pose) -> Pose:
        """The TCP pose that puts the held part at ``part_pose``."""
        if self._part_in_tcp is None:
            return self._obs.tcp_pose
        p_rel, r_rel = self._part_in_tcp
        rotation = part_pose[1] @ r_rel.T
        return part_pose[0] - rotation @ p_rel, rotation

    def _goal_rotation(self, part_in_tcp: np.ndarray | None = None) -> np.ndarray:
        """The installed part orientation: of its two half-turn twins, the one that leaves the wrist
        nearer its nominal orientation, for the part held at ``part_in_tcp`` (default: as held now)."""
        r_rel = part_in_tcp if part_in_tcp is not None else (
            self._part_in_tcp[1] if self._part_in_tcp is not None else np.eye(3))
        r_goal = self._obs.part_goal_pose[1]
        return min((r_goal, r_goal @ _HALF_TURN), key=lambda r: _angle_between(r @ r_rel.T, self._nominal_tcp))

    def _yaw_preserved(self, r_goal: np.ndarray) -> np.ndarray:
        """``r_goal`` turned about its z to the part's current yaw about that axis."""
        r_part = self._obs.part_pose[1]
        x = r_goal.T @ r_part[:, 0]
        return r_goal @ pin.exp3(np.array([0.0, 0.0, math.atan2(x[1], x[0])]))
