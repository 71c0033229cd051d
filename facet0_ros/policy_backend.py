"""The scripted backend behind the policy interface, and :class:`TimedBackend`, a backend with its latency measured.

The interface itself (the ``Policy`` protocol, ``BackendConfig``, the chunk layout and the registry
of backends by name) is :mod:`facet0_policy.interface`, which loads no ROS and no MuJoCo; the
scripted backend joins its registry through the ``facet0.policy_backends`` entry point
``scripted = facet0_ros.policy_backend:SCRIPTED`` (setup.cfg), as a learned backend does.
"""
from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from facet0_policy.interface import (
    EXECUTABLE_COLUMNS,
    BackendConfig,
    BackendEntry,
    MissingInput,
    Policy,
    PolicyObservation,
)
from facet0_policy.interface.chunk import CHUNK_WIDTH
from facet0_sim.expert import ExpertConfig, ScriptedExpert
from facet0_sim.fixtures import make_fixture
from facet0_sim.fixtures.assembly import AssemblyFixture


class TimedBackend:
    """A backend with its ``infer()`` latency measured (wall clock, µs) over a window of recent calls.

    Args:
        backend: the backend to wrap.
        window: calls kept for the percentiles.
    """

    def __init__(self, backend: Policy, window: int = 200) -> None:
        self.backend = backend
        self._latencies_us = np.zeros(window)
        self._calls = 0

    def infer(self, observation: PolicyObservation) -> np.ndarray:
        start = time.perf_counter()
        chunk = self.backend.infer(observation)
        self._latencies_us[self._calls % self._latencies_us.size] = (time.perf_counter() - start) * 1e6
        self._calls += 1
        return chunk

    def reset(self) -> None:
        self.backend.reset()

    @property
    def calls(self) -> int:
        return self._calls

    def latency_us(self) -> dict[str, float]:
        """{"last", "p50", "p99"} of infer() in µs (NaN before the first call)."""
        recent = self._latencies_us[: min(self._calls, self._latencies_us.size)]
        if recent.size == 0:
            return {"last": math.nan, "p50": math.nan, "p99": math.nan}
        last = self._latencies_us[(self._calls - 1) % self._latencies_us.size]
        return {"last": float(last), "p50": float(np.percentile(recent, 50)), "p99": float(np.percentile(recent, 99))}


# ----- the scripted backend -----------------------------------------------------------------------
def measured_force(observation: PolicyObservation) -> float | None:
    """N, the force magnitude at the newest valid tick of the wrench history (None if none is valid)."""
    valid = np.flatnonzero(observation.wrench_mask)
    if valid.size == 0:
        return None
    return float(np.linalg.norm(observation.wrench_history[valid[-1], :3]))


class ScriptedBackend:
    """The force-aware scripted expert behind the policy interface (stands in for teleoperation).

    ``infer`` needs the privileged view (``observation.privileged``, decoded from
    ``/sim/expert_view``) and the sub-goal. Chunk: the expert's plan (``ScriptedExpert.plan``), the
    trajectory it means the TCP to follow from the measured pose, one row per row period, made again
    at every decision from that decision's state alone. The wrench columns are the wrench the sensor is
    expected to measure one step later, the same on every row: in contact (a measured force of
    at least ``contact_force_n`` on a sub-goal with force-regulated axes) the reaction to the
    sub-goal's setpoint on its force axes, ``-R_tcpᵀ R_task (S f_set)`` for force and torque (R_task:
    the trial's task-frame rotation that ``/task/subgoal`` carries; the
    setpoint is what the tool applies to the environment; the sensor reads what the environment
    applies to the tool; the moment of the contact force about the sensor is not modelled);
    zero in free space. It has no weights (a non-empty ``config.checkpoint`` is refused) and runs
    on the CPU whatever ``config.device`` says.

    Args:
        config: task (an unknown one raises KeyError naming the closest), horizon, contact threshold.
        fixture: the task's fixture (static info: spec, grasp geometry, latch groups); built from
            the task name when None (no sim needed).
        expert_config: waypoint geometry of the expert.
    """

    def __init__(self, config: BackendConfig, fixture: AssemblyFixture | None = None,
                 expert_config: ExpertConfig | None = None) -> None:
        if config.checkpoint:
            raise ValueError(f"BackendConfig.checkpoint = {config.checkpoint!r}: the scripted backend has no "
                             "weights; leave checkpoint empty")
        self.config = config
        self.fixture = fixture or make_fixture(config.task)
        expert_config = expert_config or ExpertConfig()
        if expert_config.horizon != config.horizon:
            expert_config = replace(expert_config, horizon=config.horizon)
        self.expert = ScriptedExpert(self.fixture, expert_config)

    def reset(self) -> None:
        """Nothing to forget: the expert's plan is a function of each observation alone."""

    def infer(self, observation: PolicyObservation) -> np.ndarray:
        view = observation.privileged
        if view is None:
            raise MissingInput("the scripted backend needs a fresh /sim/expert_view and TCP pose")
        if observation.subgoal is None:
            raise MissingInput("the scripted backend needs the sub-goal (/task/subgoal)")
        chunk = np.empty((self.config.horizon, CHUNK_WIDTH))
        chunk[:, :EXECUTABLE_COLUMNS] = self.expert.plan(view)
        chunk[:, EXECUTABLE_COLUMNS:] = self.expected_wrench(observation)
        return chunk

    def expected_wrench(self, observation: PolicyObservation) -> np.ndarray:
        """(6,) N, N·m in the tool frame: what the sensor should read one step later (see the class doc)."""
        goal = observation.subgoal
        force = measured_force(observation)
        if not goal.force_axes or force is None or force < self.config.contact_force_n:
            return np.zeros(6)
        to_tool = observation.privileged.tcp_pose[1].T @ observation.task_rotation
        applied = goal.selection * np.asarray(goal.force_setpoint)
        return -np.concatenate([to_tool @ applied[:3], to_tool @ applied[3:]])


# The entry point of the facet0.policy_backends group (setup.cfg).
SCRIPTED = BackendEntry(ScriptedBackend, privileged=True,
                        description="the force-aware scripted expert on the privileged /sim/expert_view")
