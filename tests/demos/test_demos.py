"""``facet0 demos record``: the episode plan, recovery perturbations, resumable recording, workers and Ray."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from facet0_ros.bag import BagReader
from facet0_ros.config.cell import CellParams
from facet0_ros.demos.cli import EVALUATION_SEEDS_FROM
from facet0_ros.demos.perturbation import PHASE_OF_VERB, PerturbationConfig, RecoveryPerturbation
from facet0_ros.demos.record import (
    DEMO_TOPICS,
    EPISODE_FILE,
    PARTIAL_DIR,
    EpisodeOutcome,
    batches,
    plan_episodes,
)
from facet0_sim.tasks import TASKS
from msg_schemas.contract import load_contract
from msg_schemas.wire import decode_perturbation, decode_target

SHORT = ["--timeout", "2"]  # 2 s trials (they time out during the pick): the recording, not the task, is tested


def demos(*args: str, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "facet0_ros.commands.cli", "demos", "record", *args],
                          capture_output=True, text=True, timeout=600, **kwargs)


def bags(folder: Path) -> dict[str, EpisodeOutcome]:
    return {p.name: EpisodeOutcome.read(p) for p in sorted(folder.iterdir()) if (p / EPISODE_FILE).is_file()}


def executed_targets(bag: Path) -> tuple[np.ndarray, np.ndarray, float]:
    """(N,) log times s and (N, 7) rows of /safety/target after the trial's start event, and that event's time."""
    start, times, rows = None, [], []
    for message, decoded in BagReader(bag).decoded():
        if message.topic == "/task/trial" and decoded.name == "start":
            start = message.log_time_ns * 1e-9
        elif message.topic == "/safety/target" and start is not None:
            times.append(message.log_time_ns * 1e-9)
            rows.append(decode_target(decoded))
    return np.asarray(times), np.asarray(rows), start


# ----- the plan -------------------------------------------------------------------------------------
def test_each_episode_is_fixed_by_the_seed_and_its_index() -> None:
    plans = plan_episodes(("ram", "cpu"), 10, 500, 0.2)
    assert [p.name for p in plans[:3]] == ["ram_000500", "ram_000501", "ram_000502"]
    for task in ("ram", "cpu"):
        mine = [p for p in plans if p.task == task]
        assert [p.seed for p in mine] == list(range(500, 510))
        assert sum(p.perturbed for p in mine) == 2  # exactly the fraction asked for
    # a longer recording extends a shorter one: the first episodes are the same episodes
    assert plan_episodes(("ram",), 5, 500, 0.2) == [p for p in plans if p.task == "ram"][:5]
    # batches keep one task each, and interleave the tasks: a recording stopped early covers them all
    assert [(b[0].task, len(b)) for b in batches(plans, 4)] == [("ram", 4), ("cpu", 4), ("ram", 4), ("cpu", 4),
                                                                 ("ram", 2), ("cpu", 2)]
    with pytest.raises(ValueError, match=r"--perturb = 1.5, allowed \[0, 1\]"):
        plan_episodes(("ram",), 1, 0, 1.5)


def test_demonstration_seeds_stay_below_the_evaluation_seeds(tmp_path: Path) -> None:
    result = demos("--task", "ram", "--episodes", "10", "--seed", str(EVALUATION_SEEDS_FROM - 5), "-o", str(tmp_path))
    assert result.returncode == 2 and "reaches the evaluation seeds" in result.stderr
    result = demos("--task", "ramm", "--episodes", "1", "-o", str(tmp_path))
    assert result.returncode == 2 and "ram" in result.stderr
    result = demos("--task", "ram", "--episodes", "1", "--perturb", "2", "-o", str(tmp_path))
    assert result.returncode == 2 and "--perturb = 2.0 out of range [0, 1]" in result.stderr


# ----- recovery perturbations -----------------------------------------------------------------------
def _schedule(task: str, seed: int, chunk: np.ndarray) -> list[tuple[float, int, np.ndarray, object]]:
    perturbation = RecoveryPerturbation(TASKS.get(task), PerturbationConfig(probability=1.0))
    perturbation.reset(seed)
    out = []
    for index in range(len(TASKS.get(task).subgoals)):
        for step in range(60):  # 3 s of decisions at 20 Hz per sub-goal
            now = 10.0 * index + 0.05 * step
            executed, mark = perturbation.apply(chunk, now, index)
            out.append((now, index, executed, mark))
    return out


def test_a_recovery_episode_offsets_the_target_only_inside_its_bounded_windows() -> None:
    spec = TASKS.get("cpu")
    chunk = np.tile(np.array([0.5, 0.0, 0.1, np.pi, 0.0, 0.0, 1.0, *np.zeros(6)]), (50, 1))
    schedule = _schedule("cpu", 7, chunk)
    marks = [mark for *_, mark in schedule if mark is not None]
    perturbed_goals = {m.subgoal_index for m in marks}
    # with probability 1 every eligible sub-goal is perturbed once; pick is never (the expert is grasping)
    assert perturbed_goals == {i for i, g in enumerate(spec.subgoals) if g.verb in PHASE_OF_VERB}
    config = PerturbationConfig()
    for now, index, executed, mark in schedule:
        window = next((m for m in marks if m.subgoal_index == index), None)
        inside = window is not None and window.covers(now)
        offset = executed[:, :3] - chunk[:, :3]
        assert np.allclose(executed[:, 6:], chunk[:, 6:])  # gripper and wrench columns untouched
        if not inside:
            assert np.array_equal(executed, chunk), (now, index)
            continue
        bounds = config.phase_bounds(PHASE_OF_VERB[spec.subgoals[index].verb])
        assert np.allclose(offset, window.offset[:3])
        assert bounds.translation_m / 2 - 1e-12 <= np.linalg.norm(offset[0]) <= bounds.translation_m + 1e-12
        if bounds.lateral:
            assert offset[0, 2] == 0.0  # an insertion is never pushed along its axis
    for mark in marks:
        assert config.duration_s[0] - 1e-9 <= mark.end_s - mark.start_s <= config.duration_s[1] + 0.05
    # a recovery episode always has a perturbation, however low the probability
    for seed in range(20):
        rare = RecoveryPerturbation(TASKS.get("disk"), PerturbationConfig(probability=0.0))
        rare.reset(seed)
        marks_of_seed = [m for i in range(4) for step in range(60)
                         if (m := rare.apply(chunk, 10.0 * i + 0.05 * step, i)[1]) is not None]
        assert len(marks_of_seed) == 1
    # the same seed gives the same schedule; another seed another one
    again = [m for *_, m in _schedule("cpu", 7, chunk) if m is not None]
    other = [m for *_, m in _schedule("cpu", 8, chunk) if m is not None]
    assert again == marks and other != marks


# ----- recording ------------------------------------------------------------------------------------
def test_plain_bags_carry_the_demo_topics_with_the_contracts_types_and_qos(tmp_path: Path) -> None:
    result = demos("--task", "ram", "--episodes", "2", "--seed", "3", "--perturb", "0.5", *SHORT, "-o", str(tmp_path))
    assert result.returncode == 0, result.stderr
    recorded = bags(tmp_path)
    assert sorted(recorded) == ["ram_000003", "ram_000004"] and not (tmp_path / PARTIAL_DIR).exists()
    assert [o.perturbed for o in recorded.values()] == [False, True]
    assert "episodes per wall minute" in result.stdout
    contract = load_contract()
    for name, outcome in recorded.items():
        reader = BagReader(tmp_path / name)
        topics = reader.topics()
        assert set(topics) == set(DEMO_TOPICS)
        for topic, info in topics.items():
            spec = contract.topic(topic)
            assert info.type == spec.type
            assert info.offered_qos_profiles[0]["durability"] == spec.qos.durability
        assert topics["/camera/wrist/image_raw"].message_count >= 2 * 15 - 1  # 15 Hz over the 2 s trial
        assert topics["/ft/wrench"].message_count >= 2 * 200
        assert topics["/sim/expert_view"].message_count >= 2 * 20 - 1  # the privileged view, 20 Hz
        assert outcome.reason == "timeout" and not outcome.success and outcome.bag_bytes > 0
        assert reader.metadata().custom_data["facet0_episode"] == name


def test_a_rerun_resumes_and_an_interrupted_recording_leaves_only_complete_bags(tmp_path: Path) -> None:
    first = demos("--task", "disk", "--episodes", "2", *SHORT, "-o", str(tmp_path))
    assert first.returncode == 0, first.stderr
    stamps = {name: (tmp_path / name / EPISODE_FILE).stat().st_mtime_ns for name in bags(tmp_path)}
    # a crash left an unfinished bag: the next run removes it and records that episode again
    (tmp_path / PARTIAL_DIR / "disk_000002").mkdir(parents=True)
    second = demos("--task", "disk", "--episodes", "3", *SHORT, "-o", str(tmp_path))
    assert second.returncode == 0, second.stderr
    assert "2 of 3 episodes already recorded" in second.stderr and "disk_000002" in second.stderr
    assert sorted(bags(tmp_path)) == ["disk_000000", "disk_000001", "disk_000002"]
    assert {n: (tmp_path / n / EPISODE_FILE).stat().st_mtime_ns for n in stamps} == stamps  # not re-recorded
    # Ctrl-C mid-recording: exit 130, every bag under a final name is complete, nothing unfinished is left
    # SIGINT as a terminal delivers it: a suite started in the background (`cmd &` in a script) runs with
    # SIGINT ignored, and a child would inherit that and never see the Ctrl-C this test sends
    process = subprocess.Popen([sys.executable, "-m", "facet0_ros.commands.cli", "demos", "record", "--task", "disk",
                                "--episodes", "40", "--batch", "1", *SHORT, "-o", str(tmp_path)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 300
    while len(bags(tmp_path)) < 4 and time.monotonic() < deadline and process.poll() is None:
        time.sleep(0.2)
    time.sleep(0.5)  # into the next episode
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 130, stderr
    assert "rerun the same command to resume" in stderr
    assert not (tmp_path / PARTIAL_DIR).exists()
    for path in tmp_path.iterdir():
        assert (path / EPISODE_FILE).is_file(), path
        BagReader(path).topics()  # opens, indexed
    assert 4 <= len(bags(tmp_path)) < 40


@pytest.mark.slow
def test_worker_processes_and_ray_record_the_same_episodes_as_one_process(tmp_path: Path) -> None:
    args = ["--task", "lever", "--episodes", "3", "--seed", "11", "--perturb", "0.34", *SHORT]
    serial, jobs, ray = tmp_path / "serial", tmp_path / "jobs", tmp_path / "ray"
    for out, extra in ((serial, []), (jobs, ["--jobs", "2", "--batch", "1"]), (ray, ["--ray", "local", "--jobs", "2",
                                                                                    "--batch", "2"])):
        result = demos(*args, *extra, "-o", str(out), env={**os.environ, "RAY_DEDUP_LOGS": "0"})
        assert result.returncode == 0, result.stderr
    expected = {n: (o.seed, o.perturbed, o.success, o.reason, o.perturbations) for n, o in bags(serial).items()}
    assert sorted(expected) == ["lever_000011", "lever_000012", "lever_000013"]
    assert sum(p for _, p, *_ in expected.values()) == 1
    for other in (jobs, ray):
        got = {n: (o.seed, o.perturbed, o.success, o.reason, o.perturbations) for n, o in bags(other).items()}
        assert got == expected
        for name in expected:  # the same executed targets, whichever process ran the episode
            np.testing.assert_array_equal(executed_targets(serial / name)[1], executed_targets(other / name)[1])


def test_a_perturbed_episode_marks_its_windows_and_executes_the_offset(tmp_path: Path) -> None:
    common = ["--task", "ram", "--episodes", "1", "--seed", "5", "--timeout", "22"]
    for out, fraction in (("recovery", "1"), ("plain", "0")):
        result = demos(*common, "--perturb", fraction, "-o", str(tmp_path / out))
        assert result.returncode == 0, result.stderr
    bag = tmp_path / "recovery" / "ram_000005"
    marks = [(m.log_time_ns, decode_perturbation(d)) for m, d in BagReader(bag).decoded()
             if m.topic == "/demo/perturbation"]
    assert marks and EpisodeOutcome.read(bag).perturbations == len(marks)
    # a mark is logged when its window opens, on the clock of every other log time
    assert all(abs(log * 1e-9 - mark.start_s) < 1e-6 for log, mark in marks)
    times, perturbed, _ = executed_targets(bag)
    _, unperturbed, _ = executed_targets(tmp_path / "plain" / "ram_000005")
    mark = marks[0][1]
    first = int(np.flatnonzero(np.abs(perturbed - unperturbed[:len(perturbed)]).max(axis=1) > 0)[0])
    # the same seed executes the same targets up to the first window; the first target applied in it moves
    # by the offset, as far as the safety operator's per-step limit lets it
    np.testing.assert_array_equal(perturbed[:first], unperturbed[:first])
    assert mark.start_s <= times[first] < mark.end_s
    step_limit = CellParams.load().safety_operator.safety().max_step_translation
    moved, offset = perturbed[first, :3] - unperturbed[first, :3], np.asarray(mark.offset[:3])
    assert np.linalg.norm(moved) == pytest.approx(min(np.linalg.norm(offset), step_limit), rel=0.05, abs=1e-5)
    assert np.dot(moved, offset) > 0.9 * np.linalg.norm(moved) * np.linalg.norm(offset)
