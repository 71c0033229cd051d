"""Demonstration and rollout marks: ``/demo/perturbation`` and ``/demo/intervention`` (diagnostic_msgs/
DiagnosticStatus, event).

A recovery demonstration (``facet0 demos record --perturb P``) offsets the executed target for a
bounded window; the mark says which targets were perturbed so that a dataset masks them out of the
action target and keeps the recovery that follows. Layout in ``msg_schemas/topics.yaml``: name
``perturbation``, hardware_id ``demos``, message the sub-goal verb it was applied in, values
``start_s`` and ``end_s`` (the cell's clock, the same clock as every header stamp and log time; a
target applied at t with start_s <= t < end_s is perturbed), ``offset`` (six floats: x y z m, rx ry
rz rad, added to each target before the safety operator bounds it) and ``subgoal_index``.

An intervention (``facet0 rollouts collect --intervene``) is a segment of a policy rollout in which the
supervisor (the scripted expert standing in for a person) drove the arm: name ``intervention``, hardware_id
``rollouts``, message the sub-goal verb, values ``start_s``, ``end_s`` (the cell's clock; a target applied at
t with start_s <= t < end_s is the supervisor's), ``subgoal_index`` and ``reason`` (the envelope it left).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from msg_schemas.wire.fields import (
    StatusFields,
    format_value,
    parse_float,
    parse_floats,
    parse_int,
    require,
    status_values,
)

PERTURBATION = "/demo/perturbation"
PERTURBATION_NAME = "perturbation"
INTERVENTION = "/demo/intervention"
INTERVENTION_NAME = "intervention"
INTERVENTION_REASONS = ("stalled", "off_axis_force", "lateral_error")


@dataclass(frozen=True)
class Perturbation:
    """One perturbation window of a recovery demonstration.

    Args:
        start_s: s, the first instant a target is perturbed.
        end_s: s, the instant the perturbation ends (exclusive), > start_s.
        offset: (6,) [x y z m, rx ry rz rad] added to every target applied in the window.
        subgoal_index: the sub-goal in force when it started.
        verb: that sub-goal's verb.
    """

    start_s: float
    end_s: float
    offset: tuple[float, float, float, float, float, float]
    subgoal_index: int
    verb: str

    def __post_init__(self) -> None:
        if not (np.isfinite(self.start_s) and np.isfinite(self.end_s) and self.end_s > self.start_s):
            raise ValueError(f"Perturbation: window [{self.start_s}, {self.end_s}) must be finite and non-empty")
        if len(self.offset) != 6 or not np.all(np.isfinite(self.offset)):
            raise ValueError(f"Perturbation.offset = {self.offset!r} must be 6 finite numbers (m, rad)")

    def covers(self, time_s: float | np.ndarray) -> bool | np.ndarray:
        """Whether a target applied at ``time_s`` is perturbed."""
        return (self.start_s <= time_s) & (time_s < self.end_s)


def encode_perturbation(mark: Perturbation) -> StatusFields:
    """``/demo/perturbation``: one message when a window starts (its end is known then)."""
    values = {"start_s": format_value(float(mark.start_s)), "end_s": format_value(float(mark.end_s)),
              "offset": format_value(np.asarray(mark.offset, dtype=float)),
              "subgoal_index": format_value(int(mark.subgoal_index))}
    return StatusFields(PERTURBATION_NAME, mark.verb, "demos", values)


def decode_perturbation(msg: Any) -> Perturbation:
    """Decode ``/demo/perturbation``; ValueError naming the bad value."""
    if msg.name != PERTURBATION_NAME:
        raise ValueError(f"{PERTURBATION}: name {msg.name!r}, expected {PERTURBATION_NAME!r}")
    values = status_values(msg)
    offset = parse_floats(require(values, "offset", PERTURBATION), 6, "offset")
    return Perturbation(start_s=parse_float(require(values, "start_s", PERTURBATION), "start_s"),
                        end_s=parse_float(require(values, "end_s", PERTURBATION), "end_s"),
                        offset=tuple(float(v) for v in offset),
                        subgoal_index=parse_int(require(values, "subgoal_index", PERTURBATION), "subgoal_index"),
                        verb=msg.message)


@dataclass(frozen=True)
class Intervention:
    """One segment of a rollout in which the supervisor drove the arm.

    Args:
        start_s: s, the first instant the supervisor's targets are applied.
        end_s: s, the instant it handed back (exclusive), > start_s.
        subgoal_index: the sub-goal in force when it took over.
        verb: that sub-goal's verb.
        reason: the envelope the rollout left, one of INTERVENTION_REASONS.
    """

    start_s: float
    end_s: float
    subgoal_index: int
    verb: str
    reason: str

    def __post_init__(self) -> None:
        if not (np.isfinite(self.start_s) and np.isfinite(self.end_s) and self.end_s > self.start_s):
            raise ValueError(f"Intervention: segment [{self.start_s}, {self.end_s}) must be finite and non-empty")
        if self.reason not in INTERVENTION_REASONS:
            raise ValueError(f"Intervention.reason = {self.reason!r}, allowed {INTERVENTION_REASONS}")

    def covers(self, time_s: float | np.ndarray) -> bool | np.ndarray:
        """Whether a target applied at ``time_s`` is the supervisor's."""
        return (self.start_s <= time_s) & (time_s < self.end_s)


def encode_intervention(mark: Intervention) -> StatusFields:
    """``/demo/intervention``: one message when the supervisor hands back (or the trial ends under it)."""
    values = {"start_s": format_value(float(mark.start_s)), "end_s": format_value(float(mark.end_s)),
              "subgoal_index": format_value(int(mark.subgoal_index)), "reason": mark.reason}
    return StatusFields(INTERVENTION_NAME, mark.verb, "rollouts", values)


def decode_intervention(msg: Any) -> Intervention:
    """Decode ``/demo/intervention``; ValueError naming the bad value."""
    if msg.name != INTERVENTION_NAME:
        raise ValueError(f"{INTERVENTION}: name {msg.name!r}, expected {INTERVENTION_NAME!r}")
    values = status_values(msg)
    return Intervention(start_s=parse_float(require(values, "start_s", INTERVENTION), "start_s"),
                        end_s=parse_float(require(values, "end_s", INTERVENTION), "end_s"),
                        subgoal_index=parse_int(require(values, "subgoal_index", INTERVENTION), "subgoal_index"),
                        verb=msg.message, reason=require(values, "reason", INTERVENTION))


def encode_mark(mark: Perturbation | Intervention) -> tuple[str, StatusFields]:
    """(topic, fields) of a demonstration's or rollout's mark."""
    if isinstance(mark, Intervention):
        return INTERVENTION, encode_intervention(mark)
    return PERTURBATION, encode_perturbation(mark)
