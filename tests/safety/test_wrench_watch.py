"""The safety operator's F/T watch: a wrench missing past the limit on a contact-critical sub-goal stops the cell."""
from __future__ import annotations

import math

import pytest

from facet0_ros.safety.wrench_watch import WrenchWatch


def test_a_wrench_missing_past_the_limit_stops_a_contact_critical_subgoal_only():
    watch, free = WrenchWatch(0.2), WrenchWatch(0.2)
    for k in range(100):  # 200 Hz for 0.5 s, checked on every pose as the node does
        for w, critical in ((watch, True), (free, False)):
            w.on_wrench(k * 0.005)
            assert w.check(k * 0.005, critical, "place") is None
    last = 99 * 0.005
    assert watch.check(last + 0.2, True, "place") is None  # at the limit: not yet
    assert free.check(last + 3.0, False, "hold") is None  # a free sub-goal goes on without a wrench
    loss = watch.check(last + 0.205, True, "place")
    assert loss is not None and loss.missing_s == pytest.approx(0.205) and loss.limit_s == 0.2
    assert loss.reason.startswith("ft_fault: /ft/wrench missing for 0.205 s") and "'place'" in loss.reason
    assert not watch.stream_back(last + 0.3)
    watch.on_wrench(last + 3.0)
    assert watch.stream_back(last + 3.0) and watch.check(last + 3.1, True, "place") is None


def test_the_count_starts_when_a_contact_critical_subgoal_or_a_trial_begins_and_the_limit_must_be_positive():
    watch = WrenchWatch(0.2)
    assert watch.missing_s(5.0) == math.inf and not watch.stream_back(5.0)
    assert watch.check(5.0, False, "pick") is None
    assert watch.check(5.1, True, "press") is None  # no wrench yet: the stream has 0.2 s from here
    assert watch.check(5.3, True, "press") is None
    loss = watch.check(5.31, True, "press")
    assert loss is not None and loss.missing_s == pytest.approx(0.21)
    watch.on_wrench(6.0)
    watch.arm(10.0)  # a new trial: a stream that restarts at the reset has 0.2 s again
    assert watch.check(10.15, True, "press") is None and watch.check(10.25, True, "press") is not None
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError, match="limit_s"):
            WrenchWatch(bad)
