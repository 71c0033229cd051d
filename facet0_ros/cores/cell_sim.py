"""cell_sim's core (no rclpy): the cell, judge and faults on one clock."""
from __future__ import annotations

import math
from dataclasses import dataclass

from facet0_ros.config.cell_sim import CellSimConfig
from facet0_sim.cell import Cell, CellConfig
from facet0_sim.devices.faults import FaultInjector
from facet0_sim.devices.shm.server import ShmCellServer, ShmServerConfig
from facet0_sim.fixtures import make_fixture
from facet0_sim.judge import Judge, JudgeStep, SubgoalReport, SubgoalTracker
from facet0_sim.tasks import TASKS
from msg_schemas.wire import (
    JudgeVerdict,
    SubgoalStats,
    TaskFrames,
    TrialMetrics,
)


class PublishGrid:
    """Falls due at the first step at or past each point of a fixed grid of ``period_s`` (mean rate exact).

    Args:
        period_s: s between grid points.
        step_s: 0 for the behaviour above; a control period to fall due at the *last* step at or before
            each point of the absolute grid (whole multiples of ``period_s``) instead, so that a stream
            published there is stamped at most one step before the point, never after it.
            :meth:`restart` still fires at once, and counts a grid point within one step as served.
    """

    def __init__(self, period_s: float, step_s: float = 0.0) -> None:
        if not 0.0 <= step_s < period_s:
            raise ValueError(f"PublishGrid.step_s = {step_s} s, allowed [0, period_s = {period_s} s)")
        self.period_s = period_s
        self._lead = 0.999 * step_s  # a step this close before a point is the last one at or before it
        self._next = 0.0

    def restart(self, now_s: float) -> None:
        self._next = now_s + self._lead

    def is_due(self, now_s: float) -> bool:
        """Whether :meth:`due` would fire at ``now_s`` (without consuming the grid point)."""
        return now_s >= self._next - self._lead - 1e-9

    def due(self, now_s: float) -> bool:
        if not self.is_due(now_s):
            return False
        if self._lead:
            self._next = (math.floor((now_s + self._lead) / self.period_s + 1e-9) + 1) * self.period_s
        while self._next <= now_s + 1e-9:
            self._next += self.period_s
        return True


@dataclass(frozen=True)
class CellStep:
    """One control period of the sim: the judge's step and what falls due for publication."""

    judge: JudgeStep
    subgoal_completed: bool  # the sub-goal in force completed at this step
    judge_due: bool
    view_due: bool


class CellSimCore:
    """The cell, its fixture and the judge, stepped one control period at a time (no rclpy).

    Args:
        config: the settings.
        cell_config: the sim's timing, sensors and randomisation.
        serve_devices: serve the devices over shared memory (realtime) under ``config.device_segment``.
    """

    def __init__(self, config: CellSimConfig, cell_config: CellConfig | None = None,
                 serve_devices: bool = False) -> None:
        self.config = config
        self.spec = TASKS.get(config.task)
        self.fixture = make_fixture(config.task, config.fixture_params_file or None)
        self.cell = Cell(cell_config or CellConfig(), self.fixture)
        self.judge = Judge(self.spec, self.fixture)
        self.faults = FaultInjector(self.cell.config.ft_sensor.saturation, config.faults())
        self.server = None
        if serve_devices:
            self.server = ShmCellServer(self.cell, config.device_segment, ShmServerConfig(
                frame_period=1.0 / config.frame_rate_hz, torque_timeout=config.torque_timeout_s), self.faults)
        self.reset_id = 0
        self.seed = 0
        self.steps = 0  # control periods since construction (the lockstep clock)
        self._judge_grid = PublishGrid(1.0 / config.judge_rate_hz)
        self._view_grid = PublishGrid(1.0 / config.expert_view_rate_hz)
        self._start_trial_state()

    @property
    def control_period(self) -> float:
        return self.cell.config.control_period

    @property
    def subgoal_index(self) -> int:
        return self._index

    def reset(self) -> int:
        """Start a trial: reset the cell with the configured seed; returns that seed."""
        seed = self.config.seed if self.config.seed >= 0 else self.config.base_seed + self.reset_id
        if self.server is not None:
            self.server.reset(seed)
        else:
            self.cell.reset(seed)
        self.seed = seed
        self.reset_id += 1
        self._start_trial_state()
        return seed

    def _start_trial_state(self) -> None:
        self.judge.reset()
        self._index = 0
        self._reported = -1  # highest sub-goal whose completion was reported
        self._tracker = SubgoalTracker(self.spec.subgoals, self.cell.time)
        self._subgoal_since = self.cell.time  # s, when the sub-goal in force came in force
        self._last: JudgeStep | None = None
        self._judge_grid.restart(self.cell.time)
        self._view_grid.restart(self.cell.time)

    def set_subgoal(self, index: int) -> None:
        """The sub-goal the supervisor has put in force (0 .. len(chain)); earlier ones are never revisited."""
        index = min(max(int(index), 0), len(self.spec.subgoals))
        while self._index < index:
            self._index += 1
            self._tracker.start(self._index, self.cell.time)
            self._subgoal_since = self.cell.time

    def step(self) -> CellStep:
        """Advance one control period (applying the latest device commands) and judge it."""
        if self.server is not None:
            self.server.step()
        else:
            self.cell.step(self.cell.substeps)
        self.steps += 1
        verdict = self.judge.step(self.cell.model, self.cell.data, self._index, self.cell.time,
                                  self.cell.mean_sensordata())
        if self._index < len(self.spec.subgoals):
            self._tracker.record(verdict)
        self._last = verdict
        completed = verdict.subgoal_complete and self._index > self._reported and self._index < len(self.spec.subgoals)
        if completed:
            self._reported = self._index
            if self._index == len(self.spec.subgoals) - 1:  # the chain's end: no next sub-goal will close it
                self._tracker.start(len(self.spec.subgoals), self.cell.time)
        now = self.cell.time
        return CellStep(verdict, completed, self._judge_grid.due(now) or completed, self._view_grid.due(now))

    def verdict(self, step: JudgeStep) -> JudgeVerdict:
        """The ``/task/judge`` payload of ``step``: the contract's fields, the sub-goal's figures, the trial's."""
        result = self.judge.result()
        index = min(step.subgoal_index, len(self.spec.subgoals) - 1)
        report = self._tracker.reports()[index]
        duration = report.duration if math.isfinite(report.duration) else self.cell.time - self._subgoal_since
        return JudgeVerdict(
            reset_id=self.reset_id, time_s=step.time, subgoal_index=step.subgoal_index,
            subgoal_complete=step.subgoal_complete, phase=step.phase, contact=step.in_contact,
            wrench_norm=step.contact_force, off_axis_force=step.off_axis_force, violation=step.violation,
            subgoal=SubgoalStats(duration, report.peak_force, report.peak_off_axis_force, report.violation),
            trial=TrialMetrics(result.success, result.violation, result.subgoals_completed, result.peak_force,
                               result.peak_off_axis_force, result.placement_error_mm, result.cycle_time))

    def subgoal_reports(self) -> tuple[SubgoalReport, ...]:
        """Per-sub-goal figures of the trial under way (or the last one)."""
        return self._tracker.reports()

    def task_frames(self) -> TaskFrames:
        """This trial's task frames (the chassis is static during a trial)."""
        names = {"world"} | {goal.task_frame for goal in self.spec.subgoals}
        frames = {name: self.fixture.task_frame_pose(self.cell.data, name) for name in sorted(names)}
        frames["chassis"] = self.fixture.chassis_pose(self.cell.data)  # the chassis origin (viewers, bags' /tf_static)
        return TaskFrames(task=self.spec.name, reset_id=self.reset_id, seed=self.seed, frames=frames)

    def close(self) -> None:
        """Unlink the shared-memory segment (if served) and release the renderer."""
        if self.server is not None:
            self.server.close()
        self.cell.close()
