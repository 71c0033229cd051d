"""The safety operator's F/T watch: a wrench missing too long on a contact-critical sub-goal raises the protective
stop (pure core, no rclpy).

The hybrid controller holds its force axes once the wrench is older than its ``wrench_timeout_s``; the watch is
the next line: a contact-critical sub-goal cannot go on without a measured contact force, so once no usable wrench
has arrived for longer than ``limit_s`` there, the cell stops (hold, chunks withheld) and the trial ends as
``ft_fault``. The time counts from the later of the last usable wrench and the moment the watch was armed
(a contact-critical sub-goal or a trial began): a stream that has not started yet, or restarts at a reset, has
``limit_s`` to deliver. The stop may be reset only once the stream is back.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

_TOLERANCE_S = 1e-9  # a clock summed from control periods reaches the limit to within rounding


@dataclass(frozen=True)
class WrenchLoss:
    """A protective stop the watch raises: how long the wrench had been missing, and the limit it passed.

    Args:
        missing_s: s since the last usable wrench (inf when none ever arrived).
        limit_s: s, the watch's limit.
        subgoal: the verb of the contact-critical sub-goal in force.
    """

    missing_s: float
    limit_s: float
    subgoal: str

    @property
    def reason(self) -> str:
        """The stop state's message: ``ft_fault: ...`` naming the cause."""
        return (f"ft_fault: /ft/wrench missing for {self.missing_s:.3f} s (> ft_loss_stop_s {self.limit_s:g} s) "
                f"during the contact-critical sub-goal {self.subgoal!r}")


class WrenchWatch:
    """Time since the last usable wrench, against a limit, on the sub-goals that need one.

    Args:
        limit_s: s, a wrench missing longer than this on a contact-critical sub-goal raises a stop.
    """

    def __init__(self, limit_s: float) -> None:
        if not (math.isfinite(limit_s) and limit_s > 0.0):
            raise ValueError(f"WrenchWatch.limit_s = {limit_s!r} s must be > 0")
        self.limit_s = limit_s
        self._last_s = -math.inf
        self._armed_s = -math.inf
        self._critical = False

    def on_wrench(self, now_s: float) -> None:
        """A usable wrench arrived at ``now_s`` (the driver publishes nothing for a NaN, saturated or stale one)."""
        self._last_s = now_s

    def arm(self, now_s: float) -> None:
        """Count from ``now_s`` (a trial starts): the stream has ``limit_s`` from now to deliver."""
        self._armed_s = now_s

    def missing_s(self, now_s: float) -> float:
        """s since the last usable wrench or the arming, whichever came later; inf before both."""
        return now_s - max(self._last_s, self._armed_s)

    def stream_back(self, now_s: float) -> bool:
        """The stream delivers again: a usable wrench within the last ``limit_s``."""
        return now_s - self._last_s <= self.limit_s + _TOLERANCE_S

    def check(self, now_s: float, contact_critical: bool, subgoal: str = "") -> WrenchLoss | None:
        """The stop to raise at ``now_s``, or None: the sub-goal in force is contact-critical and the wrench has
        been missing longer than ``limit_s`` (a contact-critical sub-goal coming in force arms the watch)."""
        if contact_critical and not self._critical:
            self.arm(now_s)
        self._critical = contact_critical
        missing = self.missing_s(now_s)
        if not contact_critical or missing <= self.limit_s + _TOLERANCE_S:
            return None
        return WrenchLoss(missing, self.limit_s, subgoal)
