"""refinement_expert's core (no rclpy): the coarse chunk refined."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from facet0_policy.interface import (
    BackendEntry,
    Policy,
    PolicyObservation,
    advance_chunk,
    elapsed_rows,
)
from facet0_ros.config.refinement_expert import RefinementConfig
from facet0_ros.cores.policy import PolicyDecision, hold, infer_or_hold
from msg_schemas.contract import load_contract

REFINEMENT_VIEW = "wrist"  # the view the refinement node subscribes (a learned refinement encodes it itself)


def refinement_views(entry: BackendEntry | None) -> tuple[str, ...]:
    """The camera views the refinement slot subscribes for its backend: the wrist view and those it declares (none
    for a backend that reads no frames)."""
    if entry is not None and not entry.cameras:
        return ()
    return tuple(dict.fromkeys((REFINEMENT_VIEW, *(entry.views if entry is not None else ()))))


@dataclass(frozen=True)
class StampedChunk:
    """A received chunk: (H, 13) rows and the due time of row 0, s."""

    stamp_s: float
    chunk: np.ndarray


class RefinementCore:
    """The refinement expert's rules, without ROS.

    Args:
        config: the node settings.
        backend: the refinement policy.
        row_period_s: s between chunk rows (the contract's).
    """

    def __init__(self, config: RefinementConfig, backend: Policy,
                 row_period_s: float | None = None) -> None:
        self.config = config
        self.backend = backend
        self.row_period_s = row_period_s or load_contract().chunk_layout.row_period_s

    def reset(self) -> None:
        """A new trial: nothing to forget (every decision reads only its observation and the coarse chunk)."""

    def advanced(self, coarse: StampedChunk | None, now_s: float) -> StampedChunk | None:
        """The coarse chunk with its elapsed rows dropped, re-stamped; None if missing or stale."""
        if coarse is None or now_s - coarse.stamp_s > self.config.coarse_max_age_s:
            return None
        rows = elapsed_rows(coarse.stamp_s, now_s, self.row_period_s)
        if rows >= coarse.chunk.shape[0]:
            return None
        return StampedChunk(coarse.stamp_s + rows * self.row_period_s, advance_chunk(coarse.chunk, rows))

    def step(self, observation: PolicyObservation, coarse: StampedChunk | None) -> PolicyDecision:
        """Refine on a contact-critical sub-goal, else pass the coarse chunk through; hold on stale inputs."""
        if observation.subgoal is None:
            return hold(observation, "no sub-goal yet")
        current = self.advanced(coarse, observation.time_s)
        if observation.subgoal.contact_critical:
            return self._refine(observation, current)
        if current is None:
            return hold(observation, f"coarse chunk missing or older than {self.config.coarse_max_age_s} s")
        return PolicyDecision(current.chunk, current.stamp_s, "pass_through")

    def _refine(self, observation: PolicyObservation, current: StampedChunk | None) -> PolicyDecision:
        if not observation.state_valid:
            return hold(observation, f"kinematic state stale (> {self.config.state_max_age_s} s) or missing")
        if not observation.wrench_mask[-1]:
            return hold(observation, f"wrench stale (no sample within {self.config.wrench_max_gap_s} s of the "
                                     "latest tick)")
        refined_input = dataclasses.replace(observation, coarse_chunk=current.chunk if current else None)
        decision = infer_or_hold(self.backend, refined_input, self.config.horizon, "refine")
        if decision.chunk is None or current is None:
            return decision
        # a refined chunk keeps the rows of the coarse chunk it refines: its row 0 is due when theirs is
        return dataclasses.replace(decision, stamp_s=current.stamp_s)
