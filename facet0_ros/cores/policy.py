"""The policy nodes' shared core (no rclpy): observation config, decisions, slots."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from facet0_policy.interface import (
    BackendEntry,
    BackendRegistry,
    MissingInput,
    Policy,
    PolicyObservation,
    check_chunk,
)
from facet0_ros.config.policy import PolicyNodeConfig
from facet0_ros.observation import (
    ObservationAssembler,
    ObservationConfig,
)
from facet0_ros.policy_backend import TimedBackend
from msg_schemas.contract import load_contract


def observation_config(config: PolicyNodeConfig, image_max_age_s: float = 1.0) -> ObservationConfig:
    """How a policy node assembles its observation from ``config``."""
    return ObservationConfig(wrench_history_length=config.wrench_history_length,
                             wrench_max_gap_s=config.wrench_max_gap_s, image_max_age_s=image_max_age_s,
                             state_max_age_s=config.state_max_age_s,
                             expert_view_max_age_s=config.expert_view_max_age_s,
                             data_rate_hz=1.0 / load_contract().chunk_layout.row_period_s)


@dataclass(frozen=True)
class PolicyDecision:
    """One decision of a policy node.

    Args:
        chunk: (H, 13) the chunk to publish, None when the node holds.
        stamp_s: s, the due time of row 0 (the header stamp).
        mode: "infer" (coarse), "refine" or "pass_through" (refinement), "hold", or "execute" (no new chunk:
            the one in force runs on, within the coarse policy's execution horizon; not a hold).
        reason: why the node holds or executes ("" otherwise).
    """

    chunk: np.ndarray | None
    stamp_s: float
    mode: str
    reason: str = ""

    @property
    def holds(self) -> bool:
        """No chunk because an input or the backend is missing (an "execute" decision is not a hold)."""
        return self.chunk is None and self.mode != EXECUTE


EXECUTE = "execute"


def hold(observation: PolicyObservation, reason: str) -> PolicyDecision:
    return PolicyDecision(None, observation.time_s, "hold", reason)


def infer_or_hold(backend: Policy, observation: PolicyObservation, horizon: int, mode: str
                  ) -> PolicyDecision:
    """The backend's chunk stamped at the decision time; a hold if the backend lacks an input."""
    try:
        chunk = backend.infer(observation)
    except MissingInput as missing:
        return hold(observation, str(missing))
    return PolicyDecision(check_chunk(chunk, horizon), observation.time_s, mode)


@dataclass(frozen=True)
class PolicyParts:
    """What a policy node runs, built from its config: the backend (timed), the assembler, the core.

    The ROS node and the plain-Python loop (:mod:`facet0_ros.cell_loop`) build them with
    :func:`build_policy`, so both run the same backend, observation path and core.
    """

    entry: BackendEntry
    backend: TimedBackend
    assembler: ObservationAssembler
    core: Any


def observed_views(entry: BackendEntry | None, views: tuple[str, ...]) -> tuple[str, ...]:
    """The camera views a policy node assembles for its backend: ``views``, or none for one that reads no frames
    (``BackendEntry.cameras``: the node then subscribes no camera and never holds on a stale one)."""
    return tuple(views) if entry is None or entry.cameras else ()


def build_policy(config: Any, backends: BackendRegistry, make_core: Callable[[Any, Policy], Any],
                 observation: ObservationConfig) -> PolicyParts:
    """The backend named by ``config.backend`` (KeyError naming the closest), its assembler and the core."""
    entry = backends.get(config.backend)
    observation = dataclasses.replace(observation, views=observed_views(entry, observation.views))
    backend = TimedBackend(backends.make(config.backend, config.backend_config()))
    return PolicyParts(entry, backend, ObservationAssembler(observation, privileged=entry.privileged),
                       make_core(config, backend))
