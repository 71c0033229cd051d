"""The cell in plain Python: the nodes' own cores, configured from the same params files, without DDS.

Every core the ROS graph runs is here, driven on the cell's clock as the nodes' timers drive it:
the arm, F/T and camera drivers read the in-process devices; the coarse policy decides at its rate
and the refinement expert at its rate, each through its backend (whatever the params files name) and
the observation assembler; the safety operator steps the refined chunk (on arrival, and on the held
chunk when the stream stalls); the 200 Hz hybrid controller tracks the safe target with its force
loop on the processed F/T reading; the judge and the task supervisor run the sub-goal chain. The safety
operator's F/T watch raises the protective stop (cause ``ft_fault``) as the node does, on the measured pose
of every period; the supervisor then ends the trial as ``ft_fault``, and the next trial starts once the
stream is back and the stop is reset, as ``facet0 run`` resets it. The
messages between them are the messages the nodes publish, built by the nodes' own functions and,
when a bag is attached, serialized into it with the topics, QoS and stamps a recorder would write.

The clock is the lockstep clock: control periods since the loop was built (what ``/clock`` carries),
and every stamp and log time is on it. Within one control period the order is: drivers, cameras,
policies, safety, supervisor timeout, controller, then the sim steps and the judge publishes.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol

import numpy as np

from facet0_policy.interface import BackendRegistry, default_backends
from facet0_ros.config.cell import CellParams
from facet0_ros.control.hybrid_controller import ControlMode
from facet0_ros.cores.arm_driver import ArmDriverCore, ArmReading, reading_messages
from facet0_ros.cores.camera_driver import CameraDriverCore, camera_info_msg, device_intrinsics, image_msg
from facet0_ros.cores.cell_sim import CellSimCore, CellStep, PublishGrid
from facet0_ros.cores.coarse_policy import CoarsePolicyCore
from facet0_ros.cores.ft_driver import FTDriverCore, wrench_msg
from facet0_ros.cores.hybrid_controller import ControllerLoop
from facet0_ros.cores.policy import PolicyParts, build_policy, observation_config
from facet0_ros.cores.refinement_expert import RefinementCore, StampedChunk, refinement_views
from facet0_ros.cores.safety_operator import ChunkExecutor, events_to_msg, measured_state
from facet0_ros.cores.task_supervisor import SupervisorActions, TaskSupervisorCore, supervisor_messages
from facet0_ros.expert_view import view_of_fixture
from facet0_ros.observation import VIEWS, time_msg
from facet0_ros.plumbing.messages import to_msg
from facet0_ros.safety.safety_operator import SafetyEvent, SafetyOperator
from facet0_ros.safety.wrench_watch import WrenchWatch
from facet0_sim.cameras import intrinsics_from_fovy
from facet0_sim.cell import CellConfig
from facet0_sim.devices.inprocess import in_process_devices
from facet0_sim.judge import SubgoalReport, TrialResult
from facet0_sim.robot import ArmKinematics
from msg_schemas.contract import load_contract
from msg_schemas.wire import (
    COARSE_CHUNK,
    EXPERT_VIEW,
    INSTRUCTION,
    JUDGE,
    REFINED_CHUNK,
    STOP_FT_FAULT,
    STOP_STATE,
    SUBGOAL,
    TASK_FRAMES,
    TRIAL,
    Intervention,
    Perturbation,
    StopState,
    SubgoalCommand,
    TrialRecord,
    encode_chunk,
    encode_expert_view,
    encode_judge,
    encode_mark,
    encode_stop_state,
    encode_target,
    encode_task_frames,
)
from msg_schemas.wire.camera import image_topic, info_topic

TARGET, EVENTS = "/safety/target", "/safety/events"
JOINT_STATES, EE_POSE, GRIPPER_STATE, WRENCH = "/joint_states", "/arm/ee_pose", "/gripper/state", "/ft/wrench"


@dataclass(frozen=True)
class LoopConfig:
    """Limits and sim settings of the plain-Python loop (the rates are the nodes', from the params files).

    Args:
        max_trial_time: s of sim time after which the supervisor ends a trial as failed (its trial_timeout_s).
        cell: the sim's timing, sensors and randomisation.
    """

    max_trial_time: float = 40.0
    cell: CellConfig = field(default_factory=CellConfig)

    def __post_init__(self) -> None:
        if not 1.0 <= self.max_trial_time <= 600.0:
            raise ValueError(f"LoopConfig.max_trial_time = {self.max_trial_time} s out of range [1, 600]")


@dataclass(frozen=True)
class TrialReport:
    """One trial: the judge's result, per-sub-goal figures, the supervisor's record and the loop's counters.

    Args:
        holds: decisions each policy slot held ({"coarse_policy": n, "refinement_expert": n}).
        inference_ms_p50: median backend latency per slot, ms (wall clock).
        max_switch_jump_mm: the largest step of the TCP target where a new chunk took over, mm.
    """

    task: str
    seed: int
    result: TrialResult
    subgoals: tuple[SubgoalReport, ...]
    record: TrialRecord
    safety_events: int
    holds: dict[str, int]
    inference_ms_p50: dict[str, float]
    control_steps: int
    sim_time: float  # s from the trial's start to its end (the supervisor's record)
    wall_time: float  # s
    max_switch_jump_mm: float = 0.0


class MessageSink(Protocol):
    """Where the loop's messages go besides their consumers (a bag: :class:`facet0_ros.bag.sink.MessageBag`)."""

    topics: frozenset[str]

    def write(self, topic: str, msg: Any, time_s: float) -> None: ...


class ChunkPerturbation(Protocol):
    """Sits between the refined chunk and the safety operator: offsets it (recovery demonstrations) or marks who
    drove (takeover episodes, interventions)."""

    def reset(self, seed: int) -> None: ...

    def apply(self, chunk: np.ndarray, now_s: float, subgoal_index: int
              ) -> tuple[np.ndarray, Perturbation | Intervention | None]:
        """The chunk to execute, and a mark to publish now (``/demo/perturbation`` or ``/demo/intervention``)."""


class PolicySlot:
    """One policy node's parts (backend, assembler, core) and its decision timer."""

    def __init__(self, name: str, parts: PolicyParts, rate_hz: float) -> None:
        self.name = name
        self.parts = parts
        self.grid = PublishGrid(1.0 / rate_hz)
        self.holds = 0

    @property
    def assembler(self) -> Any:
        return self.parts.assembler

    def reset(self, now_s: float) -> None:
        """As a deactivate/activate between trials: the backend's state and the streamed inputs are forgotten."""
        self.parts.backend.reset()
        self.parts.assembler.clear()
        self.parts.core.reset()
        self.grid.restart(now_s)


class CellLoop:
    """Runs seeded trials of one task through the nodes' cores in one process.

    Args:
        task: a task name of facet0_sim.tasks.TASKS.
        config: trial limit and sim settings.
        params: the nodes' configs (default: the shipped params files), as the ROS graph runs them; the
            policy slots run the backends they name.
        backends: where the policy backends are looked up (default: the installed packages' registry).
        sink: receives every published message of its topics (a bag), or None.
        perturbation: offsets the refined chunk before the safety operator (recovery demos), or None.
    """

    def __init__(self, task: str, config: LoopConfig | None = None, params: CellParams | None = None,
                 backends: BackendRegistry | None = None, sink: MessageSink | None = None,
                 perturbation: ChunkPerturbation | None = None) -> None:
        self.config = config or LoopConfig()
        self.params = (params or CellParams.load()).for_task(task)
        self.sink = sink
        self.perturbation = perturbation
        p = self.params
        rate = p.hybrid_controller.rate_hz
        if abs(rate * self.config.cell.control_period - 1.0) > 1e-9:
            raise ValueError(f"hybrid_controller.rate_hz = {rate} Hz must be 1 / the cell's control_period "
                             f"({self.config.cell.control_period} s)")
        self.sim = CellSimCore(p.cell_sim, self.config.cell)
        self.spec, self.cell, self.fixture = self.sim.spec, self.sim.cell, self.sim.fixture
        self.devices = in_process_devices(self.cell, self.sim.faults)
        # the drivers read one joint state per period: one model serves both (it evaluates once per state)
        driver_kinematics = ArmKinematics.from_mjcf()
        self.arm = ArmDriverCore(p.arm_driver, driver_kinematics)
        self.ft = FTDriverCore(p.ft_driver, driver_kinematics)
        self.camera = self._camera_core()
        # Frames at the last step at or before each point of the absolute 15 Hz grid the dataset's ticks sit on:
        # a frame and the state of a tick then come from one control step (image-to-state lag 0).
        self.camera_grid = PublishGrid(1.0 / p.camera_driver.rate_hz, step_s=self.config.cell.control_period)
        registry = backends if backends is not None else default_backends()
        self.coarse = PolicySlot("coarse_policy", build_policy(
            p.coarse_policy, registry, CoarsePolicyCore,
            observation_config(p.coarse_policy, image_max_age_s=p.coarse_policy.image_max_age_s)),
            p.coarse_policy.rate_hz)
        self.refinement = PolicySlot("refinement_expert", build_policy(
            p.refinement_expert, registry, RefinementCore, observation_config(p.refinement_expert)),
            p.refinement_expert.rate_hz)
        layout = load_contract().chunk_layout
        self.safety = ChunkExecutor(SafetyOperator(p.safety_operator.safety()), layout.row_period_s,
                                    layout.executable_columns, 1.0 / p.safety_operator.decision_rate_hz)
        self.controller = ControllerLoop(p.hybrid_controller, ArmKinematics.from_mjcf())
        self.wrench_watch = WrenchWatch(p.safety_operator.ft_loss_stop_s)
        self.protective_stops = 0
        self.supervisor = TaskSupervisorCore(
            dataclasses.replace(p.task_supervisor, trial_timeout_s=self.config.max_trial_time), self.spec)
        self.supervisor_grid = PublishGrid(1.0 / p.task_supervisor.check_rate_hz)
        self._coarse_chunk: StampedChunk | None = None
        self._reading: ArmReading | None = None  # the latest, the safety operator's measured state
        self._contact_critical = False
        self._subgoal_verb = ""
        self._safety_events = 0
        self.last_step: CellStep | None = None  # the sim's latest control period (judge figures)

    def close(self) -> None:
        self.sim.close()

    @property
    def clock_s(self) -> float:
        """s, the loop's clock (control periods since construction, as lockstep's /clock)."""
        return self.sim.steps * self.sim.control_period

    # -- trials -----------------------------------------------------------------------------------
    def run_trial(self, seed: int, on_tick: Callable[[CellLoop], bool | None] | None = None) -> TrialReport:
        """One trial from a reset with ``seed`` (chassis pose, part noise) until the supervisor ends it (the
        chain complete, its timeout, an ft_fault stop).

        Args:
            on_tick: called after every control period (``last_step`` holds the sim's step); True aborts the
                trial, as ``/task_supervisor/abort_trial`` does.
        """
        wall_start = time.perf_counter()
        self.safety.max_switch_jump_m = 0.0
        self._reset_stop()
        self._start(seed)
        steps, record = 0, None
        while record is None:
            record = self._tick()
            steps += 1
            if on_tick is not None and on_tick(self) and record is None:
                record = self._apply(self.supervisor.abort(self.clock_s), self.clock_s)
        slots = (self.coarse, self.refinement)
        return TrialReport(
            task=self.spec.name, seed=seed, result=self.sim.judge.result(), subgoals=self.sim.subgoal_reports(),
            record=record, safety_events=self._safety_events, holds={s.name: s.holds for s in slots},
            inference_ms_p50={s.name: s.parts.backend.latency_us()["p50"] / 1e3 for s in slots},
            control_steps=steps, sim_time=record.duration_s, wall_time=time.perf_counter() - wall_start,
            max_switch_jump_mm=self.safety.max_switch_jump_m * 1e3)

    def idle(self, seconds: float, on_tick: Callable[[CellLoop], bool | None] | None = None) -> None:
        """Run the cell with no trial under way (between trials) for ``seconds`` of sim time."""
        for _ in range(round(seconds / self.sim.control_period)):
            self._tick()
            if on_tick is not None:
                on_tick(self)

    def _start(self, seed: int) -> None:
        """Reset the cell with ``seed`` and start a trial, as the supervisor's start service does."""
        now = self.clock_s
        self.sim.config = dataclasses.replace(self.sim.config, seed=seed)
        error = self.supervisor.request_start()
        if error is not None:
            raise RuntimeError(f"plain loop: {error}")
        self.sim.reset()
        for slot in (self.coarse, self.refinement):
            slot.reset(now)
            slot.holds = 0
        self.arm.clear()
        self._coarse_chunk = None
        self._safety_events = 0
        if self.perturbation is not None:
            self.perturbation.reset(seed)
        for grid in (self.camera_grid, self.supervisor_grid):
            grid.restart(now)
        frames = self.sim.task_frames()
        self._publish(TASK_FRAMES, to_msg(encode_task_frames(frames)), now)
        self._apply(self.supervisor.reset_done(self.sim.reset_id, now), now)
        self._apply(self.supervisor.on_task_frames(frames, now), now)

    def _tick(self) -> TrialRecord | None:
        """One control period: every core due now, then one sim step; the trial's record once it ends."""
        now = self.clock_s
        self._drivers(now)
        stopped = self._watch_wrench(now)
        if self.camera_grid.due(now) and self._cameras_wanted():
            self._cameras(now)
        if self.coarse.grid.due(now):
            self._coarse_decision(now)
        if self.refinement.grid.due(now):
            self._refinement_decision(now)
        elif self.safety.due(now):
            self._safety_step(now)
        record = None
        if self.supervisor_grid.due(now):
            record = self._apply(self.supervisor.check_timeout(now), now)
        self._control(now)
        return self._step_sim() or stopped or record

    # -- protective stop --------------------------------------------------------------------------
    def _watch_wrench(self, now: float) -> TrialRecord | None:
        """The safety operator's F/T watch: on a wrench missing past ft_loss_stop_s in a contact-critical sub-goal,
        the protective stop (safety withholds, the controller holds) and the supervisor's ft_fault end."""
        if self.safety.stopped:
            return None
        loss = self.wrench_watch.check(now, self._contact_critical, self._subgoal_verb)
        if loss is None:
            return None
        self.protective_stops += 1
        self.safety.stop()
        self.controller.stop()
        event = SafetyEvent("protective_stop", STOP_FT_FAULT, loss.missing_s, loss.limit_s)
        self._safety_events += 1
        self._record(EVENTS, lambda: events_to_msg([event], time_msg(now)), now)
        state = StopState(True, loss.reason, now, self.protective_stops, STOP_FT_FAULT)
        self._publish(STOP_STATE, to_msg(encode_stop_state(state)), now)
        return self._apply(self.supervisor.on_stop_state(state, now), now)

    def _reset_stop(self) -> None:
        """Before a trial, as ``facet0 run`` calls /safety/reset: the cell runs on (no trial under way) until the
        wrench stream is back, then the stop is released."""
        if not self.safety.stopped:
            return
        end = self.clock_s + self.config.max_trial_time
        while not self.wrench_watch.stream_back(self.clock_s) and self.clock_s < end:
            self._tick()
        if not self.wrench_watch.stream_back(self.clock_s):
            raise RuntimeError(f"plain loop: the F/T stream did not come back within {self.config.max_trial_time} s "
                               "of an ft_fault stop")
        self.safety.release()
        self.controller.release()
        now = self.clock_s
        state = StopState(False, "reset on /safety/reset", now, self.protective_stops, STOP_FT_FAULT)
        self._publish(STOP_STATE, to_msg(encode_stop_state(state)), now)

    # -- drivers ----------------------------------------------------------------------------------
    def _drivers(self, now: float) -> None:
        hold = self.arm.hold_torque(now)
        if hold is not None:
            self.devices.arm.write_torque(hold)
        reading = self.arm.sense(self.devices.arm.read_state(), self.devices.gripper.read_state())
        if reading is not None:
            stamp = time_msg(now)
            joints, pose, gripper = reading_messages(reading, stamp, stamp)
            self._publish(JOINT_STATES, joints, now)
            self._publish(EE_POSE, pose, now)
            self._publish(GRIPPER_STATE, gripper, now)
            self.ft.update_joint_positions(joints.position, now)
            self.controller.on_joint_state(joints.position, joints.velocity, now)
            self.controller.on_gripper_width(reading.gripper.width)
            for slot in self._deciding(now):  # an assembler keeps only the latest pose: feed it when it decides
                slot.assembler.on_pose(pose)
                slot.assembler.on_gripper(gripper)
            self._reading = reading  # the safety operator's measured state, converted when it steps
        result = self.ft.step(self.devices.ft_sensor.read(), now)
        if result is not None:
            msg = self._publish(WRENCH, wrench_msg(result, time_msg(now)), now)
            self.controller.on_wrench(result.wrench, now, now)
            self.wrench_watch.on_wrench(now)
            for slot in (self.coarse, self.refinement):
                slot.assembler.on_wrench(msg)

    def _deciding(self, now: float) -> tuple[PolicySlot, ...]:
        """The slots whose decision falls due in this period (their grids are checked after the drivers)."""
        return tuple(slot for slot in (self.coarse, self.refinement) if slot.grid.is_due(now))

    def _camera_core(self) -> CameraDriverCore:
        views = self.devices.cameras.view_names()
        fovy = self.params.camera_driver.fovy_deg
        self._camera_frames = {view: load_contract().topic(image_topic(view)).frame for view in views}
        return CameraDriverCore(views, device_intrinsics(self.devices.cameras, views),
                                lambda width, height: intrinsics_from_fovy(fovy, width, height))

    def _cameras(self, now: float) -> None:
        frames = self.camera.step(self.devices.cameras.read_frames())
        if frames is None:
            return
        stamp = time_msg(now)
        for view in VIEWS:
            image = frames.images[view]
            height, width, _ = image.shape
            frame_id = self._camera_frames[view]
            msg = self._publish(image_topic(view), image_msg(image, stamp, frame_id), now)
            self._publish(info_topic(view), camera_info_msg(self.camera.intrinsics(view, width, height), width,
                                                            height, stamp, frame_id), now)
            if view in self.coarse.assembler.config.views:  # the views each node subscribes for its backend
                self.coarse.assembler.on_image(view, msg)
            if view in refinement_views(self.refinement.parts.entry):
                self.refinement.assembler.on_image(view, msg)

    # -- policies and safety ----------------------------------------------------------------------
    def _coarse_decision(self, now: float) -> None:
        decision = self.coarse.parts.core.step(self.coarse.assembler.build(now))
        if decision.chunk is None:
            self.coarse.holds += decision.holds
            return
        self._record(COARSE_CHUNK, lambda: to_msg(encode_chunk(decision.chunk), stamp=time_msg(decision.stamp_s)),
                     now)
        self._coarse_chunk = StampedChunk(decision.stamp_s, decision.chunk)

    def _refinement_decision(self, now: float) -> None:
        decision = self.refinement.parts.core.step(self.refinement.assembler.build(now), self._coarse_chunk)
        if decision.chunk is None:
            self.refinement.holds += 1
            if self.safety.due(now):
                self._safety_step(now)
            return
        self._record(REFINED_CHUNK, lambda: to_msg(encode_chunk(decision.chunk), stamp=time_msg(decision.stamp_s)),
                     now)
        chunk = decision.chunk
        if self.perturbation is not None:
            chunk, mark = self.perturbation.apply(chunk, now, self.sim.subgoal_index)
            if mark is not None:
                topic, fields = encode_mark(mark)
                self._publish(topic, to_msg(fields), now)
        if self.safety.set_chunk(chunk, decision.stamp_s):
            self._safety_step(now)

    def _safety_step(self, now: float) -> None:
        reading = self._reading
        if reading is None:
            return
        state = measured_state(reading.tcp_position, reading.tcp_quaternion, reading.gripper.width)
        output = self.safety.step(now, state, self._contact_critical)
        if output is None:
            return
        self._record(TARGET, lambda: to_msg(encode_target(output.target), stamp=time_msg(self.safety.stamp_s)), now)
        if output.events:
            self._safety_events += len(output.events)
            self._record(EVENTS, lambda: events_to_msg(output.events, time_msg(now)), now)
        self.controller.on_target(output.target, self.safety.stamp_s, now)

    # -- control, sim and supervisor --------------------------------------------------------------
    def _control(self, now: float) -> None:
        command = self.controller.step(now)
        if command is None:
            return
        self.devices.arm.write_torque(self.arm.command(command.torque, now))
        self.devices.gripper.command(self.arm.gripper_opening(command.gripper))

    def _step_sim(self) -> TrialRecord | None:
        step = self.sim.step()
        self.last_step = step
        now = self.clock_s
        record = None
        if step.judge_due:
            verdict = self.sim.verdict(step.judge)
            self._record(JUDGE, lambda: to_msg(encode_judge(verdict, self.spec.name)), now)
            record = self._apply(self.supervisor.on_judge(verdict, now), now)
        privileged = [slot for slot in (self.coarse, self.refinement) if slot.parts.entry.privileged]
        if step.view_due and (privileged or self._recorded(EXPERT_VIEW)):
            view = to_msg(encode_expert_view(view_of_fixture(self.fixture, self.cell.data, now)))
            self._publish(EXPERT_VIEW, view, now)
            for slot in privileged:
                slot.assembler.on_expert_view(view, now)
        return record

    def _apply(self, actions: SupervisorActions, now: float) -> TrialRecord | None:
        """Deliver the supervisor's actions as its messages reach each node; the record if the trial ended."""
        if actions.tare:
            self.ft.request_tare()
        for topic, msg in supervisor_messages(actions, self.supervisor):
            self._publish(topic, msg, now)
            if topic == TRIAL and msg.name == "start":
                self.safety.reset()
                self.controller.reset()
                self.wrench_watch.arm(now)
            elif topic == INSTRUCTION:
                self.coarse.assembler.on_instruction(msg)
            elif topic == SUBGOAL:
                self._on_subgoal(actions.subgoal, msg)
        return actions.record

    def _on_subgoal(self, command: SubgoalCommand, msg: Any) -> None:
        self.sim.set_subgoal(command.index)
        self.controller.mode = ControlMode.from_subgoal(command.subgoal, command.task_rotation)
        self._contact_critical, self._subgoal_verb = command.subgoal.contact_critical, command.subgoal.verb
        for slot in (self.coarse, self.refinement):
            slot.assembler.on_subgoal(msg)

    def _cameras_wanted(self) -> bool:
        """Frames are rendered while a slot's backend reads them or a bag records them (rendering is most of a
        control period's cost: a scripted or state-student trial without a bag runs with the cameras off)."""
        return (any(slot.parts.entry.cameras for slot in (self.coarse, self.refinement))
                or any(self._recorded(image_topic(view)) for view in self._camera_frames))

    def _recorded(self, topic: str) -> bool:
        return self.sink is not None and topic in self.sink.topics

    def _record(self, topic: str, build: Callable[[], Any], now: float) -> None:
        """A message no core in this process reads: built only when the sink records its topic."""
        if self._recorded(topic):
            self.sink.write(topic, build(), now)

    def _publish(self, topic: str, msg: Any, now: float) -> Any:
        if self.sink is not None:
            self.sink.write(topic, msg, now)
        return msg




