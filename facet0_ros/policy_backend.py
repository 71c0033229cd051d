"""The policy interface (``infer(observation) -> chunk``, ``reset()``), the registry of backends by name, and the scripted backend.

A chunk is (H, 13) float64 rows ``[x y z rx ry rz gripper | fx fy fz tx ty tz]`` on the 15 Hz data
timeline (the contract's ``chunk_layout``): a 7-D Cartesian target (TCP position m and rotation
vector rad in the base frame, gripper opening fraction) and the wrench the F/T sensor is expected
to measure one step after it (N, N·m, the environment on the tool, in the tool frame: ``ft_sensor``
shares the TCP's axes). The nodes depend on :class:`PolicyBackend` only; a learned backend (torch)
registers a factory in :data:`BACKENDS` and is chosen by name from the node's params file.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

from facet0_ros.observation import DATA_RATE_HZ, PolicyObservation
from facet0_sim.expert import ExpertConfig, ScriptedExpert
from facet0_sim.fixtures import make_fixture
from facet0_sim.fixtures.assembly import AssemblyFixture
from facet0_sim.registry import Registry
from facet0_sim.tasks import TASKS

CHUNK_COLUMNS = 13
EXECUTABLE_COLUMNS = 7
HORIZON = 50


class PolicyBackend(Protocol):
    """A policy: one chunk per decision from the observation; ``reset()`` between trials."""

    def infer(self, observation: PolicyObservation) -> np.ndarray:
        """The (H, 13) action–wrench chunk for ``observation``; row 0 is due at its ``time_s``."""
        ...

    def reset(self) -> None:
        """Forget the trial (recurrent state, scripts)."""
        ...


class MissingInput(LookupError):
    """The observation lacks an input this backend needs; the node holds instead of faulting."""


@dataclass(frozen=True)
class BackendConfig:
    """What every backend is built from.

    Args:
        task: the task (facet0_sim.tasks.TASKS) the policy runs.
        horizon: H, rows per chunk, [1, 1000].
        row_period_s: s between chunk rows (the data timeline), (0, 1].
        contact_force_n: N, a measured force at or above this counts as contact, (0, 100].
        checkpoint: path of a learned backend's weights ("" for backends that have none).
    """

    task: str = "ram"
    horizon: int = HORIZON
    row_period_s: float = 1.0 / DATA_RATE_HZ
    contact_force_n: float = 1.0
    checkpoint: str = ""

    def __post_init__(self) -> None:
        try:
            TASKS.get(self.task)
        except KeyError as error:
            raise ValueError(f"BackendConfig.task: {error.args[0]}") from None
        if not 1 <= self.horizon <= 1000:
            raise ValueError(f"BackendConfig.horizon = {self.horizon}, allowed [1, 1000]")
        if not (math.isfinite(self.row_period_s) and 0.0 < self.row_period_s <= 1.0):
            raise ValueError(f"BackendConfig.row_period_s = {self.row_period_s} s, allowed (0, 1]")
        if not (math.isfinite(self.contact_force_n) and 0.0 < self.contact_force_n <= 100.0):
            raise ValueError(f"BackendConfig.contact_force_n = {self.contact_force_n} N, allowed (0, 100]")


@dataclass(frozen=True)
class BackendEntry:
    """A registered backend.

    Args:
        factory: config -> backend.
        privileged: the backend reads the sim's privileged ``/sim/expert_view`` (the node then
            subscribes it); a learned backend never does.
        description: one line for listings.
    """

    factory: Callable[[BackendConfig], PolicyBackend]
    privileged: bool = False
    description: str = ""


def check_chunk(chunk: np.ndarray, horizon: int) -> np.ndarray:
    """``chunk`` as (horizon, 13) float64 with finite values, else ValueError naming what is wrong."""
    array = np.asarray(chunk, dtype=np.float64)
    if array.shape != (horizon, CHUNK_COLUMNS):
        raise ValueError(f"chunk: shape {array.shape}, expected ({horizon}, {CHUNK_COLUMNS})")
    if not np.all(np.isfinite(array)):
        row, column = (int(i) for i in np.argwhere(~np.isfinite(array))[0])
        raise ValueError(f"chunk: non-finite value at row {row}, column {column}")
    return array


def advance_chunk(chunk: np.ndarray, rows: int) -> np.ndarray:
    """The chunk with its first ``rows`` rows (already elapsed) dropped and the last row repeated to keep H rows."""
    horizon = chunk.shape[0]
    if not 0 <= rows < horizon:
        raise ValueError(f"advance_chunk: rows = {rows}, allowed [0, {horizon - 1}]")
    return np.concatenate([chunk[rows:], np.repeat(chunk[-1:], rows, axis=0)])


def elapsed_rows(chunk_stamp_s: float, now_s: float, row_period_s: float) -> int:
    """Rows of a chunk stamped ``chunk_stamp_s`` whose due time has passed at ``now_s`` (>= 0)."""
    return max(0, math.floor((now_s - chunk_stamp_s) / row_period_s + 1e-6))


class TimedBackend:
    """A backend with its ``infer()`` latency measured (wall clock, µs) over a window of recent calls.

    Args:
        backend: the backend to wrap.
        window: calls kept for the percentiles.
    """

    def __init__(self, backend: PolicyBackend, window: int = 200) -> None:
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
    ``/sim/expert_view``) and the sub-goal. Chunk: row 0 is the expert's 7-D target (its
    ``act()``); the expert re-plans every decision and holds an absolute waypoint until it is
    reached, so rows 1..H-1 repeat that target. The wrench columns are the wrench the sensor is
    expected to measure one step later, the same on every row: in contact (a measured force of
    at least ``contact_force_n`` on a sub-goal with force-regulated axes) the reaction to the
    sub-goal's setpoint on its force axes, ``-R_tcpᵀ R_task (S f_set)`` for force and torque (R_task:
    the trial's task-frame rotation that ``/task/subgoal`` carries; the
    setpoint is what the tool applies to the environment; the sensor reads what the environment
    applies to the tool; the moment of the contact force about the sensor is not modelled);
    zero in free space.

    Args:
        config: task, horizon, contact threshold.
        fixture: the task's fixture (static info: spec, grasp geometry, latch groups); built from
            the task name when None (no sim needed).
        expert_config: waypoint geometry of the expert.
    """

    def __init__(self, config: BackendConfig, fixture: AssemblyFixture | None = None,
                 expert_config: ExpertConfig | None = None) -> None:
        self.config = config
        self.fixture = fixture or make_fixture(config.task)
        self.expert = ScriptedExpert(self.fixture, expert_config)
        self._chunk = np.zeros((config.horizon, CHUNK_COLUMNS))

    def reset(self) -> None:
        self.expert.reset()

    def infer(self, observation: PolicyObservation) -> np.ndarray:
        view = observation.privileged
        if view is None:
            raise MissingInput("the scripted backend needs a fresh /sim/expert_view and TCP pose")
        if observation.subgoal is None:
            raise MissingInput("the scripted backend needs the sub-goal (/task/subgoal)")
        target = self.expert.act(view)
        self._chunk[:, :EXECUTABLE_COLUMNS] = target
        self._chunk[:, EXECUTABLE_COLUMNS:] = self.expected_wrench(observation)
        return self._chunk.copy()

    def expected_wrench(self, observation: PolicyObservation) -> np.ndarray:
        """(6,) N, N·m in the tool frame: what the sensor should read one step later (see the class doc)."""
        command = observation.subgoal
        goal = command.subgoal
        force = measured_force(observation)
        if not goal.force_axes or force is None or force < self.config.contact_force_n:
            return np.zeros(6)
        to_tool = observation.privileged.tcp_pose[1].T @ command.task_rotation
        applied = goal.selection * np.asarray(goal.force_setpoint)
        return -np.concatenate([to_tool @ applied[:3], to_tool @ applied[3:]])


def _builtin_backends() -> Registry[BackendEntry]:
    registry: Registry[BackendEntry] = Registry("policy backend")
    registry.register("scripted", BackendEntry(
        ScriptedBackend, privileged=True,
        description="the force-aware scripted expert on the privileged /sim/expert_view"))
    return registry


BACKENDS: Registry[BackendEntry] = _builtin_backends()


def make_backend(name: str, config: BackendConfig) -> PolicyBackend:
    """The backend registered as ``name`` (a typo raises KeyError naming the closest name)."""
    return BACKENDS.get(name).factory(config)
