"""Lockstep mode: every node of the cell in one process on one executor, /clock advanced only when all is idle.

Each tick: spin the executor (one that serves its nodes in the order they were added) until no callback is ready
(two consecutive zero-timeout waits find nothing: the first may only finish the previous wait's batch, the second is
a fresh wait), then step the cell one control period and publish ``/clock``. Every node runs with ``use_sim_time``,
so its timers follow ``/clock``; the drivers use in-process devices on the sim's own ``Cell`` (no shared memory);
publish-to-subscription delivery inside one context is synchronous, so the order of callbacks, and with it a seeded
run, is the same bit for bit on every run. The context uses ``ROS_AUTOMATIC_DISCOVERY_RANGE=OFF`` semantics only for
its own participant: nothing from other processes on the machine reaches it (see
:func:`facet0_ros.plumbing.isolation.isolated_context`).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import rclpy
from rclpy.executors import SingleThreadedExecutor, TimeoutException
from rclpy.parameter import Parameter

from facet0_policy.presets import ResolvedPolicy, resolve_policy
from facet0_ros.cell_loop import LoopConfig
from facet0_ros.config.cell import file_values, policy_parameters
from facet0_ros.cores.cell_sim import CellStep
from facet0_ros.nodes.arm_driver_node import ArmDriverNode
from facet0_ros.nodes.camera_driver_node import CameraDriverNode
from facet0_ros.nodes.cell_sim_node import CellSimNode
from facet0_ros.nodes.coarse_policy_node import CoarsePolicyNode
from facet0_ros.nodes.ft_driver_node import FTDriverNode
from facet0_ros.nodes.hybrid_controller_node import HybridControllerNode
from facet0_ros.nodes.refinement_expert_node import RefinementExpertNode
from facet0_ros.nodes.safety_operator_node import SafetyOperatorNode
from facet0_ros.nodes.task_supervisor_node import TaskSupervisorNode
from facet0_ros.plumbing.isolation import isolated_context
from facet0_sim.robot import ArmKinematics
from facet0_sim.tasks import TASKS

SIM_TIME = {"use_sim_time": True}
_MAX_CALLBACKS_PER_TICK = 100_000


@dataclass(frozen=True)
class LockstepConfig:
    """What a lockstep cell runs.

    Args:
        task: a task of facet0_sim.tasks.TASKS.
        base_seed: trial k resets with base_seed + k.
        trial_timeout_s: s of sim time after which the supervisor ends a trial as failed.
        policy: the policy nodes' backends and checkpoints, a named policy (facet0_policy.presets.resolve_policy;
            default: ``scripted``, the expert in both slots).
        cameras: run the camera driver (three views at 15 Hz); coarse_policy holds without them, whatever
            its backend.
        policy_nodes: run coarse_policy and refinement_expert (off: another node, e.g. a test's, publishes
            /policy/refined_chunk).
        loop: the cell's timing, shared with facet0_ros.cell_loop.
        params_dir: the folder of params files the nodes load ("" for the shipped params/), as the
            realtime processes and the plain-Python loop do.
    """

    task: str = "ram"
    base_seed: int = 0
    trial_timeout_s: float = 40.0
    policy: ResolvedPolicy = field(default_factory=lambda: resolve_policy("scripted"))
    cameras: bool = True
    policy_nodes: bool = True
    loop: LoopConfig = field(default_factory=LoopConfig)
    params_dir: str = ""

    def __post_init__(self) -> None:
        TASKS.get(self.task)  # KeyError naming the closest task
        if not 0 <= self.base_seed <= 2**31 - 1:
            raise ValueError(f"LockstepConfig.base_seed = {self.base_seed}, allowed [0, 2147483647]")
        if not 1.0 <= self.trial_timeout_s <= 600.0:
            raise ValueError(f"LockstepConfig.trial_timeout_s = {self.trial_timeout_s} s, allowed [1, 600]")


def ordered_executor(context: Any) -> Any:
    """A SingleThreadedExecutor that serves its nodes in the order they were added.

    rclpy keeps an executor's nodes in a ``set``, so the order in which the ready callbacks of one
    wait run follows the nodes' object ids, which differ from run to run; lockstep needs one order.
    """
    class OrderedExecutor(SingleThreadedExecutor):
        def __init__(self) -> None:
            super().__init__(context=context)
            self._order: list[Any] = []

        def add_node(self, node: Any) -> bool:
            added = super().add_node(node)
            if added:
                self._order.append(node)
            return added

        def remove_node(self, node: Any) -> None:
            super().remove_node(node)
            self._order = [n for n in self._order if n is not node]

        def get_nodes(self) -> list[Any]:
            present = set(super().get_nodes())
            return [node for node in self._order if node in present]

    return OrderedExecutor()


def spin_until_idle(executor: Any, max_callbacks: int = _MAX_CALLBACKS_PER_TICK) -> int:
    """Run ready callbacks until a fresh zero-timeout wait finds none; the number run.

    Raises:
        RuntimeError: more than ``max_callbacks`` in one tick (a callback loop that never settles).
    """
    ran, idle_waits = 0, 0
    while idle_waits < 2:
        try:
            handler, _, _ = executor.wait_for_ready_callbacks(timeout_sec=0.0)
        except TimeoutException:
            idle_waits += 1
            continue
        idle_waits = 0
        handler()
        if handler.exception() is not None:
            raise handler.exception()
        ran += 1
        if ran > max_callbacks:
            raise RuntimeError(f"lockstep: more than {max_callbacks} callbacks in one tick; the cell never settles")
    return ran


def sim_time_node(name: str, context: Any) -> Any:
    """A plain rclpy node on the cell's clock, for ``extra_nodes`` (a test's probe, a stand-in policy)."""
    return rclpy.create_node(name, context=context, parameter_overrides=[Parameter("use_sim_time", value=True)])


def node_parameters(node: str, params_dir: str = "", **overrides: Any) -> dict[str, Any]:
    """What a lockstep node is given: its params file's values (as ``--params-file`` gives a process),
    sim time, and the run's ``overrides`` (task, seeds)."""
    return {**file_values(node, params_dir or None), **SIM_TIME, **overrides}


class LockstepCell:
    """The whole cell in one process, advanced one control period per :meth:`tick`.

    Args:
        config: task, seeds, which nodes run.
        extra_nodes: factories ``context -> node`` for further nodes on the same executor (a test's
            probe, a recorder); each must run on sim time (:func:`sim_time_node`), or the cell refuses it
            (ValueError); they are destroyed with the cell.
    """

    def __init__(self, config: LockstepConfig | None = None,
                 extra_nodes: tuple[Callable[[Any], Any], ...] = ()) -> None:
        self.config = config or LockstepConfig()
        self.context = isolated_context()
        self.executor = ordered_executor(self.context)
        self.nodes: dict[str, Any] = {}
        try:
            self._build(extra_nodes)
        except BaseException:
            self.close()
            raise

    def _build(self, extra_nodes: tuple[Callable[[Any], Any], ...]) -> None:
        config, context = self.config, self.context

        def params(node: str, **overrides: Any) -> dict[str, Any]:
            return node_parameters(node, config.params_dir, **overrides)

        self.sim = self._add("cell_sim", CellSimNode(
            context=context, cell_config=config.loop.cell,
            parameter_overrides=params("cell_sim", task=config.task, mode="lockstep", base_seed=config.base_seed)))
        devices = self.sim.in_process_devices()
        kinematics = ArmKinematics.from_mjcf  # each node gets its own model (nodes must not share state)
        self._add("arm_driver", ArmDriverNode(devices.arm, devices.gripper, kinematics(), context=context,
                                              parameter_overrides=params("arm_driver")))
        self._add("ft_driver", FTDriverNode(devices.ft_sensor, kinematics(), context=context,
                                            parameter_overrides=params("ft_driver")))
        if config.cameras:
            self._add("camera_driver", CameraDriverNode(devices.cameras, context=context,
                                                        parameter_overrides=params("camera_driver")))
        if config.policy_nodes:
            self._add_policy_nodes()
        self._add("safety_operator", SafetyOperatorNode(context=context, parameter_overrides=params("safety_operator")))
        self._add("hybrid_controller", HybridControllerNode(kinematics(), context=context,
                                                            parameter_overrides=params("hybrid_controller")))
        self._add("task_supervisor", TaskSupervisorNode(context=context, parameter_overrides=params(
            "task_supervisor", task=config.task, trial_timeout_s=config.trial_timeout_s)))
        for factory in extra_nodes:
            self._add_extra(factory(context))

    def _add_policy_nodes(self) -> None:
        policy = policy_parameters(self.config.policy)  # node -> backend, checkpoint
        for name, node_type in (("coarse_policy", CoarsePolicyNode), ("refinement_expert", RefinementExpertNode)):
            overrides = node_parameters(name, self.config.params_dir, task=self.config.task, **policy[name])
            self._add(name, node_type(context=self.context, parameter_overrides=overrides))

    def _add_extra(self, node: Any) -> None:
        """Add a further node; it must run on the cell's clock (``use_sim_time``): its timers then follow
        /clock, and what it does in sim time is the same on any machine."""
        if not node.get_parameter("use_sim_time").value:
            name = node.get_name()
            node.destroy_node()
            raise ValueError(f"lockstep: extra node {name!r} runs on the wall clock; create it with "
                             f"use_sim_time (lockstep.sim_time_node)")
        self._add(node.get_name(), node)

    def _add(self, name: str, node: Any) -> Any:
        if name in self.nodes:
            raise ValueError(f"lockstep: a node named {name!r} is already in the cell")
        self.nodes[name] = node
        self.executor.add_node(node)
        return node

    @property
    def time_s(self) -> float:
        """s of sim time on /clock."""
        return self.sim.core.steps * self.sim.core.control_period

    def tick(self) -> CellStep:
        """Run every callback due now, then step the cell one control period and publish /clock."""
        spin_until_idle(self.executor)
        return self.sim.advance()

    def run_until(self, predicate: Callable[[], bool], max_sim_s: float) -> bool:
        """Tick until ``predicate()`` holds (True) or ``max_sim_s`` of sim time pass (False)."""
        end = self.time_s + max_sim_s
        while not predicate():
            if self.time_s >= end - 1e-9:
                return False
            self.tick()
        return True

    def settle(self, predicate: Callable[[], bool], wall_timeout_s: float = 10.0) -> bool:
        """Spin without advancing sim time until ``predicate()`` holds (True) or ``wall_timeout_s`` passes.

        For what depends on the ROS graph (a service becoming ready): graph discovery runs on its own
        thread, so waiting for it in sim time would make the tick it completes at vary between runs.
        """
        deadline = time.monotonic() + wall_timeout_s
        while not predicate():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.001)
        spin_until_idle(self.executor)
        return True

    def run_for(self, sim_s: float) -> None:
        """Tick for ``sim_s`` of sim time."""
        for _ in range(max(0, math.ceil(sim_s / self.sim.core.control_period - 1e-9))):
            self.tick()

    def close(self) -> None:
        """Destroy every node (the sim last) and shut the context down."""
        self.executor.shutdown(timeout_sec=1.0)
        for name, node in reversed(list(self.nodes.items())):
            if hasattr(node, "safe_stop"):
                node.safe_stop()
            node.destroy_node()
        self.nodes.clear()
        self.context.try_shutdown()

    def __enter__(self) -> LockstepCell:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

