"""The force-aware scripted expert: stands in for force-feedback teleoperation on every task.

It plans what a policy emits: a chunk of 7-D absolute targets ``[x y z rx ry rz gripper]`` (TCP
position m and rotation vector rad in the base frame, gripper opening fraction), one row per
``row_period`` s, from the privileged state of the fixture. It never sets the controller mode: the
force-regulated axes, the setpoints and F_max come from the sub-goal in force, as they do in the
runtime. On a force-regulated axis a target only says which way to go: a target beyond the surface
(``press_overshoot``) lets the force law drive the contact, a target behind the tool retracts it.

The expert is a state-feedback planner: :meth:`ScriptedExpert.plan` is a function of the observation
alone (no timer, no memory of an earlier decision), so its plan for any state, its own or a
student's, is that state's label. Per sub-goal verb it finds, from the geometry (part held or not,
TCP over the grasp or not, part over the slot or not, latches clicked), the waypoints that remain,
then time-parameterises the path through them from the measured TCP pose so that no two consecutive
rows differ by more than the safety operator passes in one row period. Rows stay put only where the
task waits on something: the gripper closing or opening, a latch being pressed.

The expert sees the cell through an ``ExpertObservation`` (what a teleoperator sees), so it runs the
same in the plain-Python loop and behind a ROS policy node.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable

import mujoco
import numpy as np
import pinocchio as pin

from facet0_sim.cell import CellConfig
from facet0_sim.fixtures.assembly import AssemblyFixture
from facet0_sim.robot import ArmKinematics

Pose = tuple[np.ndarray, np.ndarray]  # (p (3,) m, R (3, 3)) in the base frame
_HALF_TURN = pin.exp3(np.array([0.0, 0.0, math.pi]))
OPEN, CLOSED = 1.0, 0.0
PLAN_HORIZON = 50  # rows, the contract's chunk horizon
ROW_PERIOD_S = 1.0 / 15.0  # s between rows, the contract's
SEAT_SPEED_FRACTION = 0.25  # of the guarded speed, the slowest a part nears its seat
ALIGN_FUNNEL_M_PER_RAD = 0.05  # an angular error counts as this much lateral error per radian in the align's funnel
GRASP_TIE = 0.3  # rad: two grasps whose wrist turns differ by less are a tie, broken by the TCP's orientation
PICK_FUNNEL_TOP = 0.005  # m below the pre-grasp pose: the pick's funnel starts there (see _in_pick_funnel)
PICK_FUNNEL_ANGLE_SCALE = 3.0  # of the angle tolerance: the wrist may still be turning on the way down to a grasp
BRAKE_SUBSTEPS = 4  # Euler steps per row of the braking pace (it reaches the end in finite time)


@dataclass(frozen=True)
class ExpertConfig:
    """Waypoint geometry, tolerances and speed limits of the scripted expert.

    Args:
        approach_height: m, the pre-grasp pose is this far above the grasp pose.
        pick_capture: m; a TCP below the pre-grasp height and off the grasp's axis by less than a funnel that narrows
            from this at the pre-grasp height ...
        pick_capture_grasp: m, ... to this at the grasp heads straight for the grasp; from outside it, the pick
            goes back to the pre-grasp pose first (the open fingers clear the grip tab by far more). With a funnel 3 mm
            wide at the grasp, a student that stopped 3 mm above it and 7.5 mm off its axis was labelled with a climb.
        lift_height: m, a picked part is lifted this far above where it is grasped.
        transport_clearance: m, the part's bottom edge is this far above the slot entrance while held.
        hold_offset: m, the hold ends over where the slot would be on the nominal chassis, up to this far off
            the slot's axis (laterally, per axis) ...
        hold_yaw_offset: rad, ... and turned as that slot is, by up to this much about the vertical: where a
            student that went to the average slot would end, so that every align corrects from there by the
            trial's chassis offset (drawn anew each trial; a function of the slot's pose, so of the state).
        align_clearance: m, the part's bottom edge stops this far above the entrance to align.
        align_descend_error: m, the align lowers the part to align_clearance once it is this close to the
            slot's axis ...
        align_descend_angle: rad, ... and this close to its orientation; further off, it holds it higher ...
        align_funnel_slope: ... by this many m per m of error beyond them (per 0.05 m per rad of angle) ...
        align_hover: m, ... up to this above align_clearance ...
        align_capture: m, ... from up to this far off the axis; from further, it carries the part over the slot
            at the transport height first.
        place_lateral_error: m, the place lines the part up on the slot's axis to within this before it enters.
        press_overshoot: m, a target on a force-regulated axis lies this far beyond the surface.
        press_capture: m, a press goes on while the tool is this close to the press axis (pressing deflects it).
        press_lead: m, a guarded move toward a target past a surface leads the measured pose by this (see Waypoint).
        retract_speed: m/s, the tool backs off a pressed point at this speed.
        release_clearance: m, after releasing a part the tool backs off this far along its axis, so
            the fingers clear the part's grip tab before they close again.
        release_opening: the opening fraction the gripper opens to to release a part: just past its grip tab.
        closed_opening: below this opening fraction the fingers are closed on nothing (a grip has the tab between).
        transit_clearance: m, the tool travels between press points this far above them, clear of
            grip tabs and of a lever still standing open.
        position_tolerance: m, a waypoint is reached within this distance ...
        angle_tolerance: rad, ... and this rotation.
        guarded_speed: m/s, the speed of the last ``contact_margin`` before an expected contact.
        contact_margin: m, moves that end in contact slow to the guarded speed this far before it ...
        lever_contact_margin: m, ... and this far before the point where a lever begins to resist.
        max_row_translation: m, the most two consecutive rows (and the TCP and row 0) differ in position: within
            the safety operator's per-step limit scaled to one row period (10 mm per 1/20 s step: 13.3 mm), and
            within one step's limit, since two steps can fall in one row period ...
        max_row_rotation: rad, ... and in rotation.
        brake_time: s; a plan slows down over the last ``brake_time`` its path takes at those speeds, its pace
            the square root of the time left over ``brake_time`` (a constant deceleration), so it arrives at
            rest: its rows are then a continuous function of the distance to go, where at a constant speed
            the row-0 step jumps from 8 mm to 0 within a millimetre of the goal (a student overshot the
            grasp by 37 mm). 0 (the default): no braking; 0.3 stalled a realtime smoke trial in its pick once under
            a full test run's load (not traced), so it is not yet the default.
        row_period: s between rows (the contract's 1/15 s).
        horizon: rows per plan (the contract's 50).
    """

    approach_height: float = 0.05
    pick_capture: float = 0.012
    pick_capture_grasp: float = 0.012
    lift_height: float = 0.04
    transport_clearance: float = 0.04
    hold_offset: float = 0.004
    hold_yaw_offset: float = 0.05
    align_clearance: float = 0.0008
    align_hover: float = 0.006
    align_funnel_slope: float = 10.0
    align_capture: float = 0.012
    align_descend_error: float = 0.0005
    align_descend_angle: float = 0.02
    place_lateral_error: float = 0.00008
    press_overshoot: float = 0.01
    press_capture: float = 0.01
    press_lead: float = 0.002
    retract_speed: float = 0.05
    release_clearance: float = 0.035
    release_opening: float = 0.25
    closed_opening: float = 0.025
    transit_clearance: float = 0.06
    position_tolerance: float = 0.0015
    angle_tolerance: float = 0.03
    guarded_speed: float = 0.008
    contact_margin: float = 0.012
    lever_contact_margin: float = 0.035
    max_row_translation: float = 0.008
    max_row_rotation: float = 0.06
    brake_time: float = 0.0
    row_period: float = ROW_PERIOD_S
    horizon: int = PLAN_HORIZON

    def __post_init__(self) -> None:
        for name, low, high in (("approach_height", 0.005, 0.2), ("pick_capture", 0.0, 0.05),
                                ("pick_capture_grasp", 0.0, 0.05),
                                ("lift_height", 0.005, 0.2),
                                ("transport_clearance", 0.005, 0.1), ("hold_offset", 0.0, 0.02),
                                ("hold_yaw_offset", 0.0, 0.3), ("align_clearance", 0.0, 0.005),
                                ("align_hover", 0.001, 0.05), ("align_capture", 0.001, 0.1),
                                ("align_funnel_slope", 0.0, 100.0),
                                ("align_descend_error", 1e-5, 0.005), ("align_descend_angle", 1e-4, 0.1),
                                ("place_lateral_error", 1e-5, 0.005), ("press_overshoot", 0.001, 0.05),
                                ("press_capture", 0.001, 0.05), ("press_lead", 0.0, 0.02),
                                ("retract_speed", 1e-3, 1.0),
                                ("release_clearance", 0.005, 0.2), ("release_opening", 0.05, 1.0),
                                ("closed_opening", 0.0, 0.2), ("transit_clearance", 0.005, 0.2),
                                ("position_tolerance", 1e-4, 0.02), ("angle_tolerance", 1e-3, 0.3),
                                ("guarded_speed", 1e-4, 0.1), ("contact_margin", 0.0, 0.05),
                                ("lever_contact_margin", 0.0, 0.1),
                                ("max_row_translation", 1e-4, 0.1), ("max_row_rotation", 1e-3, 0.5),
                                ("brake_time", 0.0, 5.0), ("row_period", 1e-3, 1.0), ("horizon", 1, 1000)):
            value = getattr(self, name)
            if not (math.isfinite(value) and low <= value <= high):
                raise ValueError(f"ExpertConfig.{name} = {value} out of range [{low}, {high}]")
        if self.guarded_speed * self.row_period > self.max_row_translation:
            raise ValueError(f"ExpertConfig.guarded_speed = {self.guarded_speed} m/s moves more than "
                             f"max_row_translation = {self.max_row_translation} m per row")


@dataclass(frozen=True)
class Waypoint:
    """A pose the plan passes through, the gripper opening on the way to it, and how it is reached.

    Args:
        pose: the TCP pose.
        gripper: opening fraction commanded on the segment that ends here.
        speed: m/s cap on that segment (None: the row limits alone).
        lead: m; when the plan starts on this segment, its rows run this far ahead along it: a force axis engages
            only once position tracking presses with the contact threshold, and rows from the measured pose at
            the guarded speed alone would stall on a surface that gives (a lever).
        final: the plan stays here (the task waits on the gripper, a latch or the next sub-goal).
    """

    pose: Pose
    gripper: float
    speed: float | None = None
    lead: float = 0.0
    final: bool = False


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
    """Scripted demonstrations for one task, through the same chunk interface as a policy.

    Args:
        fixture: the task's fixture, bound to the cell's model or not (only its static geometry is read).
        config: waypoint geometry, tolerances and speed limits.
    """

    def __init__(self, fixture: AssemblyFixture, config: ExpertConfig | None = None) -> None:
        self.fixture = fixture
        self.config = config or ExpertConfig()
        # The wrist orientation every trial starts in (the cell resets the arm to its home posture), from the
        # model rather than an observation: every plan chooses the same grasp and goal twins, whichever state
        # it is asked from (with the wrist at the align's start as its reference it stalled in the align).
        self._nominal_tcp = ArmKinematics.from_mjcf().tcp_pose()[1]
        # the slot on the chassis at its nominal pose (x y m, yaw rad in the base frame): where the hold goes
        slot = fixture.layout.slot
        self._nominal_slot = np.r_[np.asarray(CellConfig().chassis_position[:2]) + slot.position, slot.yaw]

    def plan(self, observation: ExpertObservation) -> np.ndarray:
        """(horizon, 7) targets [x y z rx ry rz gripper]: row k is due k row periods after the observation and
        lies k + 1 rows of motion along the path from the measured TCP pose.

        A function of ``observation`` alone: the same observation gives the same plan whatever came before.
        """
        waypoints = self.waypoints(observation)
        return self._time_parameterise(observation.tcp_pose, waypoints)

    def waypoints(self, observation: ExpertObservation) -> list[Waypoint]:
        """The waypoints that remain of the sub-goal in force, seen from ``observation``."""
        goals = self.fixture.spec.subgoals
        index = observation.subgoal_index
        if index >= len(goals):
            return self._retreat(observation)
        verb = goals[index].verb
        rotate_follows = any(g.verb == "rotate" for g in goals[index + 1:])
        plans: dict[str, Callable[[ExpertObservation], list[Waypoint]]] = {
            "pick": self._pick,
            "hold": lambda obs: self._transport(obs, keep_yaw=rotate_follows, hold_yaw=not rotate_follows),
            "rotate": lambda obs: self._transport(obs, keep_yaw=False, hold_yaw=False),
            "align": self._align,
            "place": self._place,
            "push": lambda obs: self._press(obs, index),
            "press": lambda obs: self._press(obs, index),
        }
        return plans[verb](observation)

    # ----- waypoints per verb --------------------------------------------------------------
    def _pick(self, obs: ExpertObservation) -> list[Waypoint]:
        cfg = self.config
        if obs.part_held:  # lift straight up from where it is held
            return [Waypoint(_raised(obs.tcp_pose, cfg.lift_height), CLOSED, final=True)]
        grasp = self._grasp_pose(obs)
        closing = obs.gripper_opening < OPEN - 0.05
        if self._reached(obs.tcp_pose, grasp, 2.0 if closing else 1.0):  # closing: a part nudged by the fingers
            return [Waypoint(grasp, CLOSED, final=True)]
        approach = _raised(grasp, cfg.approach_height)
        start = obs.tcp_pose if self._in_pick_funnel(obs.tcp_pose, grasp) else approach
        *descend, at_grasp = self._guarded(start, grasp[0], grasp, OPEN)
        close = [*descend, replace(at_grasp, final=False), Waypoint(grasp, CLOSED, final=True)]
        return close if start is obs.tcp_pose else [Waypoint(approach, OPEN)] + close

    def _transport(self, obs: ExpertObservation, keep_yaw: bool, hold_yaw: bool) -> list[Waypoint]:
        """Carry the part to above the slot entrance, off its axis by the trial's hold offset (turned by it too
        when ``hold_yaw``); keep the part's feeder yaw if a rotate sub-goal follows."""
        p_slot, r_slot = obs.slot_frame
        offset, yaw = self._hold_offset(obs)
        above = p_slot + r_slot @ np.array([offset[0], offset[1], -self.config.transport_clearance])
        rotation = self._goal_rotation(obs)
        if keep_yaw:
            rotation = self._yaw_preserved(obs, rotation)
        elif hold_yaw:  # a rotate sub-goal is judged on the yaw itself
            rotation = pin.exp3(np.array([0.0, 0.0, yaw])) @ rotation
        target = self._tcp_for_part(obs, (above, rotation))
        return [*self._carry(obs.tcp_pose, target), Waypoint(target, CLOSED, final=True)]

    def _align(self, obs: ExpertObservation) -> list[Waypoint]:
        """Square up over the slot while lowering the part toward just above the entrance, no lower than a funnel
        of its lateral and angular error allows, re-aimed at every plan from the part's measured pose."""
        cfg = self.config
        p_slot, r_slot = obs.slot_frame
        rotation = self._goal_rotation(obs)
        part_in_slot = r_slot.T @ (obs.part_pose[0] - p_slot)
        lateral = math.hypot(part_in_slot[0], part_in_slot[1])
        if lateral > cfg.align_capture:  # not over the slot (a hold that ended elsewhere): carry it there first
            over = self._tcp_for_part(obs, (p_slot - r_slot[:, 2] * cfg.transport_clearance, rotation))
            return [*self._carry(obs.tcp_pose, over), Waypoint(over, CLOSED, final=True)]
        angle = _angle_between(obs.part_pose[1], rotation)
        # the height the part may go down to: just above the entrance once on the axis, higher the further off it
        # (continuous in the error: a threshold would switch between lowering and hovering plan after plan)
        funnel = (cfg.align_funnel_slope * max(0.0, lateral - cfg.align_descend_error)
                  + cfg.align_funnel_slope * ALIGN_FUNNEL_M_PER_RAD * max(0.0, angle - cfg.align_descend_angle))
        height = cfg.align_clearance + min(cfg.align_hover, funnel)
        above = self._tcp_for_part(obs, (p_slot - r_slot[:, 2] * cfg.align_clearance, rotation))
        target = self._tcp_for_part(obs, (p_slot - r_slot[:, 2] * height, rotation))
        return self._guarded(obs.tcp_pose, above[0], target, CLOSED)

    def _place(self, obs: ExpertObservation) -> list[Waypoint]:
        """Line the part up on the slot's axis, then insert toward a point past the seat, at the guarded speed
        slowing with the distance to the next contact (the chamfer's foot, then the seat); the force law takes over
        on contact."""
        cfg = self.config
        p_goal = obs.part_goal_pose[0]
        p_slot, r_slot = obs.slot_frame
        rotation = self._goal_rotation(obs)
        part_in_slot = r_slot.T @ (obs.part_pose[0] - p_slot)
        if part_in_slot[2] < 0.0 and math.hypot(part_in_slot[0], part_in_slot[1]) > cfg.place_lateral_error:
            height = min(part_in_slot[2], -cfg.align_clearance)
            level = self._tcp_for_part(obs, (p_slot + r_slot[:, 2] * height, rotation))
            return [Waypoint(level, CLOSED, speed=cfg.guarded_speed, final=True)]  # onto the axis before it enters
        beyond = self._tcp_for_part(obs, (p_goal + r_slot[:, 2] * cfg.press_overshoot, rotation))
        # m to the next contact the part may meet: the foot of the chamfer, where the walls begin (a part within the
        # chamfer's width but off by more than the clearance touches there), then the seat
        to_walls = self.fixture.layout.slot.chamfer - float(part_in_slot[2])
        to_contact = to_walls if to_walls > 0.0 else float(r_slot[:, 2] @ (p_goal - obs.part_pose[0]))
        speed = cfg.guarded_speed * float(np.clip(to_contact / cfg.contact_margin, SEAT_SPEED_FRACTION, 1.0))
        return [Waypoint(beyond, CLOSED, speed=speed, final=True)]

    def _press(self, obs: ExpertObservation, index: int) -> list[Waypoint]:
        """Release what is held, back off and close, then press the next latch of this sub-goal's group until it
        clicks, through a transit pose above it."""
        cfg = self.config
        here = obs.tcp_pose
        release = cfg.release_opening  # just past the part, not fully: wide-open fingers would strike a socket's walls
        on_part = self._on_part(obs)  # m the tool has backed off the grip tab, None when clear of it
        # fingers closed on the tab (closed fully, they press on nothing and may touch it): open to the release first;
        # fingers open as far (a student's may be opened further) back off, even while they and the hand still touch
        # the part (it then reads as held: at the release opening, that stopped a student's push for good)
        opening = cfg.closed_opening < obs.gripper_opening < release - 0.05
        if on_part is not None and on_part < 0.003 and opening:
            return [Waypoint(here, release, final=True)]  # open on the tab before backing off, or the part is dragged
        if on_part is not None and obs.gripper_opening >= release - 0.05:
            backed_off = (self._grasp_pose(obs)[0] - here[1][:, 2] * cfg.release_clearance, here[1])
            return [Waypoint(backed_off, release), Waypoint(backed_off, CLOSED, final=True)]
        pending = [i for i in self.fixture.latch_group(index) if not obs.latches_clicked[i]]
        if not pending:
            return [Waypoint(here, CLOSED, final=True)]
        point = obs.press_points[pending[0]]
        axis = point[1][:, 2]
        rotation = _closest_symmetric(point[1], here[1])
        transit = (point[0] - axis * cfg.transit_clearance, rotation)  # clear of grip tabs and open levers
        beyond = (point[0] + axis * cfg.press_overshoot, rotation)
        # a lever stands open above the point where it begins to resist (up to about 25 mm): guarded from further up
        margin = cfg.lever_contact_margin if pending[0] >= len(self.fixture.layout.plungers) else cfg.contact_margin
        if self._over(here, (point[0], rotation), cfg.transit_clearance, off_axis=cfg.press_capture, scale=3.0):
            return self._guarded(here, point[0], beyond, CLOSED, margin)  # (pressing deflects the tool)
        return (self._retract(obs) + self._move_over(here, transit)
                + self._guarded(transit, point[0], beyond, CLOSED, margin))

    def _retreat(self, obs: ExpertObservation) -> list[Waypoint]:
        """After the last sub-goal: up and clear of the slot, to the transit height above it."""
        gripper = CLOSED if obs.part_held else OPEN
        p_slot = obs.slot_frame[0]
        top = p_slot[2] + self.config.transit_clearance + self.config.approach_height
        up = (np.array([obs.tcp_pose[0][0], obs.tcp_pose[0][1], max(top, obs.tcp_pose[0][2])]), obs.tcp_pose[1])
        return [Waypoint(up, gripper, final=True)]

    # ----- sub-paths -----------------------------------------------------------------------
    def _retract(self, obs: ExpertObservation) -> list[Waypoint]:
        """Back along a press axis to its transit height when the tool is down on that press point."""
        cfg = self.config
        p_tcp = obs.tcp_pose[0]
        for point, rotation in obs.press_points:
            axis = rotation[:, 2]
            along, off_axis = _along_and_off(p_tcp, point, axis)
            if -cfg.transit_clearance + cfg.position_tolerance < along and off_axis < 0.015:
                # slow at first: the press it ends pushed the other way, and the target must not jump back
                return [Waypoint((point - axis * cfg.transit_clearance, obs.tcp_pose[1]), CLOSED,
                                 speed=cfg.retract_speed)]
        return []

    def _carry(self, here: Pose, pose: Pose) -> list[Waypoint]:
        """Waypoints before ``pose`` for a carry: up to the higher of the TCP's and ``pose``'s heights, then across at
        that height turning to ``pose``'s orientation (a turn on the spot would read as a steady hold)."""
        top = max(here[0][2], pose[0][2])
        up = (np.array([here[0][0], here[0][1], top]), here[1])
        across = (np.array([pose[0][0], pose[0][1], top]), pose[1])
        return [Waypoint(up, CLOSED), Waypoint(across, CLOSED)]

    def _move_over(self, here: Pose, pose: Pose) -> list[Waypoint]:
        """Reach ``pose`` from above: level with the higher of the TCP and ``pose``, then straight down."""
        level = (np.array([pose[0][0], pose[0][1], max(pose[0][2], here[0][2])]), pose[1])
        return [Waypoint(level, CLOSED), Waypoint(pose, CLOSED)]

    def _on_part(self, obs: ExpertObservation) -> float | None:
        """m the tool has backed off along its axis from the part's grasp pose, while it is still on the grip tab
        (less than ``release_clearance`` back and on its axis); None when it is clear."""
        grasp = self._grasp_pose(obs)
        along, off_axis = _along_and_off(obs.tcp_pose[0], grasp[0], grasp[1][:, 2])
        if along < -self.config.release_clearance + self.config.position_tolerance or off_axis > 0.01:
            return None
        return max(0.0, -along)

    # ----- time parameterisation -----------------------------------------------------------
    def _time_parameterise(self, start: Pose, waypoints: list[Waypoint]) -> np.ndarray:
        """Rows along the path from ``start`` through ``waypoints`` (to the first final one) at the row limits and
        each segment's speed, braking over the last ``brake_time`` (see ExpertConfig)."""
        cfg = self.config
        path = self._segments(start, waypoints)
        total = sum(duration for _, _, duration in path)
        if path and path[0][1].lead > 0.0:  # the first segment's rows run ahead of the measured pose
            (p, _), wp, first = path[0]
            length = float(np.linalg.norm(wp.pose[0] - p))
            clock = min(first, first * wp.lead / length) if length > 0.0 else 0.0
        else:
            clock = 0.0  # s along the path at its nominal speeds
        rows = np.empty((cfg.horizon, 7))
        substep = cfg.row_period / BRAKE_SUBSTEPS
        for k in range(cfg.horizon):
            for _ in range(BRAKE_SUBSTEPS):
                left = total - clock
                pace = 1.0 if left >= cfg.brake_time else math.sqrt(max(left, 0.0) / cfg.brake_time)
                clock = min(total, clock + pace * substep)
            rows[k] = self._row_at(path, clock, start)
        return rows

    def _segments(self, start: Pose, waypoints: list[Waypoint]) -> list[tuple[Pose, Waypoint, float]]:
        """(the pose each segment starts from, its waypoint, its duration s) up to the first final waypoint."""
        segments, here = [], (start[0].astype(float), start[1].astype(float))
        for wp in waypoints:
            segments.append((here, wp, self._segment_time(here[0], here[1], wp)))
            here = (wp.pose[0].astype(float), wp.pose[1].astype(float))
            if wp.final:
                break
        return segments

    def _row_at(self, path: list[tuple[Pose, Waypoint, float]], clock: float, start: Pose) -> np.ndarray:
        """The target row ``clock`` s along ``path``: on the segment then in progress, with its gripper (the last
        waypoint's once the path is done)."""
        if not path:
            return pose_to_target(start, OPEN)
        for (p, r), wp, duration in path:
            if clock < duration:
                s = clock / duration
                return pose_to_target((p + (wp.pose[0] - p) * s, r @ pin.exp3(pin.log3(r.T @ wp.pose[1]) * s)),
                                      wp.gripper)
            clock -= duration
        wp = path[-1][1]
        return pose_to_target((wp.pose[0].astype(float), wp.pose[1].astype(float)), wp.gripper)

    def _segment_time(self, p: np.ndarray, r: np.ndarray, wp: Waypoint) -> float:
        """s to go from (p, r) to ``wp`` within the row limits and its speed."""
        cfg = self.config
        speed = cfg.max_row_translation / cfg.row_period
        if wp.speed is not None:
            speed = min(speed, wp.speed)
        distance = float(np.linalg.norm(wp.pose[0] - p))
        angle = _angle_between(r, wp.pose[1])
        return max(distance / speed, angle * cfg.row_period / cfg.max_row_rotation)

    def _guarded(self, start: Pose, contact: np.ndarray, goal: Pose, gripper: float,
                 margin: float | None = None) -> list[Waypoint]:
        """A move from ``start`` to ``goal`` that meets a surface near ``contact`` on the way (or stops at it): at the
        row limits until ``margin`` (default ``contact_margin``) before it, then at the guarded speed."""
        cfg = self.config
        margin = cfg.contact_margin if margin is None else margin
        heading = goal[0] - start[0]
        length = float(np.linalg.norm(heading))
        slow_from = float(heading @ (contact - start[0])) / length - margin if length > 0.0 else 0.0
        lead = cfg.press_lead if length > 0.0 and float(heading @ (goal[0] - contact)) > 0.0 else 0.0  # goal past it
        if slow_from <= 0.0:
            return [Waypoint(goal, gripper, speed=cfg.guarded_speed, lead=lead, final=True)]
        fast_end = (start[0] + heading * (slow_from / length), goal[1])
        return [Waypoint(fast_end, gripper), Waypoint(goal, gripper, speed=cfg.guarded_speed, lead=lead, final=True)]

    # ----- geometry ------------------------------------------------------------------------
    def _reached(self, here: Pose, pose: Pose, scale: float = 1.0) -> bool:
        cfg = self.config
        return (float(np.linalg.norm(here[0] - pose[0])) < cfg.position_tolerance * scale
                and _angle_between(here[1], pose[1]) < cfg.angle_tolerance * scale)

    def _over(self, here: Pose, pose: Pose, height: float, off_axis: float | None = None, scale: float = 1.0) -> bool:
        """The TCP is on ``pose``'s approach axis (its z), at most ``height`` before it (and ``off_axis`` m off it),
        oriented as it (within the tolerances times ``scale``)."""
        cfg = self.config
        along, distance_off = _along_and_off(here[0], pose[0], pose[1][:, 2])
        tolerance = cfg.position_tolerance * scale
        return (-height - tolerance <= along <= tolerance and distance_off < (off_axis or tolerance)
                and _angle_between(here[1], pose[1]) < cfg.angle_tolerance * scale)

    def _in_pick_funnel(self, here: Pose, grasp: Pose) -> bool:
        """The TCP is on its way down to ``grasp``: at most the approach height before it, off its axis by less than
        the funnel allows at that height (``pick_capture`` at the pre-grasp height, ``pick_capture_grasp`` at the
        grasp), oriented within PICK_FUNNEL_ANGLE_SCALE times the angle tolerance. With the axis alone (1.5 mm),
        a student 2-3 mm off it on its way down was labelled with a climb back to the pre-grasp pose, 50 mm up: a
        DAgger round taught it to hover 15-40 mm above the part. The funnel's top lies PICK_FUNNEL_TOP below the
        pre-grasp pose, so the expert's own approach still ends there (cutting across from its side changed the
        grasp, and a RAM press later crossed its F_max); on the axis, as before, from the pre-grasp height down."""
        cfg = self.config
        if self._over(here, grasp, cfg.approach_height):
            return True
        along, off_axis = _along_and_off(here[0], grasp[0], grasp[1][:, 2])
        if not -cfg.approach_height + PICK_FUNNEL_TOP <= along <= cfg.position_tolerance:
            return False
        height = min(1.0, max(0.0, -along) / cfg.approach_height)
        allowed = cfg.pick_capture_grasp + max(0.0, cfg.pick_capture - cfg.pick_capture_grasp) * height
        return (off_axis < allowed
                and _angle_between(here[1], grasp[1]) < cfg.angle_tolerance * PICK_FUNNEL_ANGLE_SCALE)

    def _hold_offset(self, obs: ExpertObservation) -> tuple[np.ndarray, float]:
        """The trial's hold offset (m in the slot's x y, rad about the base's vertical): from the slot to where it
        would be on the nominal chassis, clipped to the configured ranges."""
        cfg = self.config
        p_slot, r_slot = obs.slot_frame
        lateral = (r_slot.T @ np.r_[self._nominal_slot[:2] - p_slot[:2], 0.0])[:2]
        yaw = math.remainder(self._nominal_slot[2] - math.atan2(r_slot[1, 0], r_slot[0, 0]), 2.0 * math.pi)
        return (np.clip(lateral, -cfg.hold_offset, cfg.hold_offset),
                float(np.clip(yaw, -cfg.hold_yaw_offset, cfg.hold_yaw_offset)))

    def _grasp_pose(self, obs: ExpertObservation) -> Pose:
        """TCP pose for grasping the part where it lies: of the two symmetric grasps, the one whose wrist stays
        nearer its nominal orientation both here and at the installed pose (keeps joint 7 in range at both);
        where the two are within ``GRASP_TIE`` of each other, the one nearer the TCP's orientation now.

        A part lying a quarter turn from the nominal wrist (the CPU's and the GPU's feeders) has its two grasps
        equally far from it: chosen by the wrist alone, the grasp flipped with the part's yaw drawn a little
        either side, half a turn apart, and a student that began turning one way was sent the other way."""
        p_part, r_part = obs.part_pose
        p_grasp, r_grasp = self.fixture.grasp_pose_on_part
        candidates = (r_part @ r_grasp, r_part @ r_grasp @ _HALF_TURN)

        def wrist_turn(r_tcp: np.ndarray) -> float:
            part_in_tcp = r_tcp.T @ r_part
            installed = self._goal_rotation(obs, part_in_tcp) @ part_in_tcp.T
            return max(_angle_between(r_tcp, self._nominal_tcp), _angle_between(installed, self._nominal_tcp))

        turns = [wrist_turn(r) for r in candidates]
        if abs(turns[0] - turns[1]) < GRASP_TIE:
            return p_part + r_part @ p_grasp, min(candidates, key=lambda r: _angle_between(r, obs.tcp_pose[1]))
        return p_part + r_part @ p_grasp, candidates[int(turns[1] < turns[0])]

    def _part_in_tcp(self, obs: ExpertObservation) -> Pose | None:
        """The part's pose in the TCP frame, as it is held now (None when it is not held)."""
        if not obs.part_held:
            return None
        p_part, r_part = obs.part_pose
        p_tcp, r_tcp = obs.tcp_pose
        return r_tcp.T @ (p_part - p_tcp), r_tcp.T @ r_part

    def _tcp_for_part(self, obs: ExpertObservation, part_pose: Pose) -> Pose:
        """The TCP pose that puts the held part at ``part_pose`` (the TCP where it is when nothing is held)."""
        held = self._part_in_tcp(obs)
        if held is None:
            return obs.tcp_pose
        p_rel, r_rel = held
        rotation = part_pose[1] @ r_rel.T
        return part_pose[0] - rotation @ p_rel, rotation

    def _goal_rotation(self, obs: ExpertObservation, part_in_tcp: np.ndarray | None = None) -> np.ndarray:
        """The installed part orientation: of its two half-turn twins, the one that leaves the wrist
        nearer its nominal orientation, for the part held at ``part_in_tcp`` (default: as held now)."""
        if part_in_tcp is None:
            held = self._part_in_tcp(obs)
            part_in_tcp = held[1] if held is not None else np.eye(3)
        r_goal = obs.part_goal_pose[1]
        return min((r_goal, r_goal @ _HALF_TURN), key=lambda r: _angle_between(r @ part_in_tcp.T, self._nominal_tcp))

    def _yaw_preserved(self, obs: ExpertObservation, r_goal: np.ndarray) -> np.ndarray:
        """``r_goal`` turned about its z to the part's current yaw about that axis."""
        x = r_goal.T @ obs.part_pose[1][:, 0]
        return r_goal @ pin.exp3(np.array([0.0, 0.0, math.atan2(x[1], x[0])]))


def _along_and_off(p: np.ndarray, origin: np.ndarray, axis: np.ndarray) -> tuple[float, float]:
    """m of ``p - origin`` along the unit ``axis`` (< 0 before ``origin``, the approach side) and m off that axis."""
    along = float(axis @ (p - origin))
    return along, float(np.linalg.norm((p - origin) - axis * along))


def _raised(pose: Pose, height: float) -> Pose:
    return pose[0] + np.array([0.0, 0.0, height]), pose[1]
