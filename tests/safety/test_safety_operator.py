"""The safety operator: workspace box, per-step limits, rotation canonicalisation, rejection, gate, events."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from facet0_ros.safety.safety_operator import EVENT_KINDS, SafetyConfig, SafetyOperator

DOWN = np.array([np.pi, 0.0, 0.0])  # TCP z pointing down: rotation of pi about base x
HOME = np.array([0.5, 0.0, 0.3, *DOWN, 1.0])
KEEP_OUT = dict(keep_out_min=(0.4, -0.1, 0.0), keep_out_max=(0.6, 0.1, 0.15))


def kinds(output) -> list[str]:
    return [e.kind for e in output.events]


def rotation_angle(rotvec_a: np.ndarray, rotvec_b: np.ndarray) -> float:
    return float(np.linalg.norm(pin.log3(pin.exp3(rotvec_a).T @ pin.exp3(rotvec_b))))


def walk(operator: SafetyOperator, target: np.ndarray, steps: int, contact_critical: bool = False) -> np.ndarray:
    """Feed the same request ``steps`` times; returns the (steps, 7) applied targets."""
    return np.array([operator.step(target, HOME, contact_critical).target for _ in range(steps)])


@pytest.mark.parametrize("field, value", [
    ("workspace_min", (0.0, 0.0)), ("max_step_translation", 0.0), ("max_step_rotation", 1.0),
    ("keep_out_min", (0.4, -0.1, 0.0)),
])
def test_config_rejects_bad_values_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        SafetyConfig(**{field: value})


def test_config_rejects_inverted_workspace_and_keep_out_above_the_box():
    with pytest.raises(ValueError, match="workspace_max"):
        SafetyConfig(workspace_min=(0.5, 0.0, 0.0), workspace_max=(0.4, 0.5, 0.5))
    with pytest.raises(ValueError, match="keep_out_max z"):
        SafetyConfig(keep_out_min=(0.4, -0.1, 0.0), keep_out_max=(0.6, 0.1, 0.7))


def test_target_inside_limits_passes_unchanged_without_events():
    operator = SafetyOperator(SafetyConfig())
    target = HOME + np.array([0.004, -0.003, 0.002, 0.0, 0.0, 0.0, -0.5])
    out = operator.step(target, HOME)
    np.testing.assert_allclose(out.target, target, atol=1e-12)
    assert out.events == ()


def test_position_is_clipped_to_the_workspace_box_with_one_event_per_axis():
    config = SafetyConfig()
    operator = SafetyOperator(config)
    far = np.array([1.5, -2.0, 0.3, *DOWN, 1.0])  # beyond x max and y min
    applied = walk(operator, far, 200)
    np.testing.assert_allclose(applied[-1, :3], [config.workspace_max[0], config.workspace_min[1], 0.3], atol=1e-12)
    assert np.all(applied[:, :3] <= np.array(config.workspace_max) + 1e-12)
    assert np.all(applied[:, :3] >= np.array(config.workspace_min) - 1e-12)
    clips = [e for e in operator.step(far, HOME).events if e.kind == "workspace_clip"]
    assert [(e.field, e.requested, e.applied) for e in clips] == [("x", 1.5, config.workspace_max[0]),
                                                                  ("y", -2.0, config.workspace_min[1])]


def test_translation_per_step_is_limited_and_converges():
    config = SafetyConfig(max_step_translation=0.005)
    operator = SafetyOperator(config)
    goal = HOME + np.array([0.1, 0.05, -0.1, 0, 0, 0, 0])
    applied = walk(operator, goal, 40)
    steps = np.linalg.norm(np.diff(np.vstack([HOME, applied])[:, :3], axis=0), axis=1)
    assert steps.max() <= 0.005 + 1e-12
    np.testing.assert_allclose(applied[-1, :3], goal[:3], atol=1e-12)
    first = operator.__class__(config).step(goal, HOME)
    event = next(e for e in first.events if e.kind == "translation_limit")
    assert event.requested == pytest.approx(np.linalg.norm(goal[:3] - HOME[:3])) and event.applied == 0.005


def test_rotation_per_step_is_limited_along_the_shortest_path():
    config = SafetyConfig(max_step_rotation=0.05)
    operator = SafetyOperator(config)
    goal_rotvec = pin.log3(pin.exp3(DOWN) @ pin.exp3(np.array([0.0, 0.0, 0.6])))  # 0.6 rad about tool z
    goal = np.array([*HOME[:3], *goal_rotvec, 1.0])
    applied = walk(operator, goal, 20)
    chain = np.vstack([HOME, applied])
    angles = [rotation_angle(a[3:6], b[3:6]) for a, b in zip(chain[:-1], chain[1:])]
    assert max(angles) <= 0.05 + 1e-9
    assert rotation_angle(applied[-1, 3:6], goal_rotvec) < 1e-9
    assert rotation_angle(applied[5, 3:6], goal_rotvec) == pytest.approx(0.6 - 6 * 0.05, abs=1e-9)


def test_rotation_is_canonicalised_to_angle_at_most_pi():
    operator = SafetyOperator(SafetyConfig(max_step_rotation=0.5))
    start = np.array([*HOME[:3], 0.0, 0.0, 2.9, 1.0])
    operator.step(start, start)
    wrapped = np.array([*HOME[:3], 0.0, 0.0, 3.38, 1.0])  # angle > pi
    out = operator.step(wrapped, start)
    assert np.linalg.norm(out.target[3:6]) <= np.pi
    np.testing.assert_allclose(out.target[3:6], [0.0, 0.0, 3.38 - 2 * np.pi], atol=1e-9)
    assert "rotation_canonicalised" in kinds(out)


def test_rotation_at_pi_keeps_the_previous_hemisphere():
    operator = SafetyOperator(SafetyConfig())
    operator.step(HOME, HOME)
    flipped = HOME.copy()
    flipped[3:6] = -DOWN  # the same rotation written in the other hemisphere
    out = operator.step(flipped, HOME)
    np.testing.assert_allclose(out.target[3:6], DOWN, atol=1e-12)
    assert kinds(out) == []  # the same rotation: a rewritten vector is no intervention


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nonfinite_target_holds_the_previous_safe_target(bad):
    operator = SafetyOperator(SafetyConfig())
    good = operator.step(HOME + np.array([0.003, 0, 0, 0, 0, 0, -1]), HOME).target
    request = good.copy()
    request[4] = bad
    out = operator.step(request, HOME)
    np.testing.assert_array_equal(out.target, good)
    assert out.held and kinds(out) == ["rejected_nonfinite"] and out.events[0].field == "ry"


@pytest.mark.parametrize("length", [0, 6, 8, 13])
def test_wrong_length_target_holds_the_previous_safe_target(length):
    operator = SafetyOperator(SafetyConfig())
    good = operator.step(HOME, HOME).target
    out = operator.step(np.zeros(length), HOME)
    np.testing.assert_array_equal(out.target, good)
    assert out.held and kinds(out) == ["rejected_length"] and out.events[0].requested == length


def test_rejection_before_any_target_holds_the_measured_state():
    operator = SafetyOperator(SafetyConfig())
    measured = HOME + np.array([0.01, 0.02, 0.0, 0, 0, 0, -0.6])
    out = operator.step(np.full(7, np.nan), measured)
    np.testing.assert_allclose(out.target, measured, atol=1e-12)


def test_gripper_is_passed_through_and_clipped_to_unit_range():
    operator = SafetyOperator(SafetyConfig())
    for opening in (0.0, 0.37, 1.0):
        assert operator.step(np.array([*HOME[:6], opening]), HOME).target[6] == opening
    out = operator.step(np.array([*HOME[:6], 1.7]), HOME)
    assert out.target[6] == 1.0 and kinds(out) == ["gripper_clip"]
    assert operator.step(np.array([*HOME[:6], -0.2]), HOME).target[6] == 0.0


def test_every_event_kind_is_declared_and_each_intervention_reports_one():
    operator = SafetyOperator(SafetyConfig(**KEEP_OUT))
    request = np.array([0.95, 0.0, 0.05, 0.0, 0.0, 3.5, 1.4])  # x clip, rotation wrap, gripper clip
    out = operator.step(request, HOME)
    assert set(kinds(out)) <= set(EVENT_KINDS)
    assert {"workspace_clip", "rotation_canonicalised", "translation_limit", "rotation_limit", "gripper_clip"} <= set(
        kinds(out)
    )


def test_reset_clears_the_reference():
    operator = SafetyOperator(SafetyConfig(max_step_translation=0.01))
    walk(operator, HOME + np.array([0.05, 0, 0, 0, 0, 0, 0]), 10)
    operator.reset()
    assert operator.previous_target is None
    elsewhere = HOME + np.array([0.0, 0.2, 0.0, 0, 0, 0, 0])
    out = operator.step(elsewhere, elsewhere)  # starts from the measured state, not the stale target
    np.testing.assert_allclose(out.target, elsewhere, atol=1e-12)


def test_free_space_target_into_the_keep_out_is_raised_to_its_top():
    operator = SafetyOperator(SafetyConfig(**KEEP_OUT))
    start = np.array([0.5, 0.0, 0.2, *DOWN, 1.0])
    operator.step(start, start)
    into_slot = np.array([0.5, 0.0, 0.05, *DOWN, 1.0])
    applied = walk(operator, into_slot, 30)
    assert applied[:, 2].min() == pytest.approx(0.15)
    assert "spatial_gate" in kinds(operator.step(into_slot, start))


def test_contact_critical_target_may_enter_the_keep_out():
    operator = SafetyOperator(SafetyConfig(**KEEP_OUT))
    start = np.array([0.5, 0.0, 0.2, *DOWN, 1.0])
    operator.step(start, start)
    applied = walk(operator, np.array([0.5, 0.0, 0.05, *DOWN, 1.0]), 30, contact_critical=True)
    assert applied[-1, 2] == pytest.approx(0.05)


def test_free_space_path_goes_over_the_keep_out_never_through_it():
    config = SafetyConfig(**KEEP_OUT)
    operator = SafetyOperator(config)
    beside = np.array([0.3, 0.0, 0.05, *DOWN, 1.0])
    operator.step(beside, beside)
    other_side = np.array([0.7, 0.0, 0.05, *DOWN, 1.0])
    applied = walk(operator, other_side, 200)
    inside = [operator._inside_keep_out(p[:3]) for p in applied]
    assert not any(inside)
    assert applied[:, 2].max() >= 0.15 - 1e-12  # it climbed over
    np.testing.assert_allclose(applied[-1, :3], other_side[:3], atol=1e-12)
    steps = np.linalg.norm(np.diff(applied[:, :3], axis=0), axis=1)
    assert steps.max() <= config.max_step_translation + 1e-12


def test_free_space_step_from_inside_the_keep_out_leaves_vertically():
    operator = SafetyOperator(SafetyConfig(**KEEP_OUT))
    seated = np.array([0.5, 0.02, 0.06, *DOWN, 0.0])  # a contact-critical sub-goal ended in the slot
    operator.step(seated, seated, contact_critical=True)
    feeder = np.array([0.45, -0.25, 0.1, *DOWN, 0.0])
    applied = walk(operator, feeder, 200)
    leaving = applied[: int(np.argmax(applied[:, 2] >= 0.15)) + 1]
    assert len(leaving) == 9  # 0.06 -> 0.15 m at 0.01 m per step
    np.testing.assert_allclose(leaving[:, :2], np.tile(seated[:2], (len(leaving), 1)), atol=1e-12)
    np.testing.assert_allclose(applied[-1, :3], feeder[:3], atol=1e-12)
