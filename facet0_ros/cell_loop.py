"""The cell's control loop in plain Python: expert -> safety operator -> 200 Hz controller -> sim -> judge.

The same cores the ROS nodes wrap, wired in one process without ROS and configured from the same
params files (:class:`~facet0_ros.config.cell.CellParams`): the scripted expert (or any policy with
the same ``act``) decides at the refinement rate, the safety operator makes each target safe, a
jerk-limited interpolator carries it to the 200 Hz hybrid controller, whose force loop closes on
the processed F/T reading; the judge advances the sub-goal chain.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from facet0_ros.config.cell import CellParams
from facet0_ros.control.hybrid_controller import ControlMode, HybridController
from facet0_ros.control.interpolation import SetpointInterpolator
from facet0_ros.drivers.ft_processing import FTProcessor
from facet0_ros.safety.safety_operator import SafetyOperator
from facet0_sim.cell import Cell, CellConfig
from facet0_sim.expert import ScriptedExpert, observe
from facet0_sim.fixtures import make_fixture
from facet0_sim.judge import Judge, JudgeStep, TrialResult
from facet0_sim.robot import FT_SITE, ArmKinematics
from facet0_sim.tasks import TASKS
from facet0_sim.tasks.params import FixtureParams
from facet0_sim.tasks.spec import SubGoal


@dataclass(frozen=True)
class LoopConfig:
    """Rates and limits of the plain-Python loop.

    Args:
        decision_period: s between decisions (the refinement expert's 20 Hz), a whole number of
            control periods.
        max_trial_time: s of sim time after which a trial is stopped as failed.
        cell: the sim's timing, sensors and randomisation.
    """

    decision_period: float = 0.05
    max_trial_time: float = 40.0
    cell: CellConfig = field(default_factory=CellConfig)

    def __post_init__(self) -> None:
        ticks = self.decision_period / self.cell.control_period
        if not (self.decision_period > 0.0 and abs(ticks - round(ticks)) < 1e-6 and round(ticks) >= 1):
            raise ValueError(f"LoopConfig.decision_period = {self.decision_period} s must be a whole number "
                             f"(>= 1) of control periods ({self.cell.control_period} s)")
        if not 1.0 <= self.max_trial_time <= 600.0:
            raise ValueError(f"LoopConfig.max_trial_time = {self.max_trial_time} s out of range [1, 600]")

    @property
    def control_ticks_per_decision(self) -> int:
        return round(self.decision_period / self.cell.control_period)


@dataclass(frozen=True)
class SubgoalReport:
    """What happened during one sub-goal of a trial."""

    verb: str
    completed: bool
    duration: float  # s
    peak_force: float  # N
    peak_off_axis_force: float  # N
    violation: bool


@dataclass(frozen=True)
class TrialReport:
    """One trial: the judge's result, per-sub-goal figures and the loop's own counters."""

    task: str
    seed: int
    result: TrialResult
    subgoals: tuple[SubgoalReport, ...]
    safety_events: int
    control_steps: int
    sim_time: float  # s
    wall_time: float  # s


def tcp_state(position: np.ndarray, rotation: np.ndarray, opening: float) -> np.ndarray:
    """(7,) [x y z rx ry rz gripper] of a measured TCP pose and gripper opening."""
    return np.concatenate([position, pin.log3(rotation), [opening]])


class CellLoop:
    """Runs seeded trials of one task through the plain-Python loop.

    Args:
        task: a task name of facet0_sim.tasks.TASKS.
        config: rates and limits.
        fixture_params: physical overrides of the task's fixture (an unseen-module variant), or None.
        params: the nodes' configs (default: the shipped params files), as the ROS graph runs them.
    """

    def __init__(self, task: str, config: LoopConfig | None = None,
                 fixture_params: FixtureParams | None = None, params: CellParams | None = None) -> None:
        self.spec = TASKS.get(task)
        self.config = config or LoopConfig()
        self.params = params or CellParams.load()
        rate = self.params.hybrid_controller.rate_hz
        if abs(rate * self.config.cell.control_period - 1.0) > 1e-9:
            raise ValueError(f"hybrid_controller.rate_hz = {rate} Hz must be 1 / the cell's control_period "
                             f"({self.config.cell.control_period} s)")
        self.fixture = make_fixture(task, fixture_params)
        self.cell = Cell(self.config.cell, self.fixture)
        self.kinematics = ArmKinematics.from_mjcf()
        self.controller = HybridController(self.params.hybrid_controller.controller(), self.kinematics)
        self.safety = SafetyOperator(self.params.safety_operator.safety())
        self.interpolator = SetpointInterpolator(self.params.hybrid_controller.interpolation())
        self.ft = FTProcessor(self.params.ft_driver.processing())
        self.expert = ScriptedExpert(self.fixture)
        self.judge = Judge(self.spec, self.fixture)

    def close(self) -> None:
        self.cell.close()

    def run_trial(self, seed: int) -> TrialReport:
        """One trial from a reset with ``seed`` until the chain completes or time runs out."""
        wall_start = time.perf_counter()
        self._reset(seed)
        cell, goals = self.cell, self.spec.subgoals
        index, steps, events = 0, 0, 0
        mode = self._mode(goals[0])
        tracker = SubgoalTracker(goals, cell.time)
        while index < len(goals) and cell.time < self.config.max_trial_time:
            if steps % self.config.control_ticks_per_decision == 0:
                events += self._decide(index, goals[index])
            self._control_step(mode)
            steps += 1
            verdict = self.judge.step(cell.model, cell.data, index, cell.time, cell.mean_sensordata())
            tracker.record(verdict)
            if verdict.subgoal_complete:
                index = self._advance(index)
                tracker.start(index, cell.time)
                if index < len(goals):
                    mode = self._mode(goals[index])
        return TrialReport(task=self.spec.name, seed=seed, result=self.judge.result(),
                           subgoals=tracker.reports(), safety_events=events, control_steps=steps,
                           sim_time=cell.time, wall_time=time.perf_counter() - wall_start)

    def _reset(self, seed: int) -> None:
        self.cell.reset(seed)
        for core in (self.controller, self.safety, self.expert, self.judge, self.ft):
            core.reset()
        q = self.cell.arm_joint_positions()
        self.kinematics.update(q)
        self.interpolator.reset(tcp_state(*self.kinematics.tcp_pose(), self.cell.gripper_opening()))
        self.ft.request_tare()

    def _mode(self, goal: SubGoal) -> ControlMode:
        rotation = self.fixture.task_frame_pose(self.cell.data, goal.task_frame)[1]
        return ControlMode.from_subgoal(goal, rotation)

    def _decide(self, index: int, goal: SubGoal) -> int:
        """One decision: the expert's target through the safety operator into the interpolator."""
        tcp = self.kinematics.tcp_pose()
        opening = self.cell.gripper_opening()
        target = self.expert.act(observe(self.fixture, self.cell.data, index, tcp, opening, self.cell.time))
        safe = self.safety.step(target, tcp_state(*tcp, opening), goal.contact_critical)
        self.interpolator.set_target(safe.target)
        return len(safe.events)

    def _control_step(self, mode: ControlMode) -> None:
        cell = self.cell
        sensor_rotation = self.kinematics.frame_pose(FT_SITE)[1]  # FK of the last cycle, 5 ms old
        wrench = self.ft.process(cell.ft_sample(), sensor_rotation, cell.time)
        setpoint = self.interpolator.step()
        output = self.controller.step(cell.arm_joint_positions(), cell.arm_joint_velocities(), setpoint[:6],
                                      wrench.wrench, wrench.stamp, mode, cell.time,
                                      wrench_valid=wrench.valid, target_twist=self.interpolator.twist,
                                      commanded_pose=self.interpolator.target[:6])
        cell.set_arm_torque(output.torque)
        cell.set_gripper_opening(float(setpoint[6]))
        cell.step(cell.substeps)

    def _advance(self, index: int) -> int:
        """Move to the next sub-goal; tare the F/T once a pick is done so the part's weight is not contact."""
        if self.spec.subgoals[index].verb == "pick":
            self.ft.request_tare()
        return index + 1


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
