"""Takeover episodes: a learned policy drives in windows, the expert after them; the windows are marked and masked."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np

from facet0_policy.data.bag import read_episode
from facet0_policy.data.config import SampleConfig
from facet0_policy.data.sampling import cut_episode
from facet0_policy.interface import VIEWS, PolicyObservation
from facet0_ros.bag import BagReader
from facet0_ros.demos.record import EpisodeOutcome
from facet0_ros.demos.takeover import MARK_MARGIN_S, TakeoverBackend, TakeoverConfig, TakeoverSchedule
from facet0_sim.tasks import TASKS
from msg_schemas.wire import decode_perturbation

STEP_S = 0.05  # the refinement slot's decision period


def demos(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "facet0_ros.commands.cli", "demos", "record", *args],
                          capture_output=True, text=True, timeout=600)


def _drive(schedule: TakeoverSchedule, task: str, seed: int) -> list[tuple[float, int, bool, object]]:
    """4 s of 20 Hz decisions per sub-goal: (time, sub-goal, the learned policy drives, the mark announced)."""
    schedule.reset(seed)
    chunk = np.zeros((50, 13))
    out = []
    for index in range(len(TASKS.get(task).subgoals)):
        for step in range(80):
            now = 10.0 * index + STEP_S * step
            drives = schedule.learned_drives(now, index)
            executed, mark = schedule.apply(chunk, now, index)
            assert executed is chunk
            out.append((now, index, drives, mark))
    return out


def test_the_windows_fall_in_eligible_sub_goals_are_drawn_from_the_seed_and_are_marked_once() -> None:
    config = TakeoverConfig(probability=1.0, delay_s=(0.2, 1.0), duration_s=(1.0, 2.0))
    schedule = TakeoverSchedule(TASKS.get("ram"), config)
    decisions = _drive(schedule, "ram", 3)
    marks = [m for *_, m in decisions if m is not None]
    verbs = [g.verb for g in TASKS.get("ram").subgoals]
    assert {m.subgoal_index for m in marks} == {i for i, v in enumerate(verbs) if v in config.verbs}
    assert "place" in verbs and all(m.verb != "place" for m in marks)  # never during an insertion
    for now, index, drives, _ in decisions:
        mark = next((m for m in marks if m.subgoal_index == index), None)
        assert drives == (mark is not None and mark.start_s <= now < mark.end_s - MARK_MARGIN_S), (now, index)
    for mark in marks:
        assert mark.offset == (0.0,) * 6  # a takeover moves nothing: the mark only masks the learned targets
        assert 10.0 * mark.subgoal_index + 0.2 <= mark.start_s <= 10.0 * mark.subgoal_index + 1.0 + STEP_S
        assert 1.0 - STEP_S <= mark.end_s - MARK_MARGIN_S - mark.start_s <= 2.0
    assert schedule.marks == marks
    again = [m for *_, m in _drive(schedule, "ram", 3) if m is not None]
    other = [m for *_, m in _drive(schedule, "ram", 4) if m is not None]
    assert again == marks and other != marks
    # every episode has a window, however low the probability
    rare = TakeoverSchedule(TASKS.get("ram"), TakeoverConfig(probability=0.0))
    assert all(len([m for *_, m in _drive(rare, "ram", seed) if m is not None]) == 1 for seed in range(10))


class _Counting:
    def __init__(self, value: float) -> None:
        self.value, self.seen = value, []

    def reset(self) -> None:
        self.seen.clear()

    def infer(self, observation: PolicyObservation) -> np.ndarray:
        self.seen.append(observation)
        return np.full((50, 13), self.value)


def _observation(time_s: float, subgoal_index: int) -> PolicyObservation:
    return PolicyObservation(
        time_s=time_s, images={}, image_age_s={v: 0.0 for v in VIEWS}, image_mask=np.ones(3, bool), instruction="",
        subgoal=None, subgoal_index=subgoal_index, task_rotation=np.eye(3), kinematic_state=np.zeros(7),
        state_valid=True, wrench_ticks_s=np.zeros(10), wrench_history=np.zeros((10, 6)),
        wrench_mask=np.ones(10, bool), privileged="the sim's view")


def test_the_switch_asks_the_expert_every_time_and_returns_the_learned_chunk_inside_a_window() -> None:
    schedule = TakeoverSchedule(TASKS.get("lever"), TakeoverConfig(probability=1.0, delay_s=(0.5, 0.5),
                                                                   duration_s=(1.0, 1.0)))
    schedule.reset(0)
    expert, learned = _Counting(1.0), _Counting(2.0)
    switch = TakeoverBackend(expert, learned, schedule)
    chunks = [switch.infer(_observation(0.1 * i, 0))[0, 0] for i in range(30)]
    assert chunks == [2.0 if 0.5 <= 0.1 * i < 1.5 else 1.0 for i in range(30)]
    assert len(expert.seen) == 30  # the expert keeps its plan current through the window
    assert len(learned.seen) == 10 and all(o.privileged is None for o in learned.seen)  # never the sim's view
    assert all(o.privileged == "the sim's view" for o in expert.seen)


def test_a_takeover_episode_runs_the_learned_policy_in_its_window_and_the_dataset_masks_it(tmp_path: Path) -> None:
    def early_pick_window(seed: int) -> bool:
        marks = [m for *_, m in _drive(TakeoverSchedule(TASKS.get("ram")), "ram", seed) if m is not None]
        return any(m.subgoal_index == 0 and m.end_s < 2.5 for m in marks)

    seed = next(s for s in range(100) if early_pick_window(s))  # a window inside the 4 s trial's pick
    name = f"ram_{seed:06d}"
    common = ["--task", "ram", "--episodes", "1", "--seed", str(seed), "--timeout", "4"]
    assert (result := demos(*common, "--takeover", "align", "-o", str(tmp_path / "takeover"))).returncode == 0, \
        result.stderr
    assert (result := demos(*common, "-o", str(tmp_path / "expert"))).returncode == 0, result.stderr
    bag = tmp_path / "takeover" / name
    outcome = EpisodeOutcome.read(bag)
    marks = [decode_perturbation(d) for m, d in BagReader(bag).decoded() if m.topic == "/demo/perturbation"]
    assert outcome.takeover == "align" and outcome.perturbations == len(marks) >= 1
    window = marks[0]
    assert window.offset == (0.0,) * 6 and window.verb == "pick"
    taken, alone = read_episode(bag), read_episode(tmp_path / "expert" / name)
    before = taken.targets.stamps_s < window.start_s
    inside = (taken.targets.stamps_s >= window.start_s) & (taken.targets.stamps_s < window.end_s - MARK_MARGIN_S)
    assert inside.sum() > 20
    # the same seed executes the same targets until the window; inside it the learned policy's differ
    np.testing.assert_allclose(taken.targets.values[before], alone.targets.values[:before.sum()], atol=1e-12)
    assert not np.allclose(taken.targets.values[inside], alone.targets.values[:len(before)][inside], atol=1e-3)
    timeline = cut_episode(taken, SampleConfig())
    applied_inside = (timeline.action_time_s >= window.start_s) & (timeline.action_time_s < window.end_s)
    assert applied_inside.any() and not timeline.action_valid[applied_inside].any()  # masked: not a label
    assert timeline.action_valid[timeline.action_time_s >= window.end_s].all()  # the expert's recovery is


def test_takeover_refuses_a_policy_without_weights_an_unknown_one_and_perturbations(tmp_path: Path) -> None:
    common = ["--task", "ram", "--episodes", "1", "-o", str(tmp_path)]
    for extra, message in ((["--takeover", "scripted"], "not a learned policy"),
                           (["--takeover", "no-such"], "no-such"),
                           (["--takeover", "align", "--perturb", "0.5"], "exclude each other"),
                           (["--takeover", "align", "--mode", "lockstep"], "--mode plain only")):
        result = demos(*common, *extra)
        assert result.returncode == 2 and message in result.stderr, (extra, result.stderr)
    assert not any(tmp_path.iterdir())
