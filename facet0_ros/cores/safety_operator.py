"""safety_operator's chunk executor (no rclpy): rows, steps, events."""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np
import pinocchio as pin
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from facet0_ros.safety.safety_operator import SafetyEvent, SafetyOperator, SafetyOutput
from facet0_sim.robot import GRIPPER_MAX_WIDTH

NODE_NAME = "safety_operator"
STALL_PERIODS = 1.5  # decision periods without a chunk after which the timer steps the held chunk


class ChunkExecutor:
    """Row selection and one safety step per decision, without ROS.

    Args:
        safety: the safety operator S_task.
        row_period_s: s between chunk rows (the contract's 1/15 s).
        executable_columns: columns a target takes from a row (7).
        decision_period_s: s; when chunks stop arriving the held chunk is stepped at this period.
    """

    def __init__(self, safety: SafetyOperator, row_period_s: float, executable_columns: int,
                 decision_period_s: float) -> None:
        self.safety = safety
        self.row_period_s = row_period_s
        self.columns = executable_columns
        self.decision_period_s = decision_period_s
        self.expired_steps = 0
        self.steps = 0
        self.stopped = False
        self.withheld_chunks = 0
        self.max_switch_jump_m = 0.0  # the largest TCP target step between the old chunk's row and a new one's
        self._last_row: np.ndarray | None = None
        self.reset()

    def reset(self) -> None:
        """Forget the chunk and the safe reference (trial start): nothing stale is followed."""
        self.safety.reset()
        self._last_row = None
        self._chunk: np.ndarray | None = None
        self._stamp_s = math.nan
        self._last_step_s = -math.inf
        self._fresh = False

    def stop(self) -> None:
        """Protective stop: forget the held chunk; no target is issued until :meth:`release`."""
        self.stopped = True
        self.reset()

    def release(self) -> None:
        """Clear the protective stop. The reference is forgotten too: the next chunk is stepped from the
        measured state (where the arm holds), not from the last target before the stop."""
        self.stopped = False
        self.reset()

    def set_chunk(self, chunk: np.ndarray, stamp_s: float) -> bool:
        """A new valid chunk (H, 13) whose row 0 is due at ``stamp_s``; False (withheld, counted) while stopped."""
        if self.stopped:
            self.withheld_chunks += 1
            return False
        self._chunk = np.asarray(chunk, dtype=float)
        self._stamp_s = stamp_s
        self._last_step_s = -math.inf
        return True

    def row_due(self, now_s: float) -> int | None:
        """Index of the row due at ``now_s`` (rows before the stamp clamp to 0); None when none or expired."""
        if self._chunk is None:
            return None
        index = max(0, math.floor((now_s - self._stamp_s) / self.row_period_s + 1e-9))
        return index if index < self._chunk.shape[0] else None

    def due(self, now_s: float) -> bool:
        """A timer decision is due: no step for a decision period and a half, i.e. the chunk stream
        stalled and the held chunk's next row must be executed. A fresh chunk is stepped on arrival;
        a timer tick at the same instant must not step the old one too (twice the decision rate)."""
        periods = STALL_PERIODS if self._fresh else 1.0
        return now_s - self._last_step_s >= periods * self.decision_period_s * (1.0 - 1e-6)

    def step(self, now_s: float, state: np.ndarray, contact_critical: bool) -> SafetyOutput | None:
        """One safety step on the row due now; None when no chunk is held or it has expired.

        Args:
            now_s: s, the node clock.
            state: (7,) measured [x y z rx ry rz gripper] (m, rad, opening).
            contact_critical: the sub-goal in force is contact-critical (opens the spatial gate).
        """
        row = self.row_due(now_s)
        if row is None:
            if self._chunk is not None:
                self.expired_steps += 1
            return None
        self._fresh = self._last_step_s == -math.inf  # this is the step on the chunk's arrival
        self._last_step_s = now_s
        self.steps += 1
        target = self._chunk[row, : self.columns]
        if self._fresh and self._last_row is not None:
            self.max_switch_jump_m = max(self.max_switch_jump_m, float(np.linalg.norm(target[:3] - self._last_row[:3])))
        self._last_row = target
        return self.safety.step(target, state, contact_critical)

    @property
    def stamp_s(self) -> float:
        return self._stamp_s


def measured_state(position: Sequence[float], quaternion_xyzw: Sequence[float], gripper_width: float) -> np.ndarray:
    """(7,) [x y z rx ry rz gripper] from a TCP pose (m, quaternion [x y z w]) and the finger width (m)."""
    rotation = pin.Quaternion(np.asarray(quaternion_xyzw, dtype=float)).normalized()  # coeffs [x y z w]
    opening = min(max(gripper_width / GRIPPER_MAX_WIDTH, 0.0), 1.0)
    return np.concatenate([np.asarray(position, dtype=float), pin.log3(rotation.toRotationMatrix()), [opening]])


def events_to_msg(events: Sequence[SafetyEvent], stamp: Any) -> Any:
    """``/safety/events``: one DiagnosticStatus per intervention (name = kind; values field, requested, applied)."""
    msg = DiagnosticArray()
    msg.header.stamp = stamp
    for event in events:
        level = DiagnosticStatus.ERROR if event.kind.startswith("rejected") else DiagnosticStatus.WARN
        msg.status.append(DiagnosticStatus(level=level, name=event.kind, message=event.field, hardware_id=NODE_NAME,
                                           values=[KeyValue(key="field", value=event.field),
                                                   KeyValue(key="requested", value=repr(event.requested)),
                                                   KeyValue(key="applied", value=repr(event.applied))]))
    return msg
