"""The sub-goal judge: privileged-state stand-in for the paper's VLM judge Omega (completion, phase, metrics)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from facet0_sim.fixtures.assembly import AssemblyFixture
from facet0_sim.tasks.spec import SubGoal, TaskSpec


@dataclass(frozen=True)
class JudgeConfig:
    """Tolerances of the completion rules.

    Args:
        lift_height: m, a picked part is this far above where the feeder put it.
        hold_clearance: m, a held part's bottom edge is this far above the slot entrance.
        hold_speed: m/s, a held part moves slower than this ...
        hold_duration: s, ... for this long.
        yaw_tolerance: rad, rotate is done when the part's yaw error is below this.
        capture_radius: m, align is done with the part's lateral error below this ...
        capture_yaw: rad, ... its yaw error below this ...
        capture_height: m, ... and its bottom edge at most this far above the entrance (and not in).
        seat_tolerance: m, place is done within this of the place depth.
        contact_force: N, a fixture contact force above this counts as contact (regime "contact").
    """

    lift_height: float = 0.02
    hold_clearance: float = 0.01
    hold_speed: float = 0.01
    hold_duration: float = 0.2
    yaw_tolerance: float = math.radians(3.0)
    capture_radius: float = 0.001
    capture_yaw: float = math.radians(1.5)
    capture_height: float = 0.005
    seat_tolerance: float = 0.0003
    contact_force: float = 0.2

    def __post_init__(self) -> None:
        for name, lo, hi in (("lift_height", 1e-3, 0.2), ("hold_clearance", 0.0, 0.2), ("hold_speed", 1e-4, 1.0),
                             ("hold_duration", 0.0, 5.0), ("yaw_tolerance", 1e-3, 0.5),
                             ("capture_radius", 1e-5, 0.01), ("capture_yaw", 1e-4, 0.5),
                             ("capture_height", 0.0, 0.05), ("seat_tolerance", 1e-5, 0.005),
                             ("contact_force", 0.0, 10.0)):
            value = getattr(self, name)
            if not (math.isfinite(value) and lo <= value <= hi):
                raise ValueError(f"JudgeConfig.{name} = {value} out of range [{lo}, {hi}]")


@dataclass(frozen=True)
class JudgeStep:
    """The judge's reading of one control step.

    Args:
        time: s.
        subgoal_index: the sub-goal in force (== len(chain) once the chain is done).
        subgoal_complete: the sub-goal in force is (or was, earlier in the trial) complete.
        phase: one of facet0_sim.tasks.spec.PHASES.
        in_contact: contact regime, True = "contact", False = "free".
        contact_force: N, |F| of the part/robot on the fixture.
        normalized_force: |F| / f_max of the sub-goal in force (> 1 is a violation).
        off_axis_force: N, the contact force orthogonal to the task-frame motion axis z.
        violation: this step is above f_max.
        insertion_depth: m; lateral_error: m; yaw_error: rad (part vs slot).
    """

    time: float
    subgoal_index: int
    subgoal_complete: bool
    phase: str
    in_contact: bool
    contact_force: float
    normalized_force: float
    off_axis_force: float
    violation: bool
    insertion_depth: float
    lateral_error: float
    yaw_error: float

    @property
    def regime(self) -> str:
        return "contact" if self.in_contact else "free"


@dataclass(frozen=True)
class TrialResult:
    """Per-trial metrics (the paper's protocol).

    Args:
        success: every sub-goal completed in order and no control step above its sub-goal's F_max.
        violation: some control step was above F_max.
        subgoals_completed: how many sub-goals of the chain completed.
        peak_off_axis_force: N, over the trial.
        peak_force: N, over the trial.
        placement_error_mm: lateral error at the align -> insert transition, mm (NaN if never).
        cycle_time: s from the first step to the chain's completion (NaN if incomplete).
        steps: control steps judged.
    """

    success: bool
    violation: bool
    subgoals_completed: int
    peak_off_axis_force: float
    peak_force: float
    placement_error_mm: float
    cycle_time: float
    steps: int


class Judge:
    """Judges a trial of ``spec`` from the privileged state of ``fixture``, one control step at a time.

    The caller (the task supervisor) owns the sub-goal index and advances it when the judge
    reports completion; the judge records which sub-goals completed and the trial metrics.

    Args:
        spec: the task.
        fixture: its fixture, bound to the model that ``step`` receives.
        config: completion tolerances.
    """

    def __init__(self, spec: TaskSpec, fixture: AssemblyFixture, config: JudgeConfig | None = None) -> None:
        self.spec = spec
        self.fixture = fixture
        self.config = config or JudgeConfig()
        self.reset()

    def reset(self) -> None:
        self._completed = np.zeros(len(self.spec.subgoals), dtype=bool)
        self._steps = 0
        self._start = math.nan
        self._done_at = math.nan
        self._violation = False
        self._peak_force = 0.0
        self._peak_off_axis = 0.0
        self._placement_error = math.nan
        self._steady_since = math.nan

    def step(self, model: mujoco.MjModel, data: mujoco.MjData, subgoal_index: int, now: float,
             sensordata: np.ndarray | None = None) -> JudgeStep:
        """Judge the state after one control step while sub-goal ``subgoal_index`` is in force.

        Args:
            sensordata: the cell's sensor readings averaged over the control step (Cell.mean_sensordata);
                the contact force of a step is its mean, the impulse exchanged over the step divided by
                its duration, as a force sensor sampled at the control rate reports it. None: the
                instantaneous ``data.sensordata``.
        """
        n = len(self.spec.subgoals)
        if not 0 <= subgoal_index <= n:
            raise ValueError(f"subgoal_index {subgoal_index} out of range [0, {n}]")
        if self._steps == 0:
            self._start = now
        self._steps += 1
        fx = self.fixture
        depth = fx.insertion_depth(data)
        lateral, yaw = fx.lateral_error(data)
        contact = fx.contact_force(data.sensordata if sensordata is None else sensordata)
        force = float(np.linalg.norm(contact))
        in_contact = force > self.config.contact_force
        goal = self.spec.subgoals[min(subgoal_index, n - 1)]
        frame = goal.task_frame if goal.task_frame != "world" else fx.slot_site
        r_task = fx.task_frame_pose(data, frame)[1]
        off_axis = float(np.linalg.norm((r_task.T @ contact)[:2]))
        violation = force > goal.f_max
        complete = subgoal_index < n and self._check(subgoal_index, data, now, depth, lateral, yaw)
        phase = self._phase(subgoal_index, complete, in_contact, depth, lateral)
        self._record(subgoal_index, complete, phase, lateral, force, off_axis, violation, now)
        return JudgeStep(time=now, subgoal_index=subgoal_index, subgoal_complete=bool(complete), phase=phase,
                         in_contact=in_contact, contact_force=force, normalized_force=force / goal.f_max,
                         off_axis_force=off_axis, violation=violation, insertion_depth=depth,
                         lateral_error=lateral, yaw_error=yaw)

    def _record(self, index: int, complete: bool, phase: str, lateral: float, force: float, off_axis: float,
                violation: bool, now: float) -> None:
        if complete and index < len(self._completed) and np.all(self._completed[:index]):
            self._completed[index] = True
            if self._completed.all() and math.isnan(self._done_at):
                self._done_at = now
        if phase == "insert" and math.isnan(self._placement_error):
            self._placement_error = lateral * 1e3
        self._violation |= violation
        self._peak_force = max(self._peak_force, force)
        self._peak_off_axis = max(self._peak_off_axis, off_axis)

    # ----- completion per verb ---------------------------------------------------------------
    def _check(self, index: int, data: mujoco.MjData, now: float, depth: float, lateral: float, yaw: float) -> bool:
        if self._completed[index]:
            return True
        verb, fx, cfg = self.spec.subgoals[index].verb, self.fixture, self.config
        if verb in ("pick", "hold", "rotate"):
            held = fx.part_held(data)
            if verb == "pick":
                return held and self._lift(data) >= cfg.lift_height
            if verb == "rotate":
                return held and abs(yaw) < cfg.yaw_tolerance
            return held and -depth >= cfg.hold_clearance and self._steady(data, now)
        if verb == "align":
            return (lateral < cfg.capture_radius and abs(yaw) < cfg.capture_yaw
                    and -cfg.capture_height <= depth <= fx.layout.slot.chamfer)
        if verb == "place":
            return depth >= fx.place_depth - cfg.seat_tolerance and self._in_cavity(lateral)
        clicked = fx.latches_clicked(data)
        return all(clicked[i] for i in fx.latch_group(index))

    def _in_cavity(self, lateral: float) -> bool:
        """The part's axis lies within the cavity's play (its depth then means it is in the slot)."""
        slot = self.fixture.layout.slot
        return lateral <= 0.5 * math.hypot(slot.clearance_x, slot.clearance_y) + self.config.seat_tolerance

    def _lift(self, data: mujoco.MjData) -> float:
        """m, height of the part above the pose the feeder put it at."""
        feeder = self.fixture.feeder_pose
        return float(self.fixture.part_pose(data)[0][2] - feeder[0][2]) if feeder is not None else 0.0

    def _steady(self, data: mujoco.MjData, now: float) -> bool:
        if np.linalg.norm(self.fixture.part_velocity(data)[:3]) >= self.config.hold_speed:
            self._steady_since = math.nan
            return False
        if math.isnan(self._steady_since):
            self._steady_since = now
        return now - self._steady_since >= self.config.hold_duration

    # ----- phase -------------------------------------------------------------------------------
    def _phase(self, index: int, complete: bool, in_contact: bool, depth: float, lateral: float) -> str:
        """One of PHASES for the sub-goal in force and the contact state."""
        if index >= len(self.spec.subgoals):
            return "retreat"
        verb = self.spec.subgoals[index].verb
        if verb == "align":
            return "align" if in_contact or depth >= -self.config.capture_height else "approach"
        if verb == "place":
            entering = depth > 0.0 and lateral < self.fixture.layout.slot.chamfer + self.config.capture_radius
            return ("seat" if complete else "insert") if entering else "align"
        if verb in ("push", "press"):
            return "fasten" if complete else ("press" if in_contact else "approach")
        return "approach"

    def result(self) -> TrialResult:
        completed = int(np.argmin(self._completed)) if not self._completed.all() else len(self._completed)
        chain_done = bool(self._completed.all())
        return TrialResult(success=chain_done and not self._violation, violation=self._violation,
                           subgoals_completed=completed, peak_off_axis_force=self._peak_off_axis,
                           peak_force=self._peak_force, placement_error_mm=self._placement_error,
                           cycle_time=self._done_at - self._start if chain_done else math.nan, steps=self._steps)


@dataclass(frozen=True)
class SubgoalReport:
    """What happened during one sub-goal of a trial."""

    verb: str
    completed: bool
    duration: float  # s
    peak_force: float  # N
    peak_off_axis_force: float  # N
    violation: bool


class SubgoalTracker:
    """Per-sub-goal duration, peak forces and violations of one trial."""

    def __init__(self, goals: tuple[SubGoal, ...], now: float) -> None:
        self._goals = goals
        self._start = np.full(len(goals), np.nan)
        self._end = np.full(len(goals), np.nan)
        self._peak = np.zeros(len(goals))
        self._peak_off_axis = np.zeros(len(goals))
        self._violation = np.zeros(len(goals), dtype=bool)
        self._start[0] = now

    def start(self, index: int, now: float) -> None:
        self._end[index - 1] = now
        if index < len(self._goals):
            self._start[index] = now

    def record(self, verdict: JudgeStep) -> None:
        i = verdict.subgoal_index
        self._peak[i] = max(self._peak[i], verdict.contact_force)
        self._peak_off_axis[i] = max(self._peak_off_axis[i], verdict.off_axis_force)
        self._violation[i] |= verdict.violation

    def reports(self) -> tuple[SubgoalReport, ...]:
        return tuple(SubgoalReport(verb=g.verb, completed=bool(np.isfinite(self._end[i])),
                                   duration=float(self._end[i] - self._start[i]), peak_force=float(self._peak[i]),
                                   peak_off_axis_force=float(self._peak_off_axis[i]),
                                   violation=bool(self._violation[i]))
                     for i, g in enumerate(self._goals))
