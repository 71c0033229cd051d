"""Rollouts with interventions: the envelope, the supervisor's take-over and hand-back, the marks, the bags."""
from __future__ import annotations

import dataclasses
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from facet0_policy.data.bag import read_episode
from facet0_policy.data.config import SampleConfig
from facet0_policy.data.sampling import cut_episode
from facet0_policy.interface import VIEWS, PolicyObservation, exp3
from facet0_policy.refine.credit import CreditConfig
from facet0_policy.refine.labels import label_episode
from facet0_policy.refine.reward import RewardConfig
from facet0_ros.bag import BagReader
from facet0_ros.demos.intervention import (
    InterventionConfig,
    InterventionSupervisor,
    breach,
    lateral_error_near_entrance,
    off_axis_force,
)
from facet0_ros.demos.record import EpisodeOutcome
from facet0_ros.plumbing.messages import to_msg
from facet0_sim.tasks import TASKS
from msg_schemas.share import params_dir
from msg_schemas.wire import Intervention, decode_intervention, encode_intervention

RAM = TASKS.get("ram")
CONFIG = InterventionConfig(stall_s={g.verb: 5.0 for g in RAM.subgoals}, off_axis_fraction=0.5,
                            lateral_error_m=0.0015, near_entrance_m=0.003, near_axis_m=0.02, recover_s=1.0)


def _observation(time_s: float, index: int, force_tcp=(0.0, 0.0, 0.0), tcp_rotvec=(0.0, 0.0, 0.0),
                 view=None) -> PolicyObservation:
    wrench = np.zeros((10, 6))
    wrench[-1, :3] = force_tcp
    state = np.zeros(7)
    state[3:6] = tcp_rotvec
    return PolicyObservation(
        time_s=time_s, images={}, image_age_s={v: 0.0 for v in VIEWS}, image_mask=np.ones(3, bool), instruction="",
        subgoal=RAM.subgoals[index] if index < len(RAM.subgoals) else None, subgoal_index=index,
        task_rotation=np.eye(3), kinematic_state=state, state_valid=True, wrench_ticks_s=np.zeros(10),
        wrench_history=wrench, wrench_mask=np.ones(10, bool), privileged=view)


def _view(lateral_m: float, above_entrance_m: float, held: bool = True) -> SimpleNamespace:
    """A privileged view with the slot at the origin (z into it), the seat 20 mm deep."""
    goal = np.array([0.0, 0.0, 0.02])
    part = goal + np.array([lateral_m, 0.0, -(0.02 + above_entrance_m)])
    return SimpleNamespace(part_held=held, slot_frame=(np.zeros(3), np.eye(3)), part_goal_pose=(goal, np.eye(3)),
                           part_pose=(part, np.eye(3)))


def test_the_off_axis_force_is_the_wrist_force_across_the_task_frames_z_axis() -> None:
    # the tool turned 90 degrees about x: its y axis is the base's z, so a force along tool y is on-axis
    turned = (np.pi / 2, 0.0, 0.0)
    assert off_axis_force(_observation(0.0, 0, (0.0, 30.0, 0.0), turned)) == pytest.approx(0.0, abs=1e-9)
    assert off_axis_force(_observation(0.0, 0, (0.0, 0.0, 30.0), turned)) == pytest.approx(30.0)
    assert np.allclose(exp3(np.array(turned)) @ [0.0, 1.0, 0.0], [0.0, 0.0, 1.0])


def test_the_envelope_breaks_on_a_stall_a_force_across_the_axis_or_a_part_off_axis_at_the_entrance() -> None:
    align = [g.verb for g in RAM.subgoals].index("align")
    assert breach(_observation(0.0, 0), CONFIG, 4.9) is None
    assert breach(_observation(0.0, 0), CONFIG, 5.1) == "stalled"
    f_max = RAM.subgoals[align].f_max
    assert breach(_observation(0.0, align, (0.6 * f_max, 0.0, 0.0)), CONFIG, 1.0) == "off_axis_force"
    assert breach(_observation(0.0, align, (0.0, 0.0, 0.9 * f_max)), CONFIG, 1.0) is None  # along the axis
    assert breach(_observation(0.0, align, view=_view(0.002, 0.001)), CONFIG, 1.0) == "lateral_error"
    assert breach(_observation(0.0, align, view=_view(0.001, 0.001)), CONFIG, 1.0) is None  # within the chamfer
    assert breach(_observation(0.0, align, view=_view(0.002, 0.010)), CONFIG, 1.0) is None  # still above
    assert breach(_observation(0.0, align, view=_view(0.05, 0.001)), CONFIG, 1.0) is None  # not over the slot
    assert breach(_observation(0.0, 0, view=_view(0.002, 0.001)), CONFIG, 1.0) is None  # pick: free space
    assert lateral_error_near_entrance(_view(0.002, 0.001, held=False), CONFIG) == 0.0


def test_the_supervisor_hands_back_after_a_force_breach_once_it_drove_recover_s_and_the_envelope_holds() -> None:
    supervisor = InterventionSupervisor(RAM, CONFIG)
    align = [g.verb for g in RAM.subgoals].index("align")
    pushing = (0.6 * RAM.subgoals[align].f_max, 0.0, 0.0)
    drives = []
    for step in range(60):  # 20 Hz; the force across the axis from 0.5 s to 0.8 s
        now = 0.05 * step
        drives.append(supervisor.learned_drives_at(_observation(now, align, pushing if 0.5 <= now < 0.8 else
                                                                (0.0, 0.0, 0.0))))
    expert = [0.05 * i for i, d in enumerate(drives) if not d]
    assert expert[0] == pytest.approx(0.5) and expert[-1] == pytest.approx(1.45)  # 1 s, then handed back
    assert supervisor.drain() == supervisor.marks == [Intervention(0.5, 1.5, align, "align", "off_axis_force")]


def test_with_a_grace_window_a_breach_the_policy_clears_in_time_is_a_recovery_and_a_longer_one_a_takeover() -> None:
    supervisor = InterventionSupervisor(RAM, dataclasses.replace(CONFIG, grace_s=0.5))
    align = [g.verb for g in RAM.subgoals].index("align")
    pushing = (0.6 * RAM.subgoals[align].f_max, 0.0, 0.0)

    def pushed(now: float) -> bool:  # the policy pushes across the axis for 0.3 s (it recovers), then for 1 s
        return 0.5 <= now < 0.8 or 2.0 <= now < 3.0

    drives = [supervisor.learned_drives_at(_observation(0.05 * k, align, pushing if pushed(0.05 * k) else
                                                        (0.0, 0.0, 0.0))) for k in range(100)]
    expert = [0.05 * i for i, d in enumerate(drives) if not d]
    assert expert[0] == pytest.approx(2.5)  # the second breach, after its 0.5 s of grace; the first never
    assert [(d.time_s, d.reason, d.recovered) for d in supervisor.detections] == [
        (pytest.approx(0.5), "off_axis_force", True), (pytest.approx(2.0), "off_axis_force", False)]
    assert [m.start_s for m in supervisor.marks] == [pytest.approx(2.5)]
    supervisor.reset(0)  # a stall that ends in the sub-goal's completion within the grace window: recovered
    for k in range(54):
        supervisor.learned_drives_at(_observation(0.1 * k, 0))
    assert supervisor.learned_drives_at(_observation(5.4, 1))
    assert [(d.reason, d.recovered) for d in supervisor.detections] == [("stalled", True)] and not supervisor.marks


def test_a_stalled_sub_goal_stays_with_the_supervisor_until_it_advances_and_a_trial_end_closes_a_mark() -> None:
    supervisor = InterventionSupervisor(RAM, CONFIG)
    observations = [_observation(0.1 * i, 0) for i in range(80)] + [_observation(8.0 + 0.1 * i, 1)
                                                                    for i in range(10)]
    drives = [supervisor.learned_drives_at(o) for o in observations]
    assert not any(drives[51:80]) and all(drives[:51]) and all(drives[80:])
    assert [(m.start_s, m.end_s, m.reason) for m in supervisor.marks] == [(pytest.approx(5.1), 8.0, "stalled")]
    # the pending mark is published once, by the loop or at the trial's end
    assert supervisor.apply(None, 8.0, 1)[1] == supervisor.marks[0] and supervisor.drain() == []
    supervisor.reset(0)
    for i in range(70):
        supervisor.learned_drives_at(_observation(0.1 * i, 0))
    supervisor.finish(7.0)
    assert [(m.start_s, m.end_s) for m in supervisor.drain()] == [(pytest.approx(5.1), 7.0)]


def test_intervention_marks_round_trip_and_bad_values_are_named(tmp_path: Path) -> None:
    mark = Intervention(1.25, 2.5, 2, "align", "lateral_error")
    assert decode_intervention(to_msg(encode_intervention(mark))) == mark
    with pytest.raises(ValueError, match="reason = 'bored'"):
        Intervention(1.0, 2.0, 0, "pick", "bored")
    with pytest.raises(ValueError, match=r"InterventionConfig.recover_s = -1.0, allowed \[0.0, 30.0\]"):
        InterventionConfig(recover_s=-1.0)
    shipped = InterventionConfig.load()
    assert all(shipped.stall_budget(g.verb) > 0 for name in TASKS.names() for g in TASKS.get(name).subgoals)
    (tmp_path / "bad.yaml").write_text("recover_s: 1.0\npatience: 3\n")
    with pytest.raises(ValueError, match=r"unknown field\(s\) \['patience'\]"):
        InterventionConfig.load(tmp_path / "bad.yaml")


def _collect(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "facet0_ros.commands.cli", "rollouts", "collect", *args],
                          capture_output=True, text=True, timeout=600)


@pytest.mark.slow
@pytest.mark.timeout(480)  # a whole-cell recording with the learned policy: 8 s of sim time in the plain loop
def test_a_supervised_rollout_marks_each_intervention_in_its_bag_and_episode_json(tmp_path: Path) -> None:
    params = tmp_path / "params"
    shutil.copytree(params_dir(), params)
    path = params / "rollouts" / "intervention.yaml"
    config = yaml.safe_load(path.read_text())
    config["stall_s"]["pick"] = 1.0  # the supervisor takes over the pick after 1 s, then completes it
    path.write_text(yaml.safe_dump(config))
    result = _collect("--policy", "align", "--task", "ram", "--episodes", "1", "--seed", "7", "--intervene",
                      "--timeout", "8", "--params-dir", str(params), "-o", str(tmp_path / "rollouts"))
    assert result.returncode == 0, result.stderr[-3000:]
    bag = tmp_path / "rollouts" / "ram_000007"
    outcome = EpisodeOutcome.read(bag)
    marks = [decode_intervention(d) for m, d in BagReader(bag).decoded() if m.topic == "/demo/intervention"]
    assert outcome.rollout == "align" and len(marks) == len(outcome.interventions) >= 1
    episode = read_episode(bag)
    first, pick_from = marks[0], episode.subgoals[0].time_s
    # the stall clock runs from the sub-goal's first decision: the policy decides once its wrench history is full
    assert (first.verb, first.reason) == ("pick", "stalled") and 1.0 <= first.start_s - pick_from <= 1.7
    assert outcome.interventions[0]["completed"] is True  # the supervisor completed the pick
    assert episode.interventions == tuple(marks)
    timeline = cut_episode(episode, SampleConfig.from_params())
    ticks = timeline.tick_time(np.arange(timeline.ticks))
    labels = label_episode(episode, timeline, RewardConfig.load(params / "refine" / "reward.yaml"),
                           CreditConfig.load(params / "refine" / "credit.yaml"))
    inside = np.any([(ticks >= m.start_s) & (ticks < m.end_s) for m in marks], axis=0)
    assert labels.intervened.any() and np.array_equal(labels.intervened, inside)
    table = subprocess.run([sys.executable, "-m", "facet0_ros.commands.cli", "rollouts", "label",
                            str(tmp_path / "rollouts"), "--params-dir", str(params)],
                           capture_output=True, text=True, timeout=300)
    assert table.returncode == 0, table.stderr
    row = table.stdout.splitlines()[1].split()
    assert row[:3] == ["ram", "1", "0"] and float(row[3]) == pytest.approx(labels.episode_return, abs=0.01)
    assert float(row[5]) == pytest.approx(100 * inside.mean(), abs=0.1)
    assert "interv ep" in result.stdout and "rollouts" in result.stderr


def test_collect_refuses_the_scripted_policy_an_unknown_one_and_evaluation_seeds(tmp_path: Path) -> None:
    common = ["--task", "ram", "--episodes", "1", "-o", str(tmp_path)]
    for extra, message in ((["--policy", "scripted"], "not a learned policy"), (["--policy", "no-such"], "no-such"),
                           (["--seed", "99999", "--episodes", "2"], "evaluation seeds")):
        result = _collect(*common, *extra)
        assert result.returncode == 2 and message in result.stderr, (extra, result.stderr)
    assert not any(tmp_path.iterdir())


@pytest.mark.slow
def test_a_supervised_check_trial_takes_over_a_grace_window_after_each_breach_it_does_not_see_recovered(
        monkeypatch) -> None:
    from facet0_policy.presets import resolve_policy  # noqa: PLC0415 (the presets: only this test)
    from facet0_ros.commands import cell_check  # noqa: PLC0415 (the loop: only this test)
    from facet0_ros.demos import intervention  # noqa: PLC0415

    hasty = InterventionConfig(stall_s={verb: 0.5 for verb in ("press",)}, recover_s=1.0)  # the lever: presses only
    monkeypatch.setattr(intervention.InterventionConfig, "load", classmethod(lambda cls, path=None: hasty))
    (report,) = cell_check._run_trials(("lever", (100000,), resolve_policy("state"), "", 1.0))
    detections, interventions = report["supervision"]["detections"], report["supervision"]["interventions"]
    assert detections and all(d["reason"] == "stalled" for d in detections)  # every press outlasts 0.5 s
    missed = [d for d in detections if not d["recovered"]]
    assert 1 <= len(interventions) <= len(missed)
    for mark in interventions:  # each takeover one grace window after the breach it follows
        assert any(abs(mark["start_s"] - (d["time_s"] + 1.0)) < 0.11 for d in missed), (mark, missed)
    assert cell_check.summarise("lever", [report]).intervention_rate == 1.0
