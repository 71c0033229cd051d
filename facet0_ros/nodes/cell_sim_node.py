"""cell_sim: the MuJoCo cell, its task fixture and the judge; devices over shared memory, /clock in lockstep.

Core (:class:`CellSimCore`, no rclpy): owns the ``Cell`` (task from a parameter), the fixture and
the ``Judge``; ``step()`` advances one control period and judges it (violation detection needs
every step), with the sub-goal index the supervisor set; ``reset()`` starts a trial with
``seed`` (if >= 0) or ``base_seed`` + the reset count. Realtime mode serves the devices over shared
memory (``ShmCellServer``); lockstep mode leaves the devices to in-process drivers on the same
``Cell`` and is stepped by :mod:`facet0_ros.lockstep`.
Node (:class:`CellSimNode`): realtime: a wall-clock timer steps the cell on a fixed schedule
(catching up at most ``max_catch_up_steps`` per pass; the realtime factor is in /diagnostics);
lockstep: :meth:`CellSimNode.advance` steps it and publishes ``/clock``. Both publish
``/task/judge`` at ``judge_rate_hz`` and at once when a sub-goal completes, ``/sim/expert_view``
at ``expert_view_rate_hz`` and ``/sim/task_frames`` (latched) at each reset; ``/cell_sim/reset_trial``
(std_srvs/Trigger) resets the cell.
"""
from __future__ import annotations

import math
import sys
import time
from collections import deque
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from builtin_interfaces.msg import Time
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from facet0_ros import topics
from facet0_ros.config.cell_sim import CellSimConfig
from facet0_ros.diagnostics import DiagnosticsPublisher, RateMonitor
from facet0_ros.expert_view import view_of_fixture
from facet0_ros.isolation import remote_services
from facet0_ros.lifecycle import run_node
from facet0_ros.messages import to_msg
from facet0_ros.params import schema_of
from facet0_ros.ros_params import (
    LiveConfig,
    declare_parameters,
    overrides_to_parameters,
)
from facet0_ros.wire import (
    EXPERT_VIEW,
    JUDGE,
    RESET_SERVICE,
    SUBGOAL,
    TASK_FRAMES,
    JudgeVerdict,
    ResetReply,
    SubgoalStats,
    TaskFrames,
    TrialMetrics,
    decode_subgoal,
    encode_expert_view,
    encode_judge,
    encode_reset_reply,
    encode_task_frames,
)
from facet0_sim.cell import Cell, CellConfig
from facet0_sim.devices.faults import FaultInjector
from facet0_sim.devices.inprocess import DeviceSet, in_process_devices
from facet0_sim.devices.shm.server import ShmCellServer, ShmServerConfig
from facet0_sim.fixtures import make_fixture
from facet0_sim.judge import Judge, JudgeStep, SubgoalReport, SubgoalTracker
from facet0_sim.tasks import TASKS

NODE_NAME = "cell_sim"
CLOCK = "/clock"
SCHEMA = schema_of(NODE_NAME, CellSimConfig)


class PublishGrid:
    """Falls due at the first step at or past each point of a fixed grid of ``period_s`` (mean rate exact).

    Args:
        period_s: s between grid points.
    """

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self._next = 0.0

    def restart(self, now_s: float) -> None:
        self._next = now_s

    def is_due(self, now_s: float) -> bool:
        """Whether :meth:`due` would fire at ``now_s`` (without consuming the grid point)."""
        return now_s >= self._next - 1e-9

    def due(self, now_s: float) -> bool:
        if not self.is_due(now_s):
            return False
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


class CellSimNode(topics.WithoutQosEventHandlers, Node):
    """cell_sim as a plain rclpy node (see the module docstring).

    Args:
        context: the rclpy context (default: the global one).
        parameter_overrides: parameter values (checked against SCHEMA).
        cell_config: the sim's timing, sensors and randomisation (CellConfig defaults when None).
    """

    def __init__(self, *, context: Any = None, parameter_overrides: Mapping[str, Any] | None = None,
                 cell_config: CellConfig | None = None) -> None:
        overrides = dict(parameter_overrides or {})
        SCHEMA.validate(overrides, source="parameter_overrides")
        super().__init__(NODE_NAME, context=context, parameter_overrides=overrides_to_parameters(overrides),
                         start_parameter_services=remote_services(context))
        declare_parameters(self, SCHEMA)
        self.live = LiveConfig(self, SCHEMA, CellSimConfig, on_change=self._on_config_change)
        config = self.live.config
        self.core = CellSimCore(config, cell_config, serve_devices=config.mode == "realtime")
        self.lockstep = config.mode == "lockstep"
        self._judge = topics.create_publisher(self, JUDGE)
        self._view = topics.create_publisher(self, EXPERT_VIEW)
        self._frames = topics.create_publisher(self, TASK_FRAMES)
        self._clock_pub = topics.create_publisher(self, CLOCK) if self.lockstep else None
        self._subgoal = topics.create_subscription(self, SUBGOAL, self._on_subgoal)
        self._reset = topics.create_service(self, RESET_SERVICE, self._on_reset)
        period = self.core.control_period
        self.monitor = RateMonitor(1.0 / period)
        self._rtf = _RealtimeFactor()
        self._diagnostics = DiagnosticsPublisher(self, self.monitor, extra=self._diagnostic_values)
        self.overruns = 0
        self._frames.publish(to_msg(encode_task_frames(self.core.task_frames())))
        self._timer = None
        if self.lockstep:
            self._publish_clock()
        else:
            self._schedule_start = time.monotonic()
            self._scheduled = 0
            self._timer = self.create_timer(period, self._on_realtime_timer)

    # -- stepping ---------------------------------------------------------------------------
    def in_process_devices(self) -> DeviceSet:
        """Devices on this node's own cell, for drivers in the same process (lockstep), through its faults."""
        return in_process_devices(self.core.cell, self.core.faults)

    def advance(self) -> CellStep:
        """Lockstep: step one control period, publish what is due, then the new /clock."""
        step = self._step_once()
        self._publish_clock()
        return step

    def _on_realtime_timer(self) -> None:
        due = int((time.monotonic() - self._schedule_start) / self.core.control_period) - self._scheduled
        if due > self.live.config.max_catch_up_steps:
            self.overruns += due - self.live.config.max_catch_up_steps
            self._scheduled += due - self.live.config.max_catch_up_steps
            due = self.live.config.max_catch_up_steps
        for _ in range(due):
            self._scheduled += 1
            self._step_once()

    def _step_once(self) -> CellStep:
        step = self.core.step()
        self.monitor.tick(self._stamp_s())
        self._rtf.record(self.core.control_period, time.monotonic())
        if step.judge_due:
            self._judge.publish(to_msg(encode_judge(self.core.verdict(step.judge), self.core.spec.name)))
        if step.view_due:
            view = view_of_fixture(self.core.fixture, self.core.cell.data, self._stamp_s())
            self._view.publish(to_msg(encode_expert_view(view)))
        return step

    def _stamp_s(self) -> float:
        if self.lockstep:
            return self.core.steps * self.core.control_period
        return self.get_clock().now().nanoseconds * 1e-9

    def _publish_clock(self) -> None:
        nanoseconds = self.core.steps * round(self.core.control_period * 1e9)
        self._clock_pub.publish(
            Clock(clock=Time(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000))
        )

    # -- inputs -----------------------------------------------------------------------------
    def _on_subgoal(self, msg: Any) -> None:
        try:
            self.core.set_subgoal(decode_subgoal(msg).index)
        except ValueError as error:
            self.get_logger().error(f"{SUBGOAL}: {error}")

    def _on_reset(self, request: Any, response: Any) -> Any:
        seed = self.core.reset()
        self._frames.publish(to_msg(encode_task_frames(self.core.task_frames())))
        response.success = True
        response.message = encode_reset_reply(ResetReply(self.core.reset_id, seed))
        self.get_logger().info(f"reset {self.core.reset_id}: task {self.core.spec.name!r}, seed {seed}")
        return response

    def _on_config_change(self, config: CellSimConfig) -> None:
        self.core.config = config
        self.core.faults.config = config.faults()

    def _diagnostic_values(self) -> Mapping[str, Any]:
        values: dict[str, Any] = {"mode": self.live.config.mode, "task": self.core.spec.name,
                                  "reset_id": self.core.reset_id, "seed": self.core.seed,
                                  "sim_time_s": self.core.cell.time, "subgoal_index": self.core.subgoal_index,
                                  "realtime_factor": self._rtf.factor(), "overrun_steps": self.overruns}
        faults, counts = self.core.faults.config, self.core.faults.counts()
        if faults.any:
            values.update({"fault_ft": faults.ft, "fault_camera": faults.camera,
                           "fault_window_open": faults.open_at(self.core.cell.time)})
        values.update({"faulty_ft_samples": counts.ft_samples, "held_frame_reads": counts.frame_reads})
        if self.core.server is not None:
            health = self.core.server.health()
            values.update({"rejected_commands": health.rejected_commands,
                           "torque_timeouts": health.torque_timeouts, "segment": self.core.server.name})
        return values

    def destroy_node(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
        self._diagnostics.destroy()
        super().destroy_node()
        self.core.close()



class _RealtimeFactor:
    """Sim seconds per wall second over the last ``window_s`` of wall time."""

    def __init__(self, window_s: float = 2.0) -> None:
        self._window_s = window_s
        self._samples: deque[tuple[float, float]] = deque()  # (wall s, cumulative sim s)
        self._sim = 0.0

    def record(self, sim_step_s: float, wall_s: float) -> None:
        self._sim += sim_step_s
        self._samples.append((wall_s, self._sim))
        while self._samples and wall_s - self._samples[0][0] > self._window_s:
            self._samples.popleft()

    def factor(self) -> float:
        if len(self._samples) < 2 or self._samples[-1][0] <= self._samples[0][0]:
            return math.nan
        (wall0, sim0), (wall1, sim1) = self._samples[0], self._samples[-1]
        return (sim1 - sim0) / (wall1 - wall0)


def main(args: Sequence[str] | None = None) -> int:
    """``cell_sim --ros-args --params-file params/cell_sim.yaml``: serve the cell's devices and spin."""
    return run_node(SCHEMA, CellSimNode, args=args)


if __name__ == "__main__":
    sys.exit(main())
