"""The safety operator's F/T watch: a wrench missing past the limit on a contact-critical sub-goal stops the cell."""
from __future__ import annotations

import math

import pytest

from facet0_ros.safety.wrench_watch import WrenchWatch


def test_a_wrench_missing_past_the_limit_stops_a_contact_critical_subgoal_only():
    watch = WrenchWatch(0.2)
    for k in range(100):  # 200 Hz for 0.5 s
        watch.on_wrench(k * 0.005)
    last = 99 * 0.005
    assert watch.check(last + 0.2, True, "place") is None  # at the limit: not yet
    assert watch.check(last + 3.0, False, "hold") is None  # a free sub-goal goes on without a wrench
    loss = watch.check(last + 0.205, True, "place")
    assert loss is not None and loss.missing_s == pytest.approx(0.205) and loss.limit_s == 0.2
    assert loss.reason.startswith("ft_fault: /ft/wrench missing for 0.205 s") and "'place'" in loss.reason
    assert not watch.stream_back(last + 0.3)
    watch.on_wrench(last + 3.0)
    assert watch.stream_back(last + 3.0) and watch.check(last + 3.1, True, "place") is None


def test_no_wrench_ever_is_missing_and_the_limit_must_be_positive():
    watch = WrenchWatch(0.2)
    assert watch.missing_s(5.0) == math.inf and watch.check(5.0, True, "press") is not None
    assert not watch.stream_back(5.0)
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError, match="limit_s"):
            WrenchWatch(bad)
