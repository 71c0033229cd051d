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
from typing import Any, Mapping, Sequence

from builtin_interfaces.msg import Time
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from facet0_ros.config.cell_sim import CellSimConfig
from facet0_ros.cores.cell_sim import CellSimCore, CellStep
from facet0_ros.expert_view import view_of_fixture
from facet0_ros.plumbing import topics
from facet0_ros.plumbing.diagnostics import DiagnosticsPublisher, RateMonitor
from facet0_ros.plumbing.isolation import remote_services
from facet0_ros.plumbing.lifecycle import run_node
from facet0_ros.plumbing.messages import to_msg
from facet0_ros.plumbing.ros_params import (
    LiveConfig,
    declare_parameters,
    overrides_to_parameters,
)
from facet0_sim.cell import CellConfig
from facet0_sim.devices.inprocess import DeviceSet, in_process_devices
from msg_schemas.params import schema_of
from msg_schemas.wire import (
    EXPERT_VIEW,
    JUDGE,
    RESET_SERVICE,
    SUBGOAL,
    TASK_FRAMES,
    ResetReply,
    decode_subgoal,
    encode_expert_view,
    encode_judge,
    encode_reset_reply,
    encode_task_frames,
)

NODE_NAME = "cell_sim"
CLOCK = "/clock"
SCHEMA = schema_of(NODE_NAME, CellSimConfig)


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
