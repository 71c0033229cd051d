"""Recording demonstrations: one bag per expert episode, in the plain-Python loop or lockstep, resumable.

An episode is one trial of one task from one seed; its bag ``<task>_<seed:06d>/`` (the layout
``facet0 bag record`` writes) carries :data:`DEMO_TOPICS` and an ``episode.json`` with its outcome. A
bag is written under ``.partial/<name>/`` in the output folder and moved into place only once it is
complete, so an interrupted recording leaves no unfinished bag under a final name, and a rerun of the same command
skips every episode already recorded and removes the partial ones. Episode i of a task has seed
``seed + i`` and is a recovery episode (perturbed) when ``floor((i + 1) P) > floor(i P)``: the set is
the same however it is scheduled (one process, worker processes or a Ray cluster).
"""
from __future__ import annotations

import dataclasses
import itertools
import json
import math
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Iterable, Iterator, Sequence

from msg_schemas.wire import EXPERT_VIEW, INTERVENTION, PERTURBATION, TASK_FRAMES

PLAIN, LOCKSTEP = "plain", "lockstep"
MODES = (PLAIN, LOCKSTEP)
PARTIAL_DIR = ".partial"  # unfinished bags, under the output folder
EPISODE_FILE = "episode.json"
CAMERA_TOPICS = tuple(f"/camera/{view}/{kind}" for view in ("scene_left", "scene_right", "wrist")
                      for kind in ("image_raw", "camera_info"))
# What a policy and a critic are trained from: observations, the executed safe targets, the task's
# labels and the trial's outcome (the commands and diagnostics are left out); the privileged /sim/expert_view
# the expert decided on, from which `facet0 dataset build --labels plan` labels every tick; the coarse chunks the
# policy published (the expert's plans, for inspection and plots: the refined chunk passes them through).
DEMO_TOPICS = (*CAMERA_TOPICS, "/joint_states", "/arm/ee_pose", "/gripper/state", "/ft/wrench", "/safety/target",
               "/safety/events", "/task/instruction", "/task/subgoal", "/task/judge", "/task/trial", TASK_FRAMES,
               EXPERT_VIEW, "/policy/coarse_chunk", PERTURBATION, INTERVENTION)


@dataclass(frozen=True)
class EpisodePlan:
    """One episode to record.

    Args:
        task: the task.
        seed: the cell's reset seed.
        perturbed: a recovery episode (perturbations of the executed target).
        takeover: a learned policy's name (facet0_policy.presets) that drives in windows of the episode
            before the expert takes over (facet0_ros.demos.takeover); "" for none.
        rollout: a learned policy's name that drives the whole episode (a policy rollout; "" for the expert).
        intervene: in a rollout, the supervisor takes over where the rollout leaves a sub-goal's envelope
            (facet0_ros.demos.intervention).
        checkpoint: the rollout policy's coarse checkpoint instead of its preset's ("": the preset's; a round of
            ``facet0 refine`` rolls out the previous round's).
        guidance_scale: the rollout's coarse guidance scale instead of its preset's (None: the preset's).
        refinement: (backend, checkpoint) of the rollout's refinement slot instead of its preset's (() for the
            preset's; ``facet0 adapt`` runs the local actor there).
        dagger_beta: with ``takeover``, a DAgger episode instead of takeover windows: the expert's plan is
            executed in this share of the coarse decisions, the learned policy's chunk in the others
            (facet0_ros.demos.takeover.DecisionMix; ``checkpoint`` the learned coarse slot's); None for none.
    """

    task: str
    seed: int
    perturbed: bool
    takeover: str = ""
    rollout: str = ""
    intervene: bool = False
    checkpoint: str = ""
    guidance_scale: float | None = None
    refinement: tuple[str, str] = ()
    dagger_beta: float | None = None

    @property
    def kind(self) -> tuple[str, str, bool, str, float | None, tuple[str, str], float | None]:
        """What a recorder is built for: takeover, rollout, intervene, checkpoint, guidance_scale, refinement,
        dagger_beta."""
        return (self.takeover, self.rollout, self.intervene, self.checkpoint, self.guidance_scale, self.refinement,
                self.dagger_beta)

    @property
    def name(self) -> str:
        return f"{self.task}_{self.seed:06d}"


@dataclass(frozen=True)
class EpisodeOutcome:
    """What one recorded episode was: its plan, the trial's outcome and the recording's figures."""

    name: str
    task: str
    seed: int
    perturbed: bool
    mode: str
    success: bool
    reason: str
    perturbations: int
    sim_time_s: float
    wall_time_s: float
    bag_bytes: int
    takeover: str = ""
    rollout: str = ""
    interventions: tuple[dict[str, Any], ...] = ()  # each: start_s, end_s, subgoal_index, verb, reason, completed

    @classmethod
    def read(cls, bag_dir: Path) -> EpisodeOutcome:
        return cls(**json.loads((bag_dir / EPISODE_FILE).read_text(encoding="utf-8")))


def plan_episodes(tasks: Sequence[str], episodes: int, seed: int, perturb: float,
                  takeover: str = "") -> list[EpisodePlan]:
    """``episodes`` per task, seeds ``seed .. seed + episodes - 1``, a fraction ``perturb`` of them recovery
    (or, with ``takeover``, every one a takeover episode of that learned policy)."""
    if not 0.0 <= perturb <= 1.0:
        raise ValueError(f"--perturb = {perturb}, allowed [0, 1]")
    if takeover and perturb:
        raise ValueError("--takeover and --perturb exclude each other: an episode is one or the other")
    return [EpisodePlan(task, seed + i, math.floor((i + 1) * perturb) > math.floor(i * perturb), takeover)
            for task in tasks for i in range(episodes)]


def pending(plans: Iterable[EpisodePlan], out_dir: Path) -> tuple[list[EpisodePlan], list[EpisodeOutcome]]:
    """The plans not recorded yet in ``out_dir``, and the outcomes of those that are (a rerun resumes)."""
    todo, done = [], []
    for plan in plans:
        bag = out_dir / plan.name
        if (bag / EPISODE_FILE).is_file():
            done.append(EpisodeOutcome.read(bag))
        else:
            todo.append(plan)
    return todo, done


def remove_partial(out_dir: Path) -> list[str]:
    """Delete the unfinished bags an interrupted recording left (under ``.partial/``); the names removed."""
    partial = out_dir / PARTIAL_DIR
    removed = sorted(path.name for path in partial.iterdir()) if partial.is_dir() else []
    shutil.rmtree(partial, ignore_errors=True)
    return removed


def _directory_bytes(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def _finish(plan: EpisodePlan, partial: Path, outcome: dict[str, Any]) -> EpisodeOutcome:
    """Write episode.json into the complete bag and move it to its final name (atomic on one filesystem)."""
    record = EpisodeOutcome(name=plan.name, task=plan.task, seed=plan.seed, perturbed=plan.perturbed,
                            takeover=plan.takeover, rollout=plan.rollout, bag_bytes=_directory_bytes(partial),
                            **outcome)
    (partial / EPISODE_FILE).write_text(json.dumps(asdict(record), indent=1) + "\n", encoding="utf-8")
    final = partial.parent.parent / plan.name
    if final.exists():  # a stale bag without its episode.json: replaced
        shutil.rmtree(final)
    partial.rename(final)
    return record


class PlainRecorder:
    """Records episodes of one task through the plain-Python loop (one loop, reused across episodes).

    Args:
        task: the task.
        params_dir: the params folder (default: the shipped params/).
        max_trial_time: s of sim time before a trial ends as failed.
        takeover: a learned policy's name: every episode is a takeover episode of it ("" for none).
        rollout: a learned policy's name: every episode is a rollout of it ("" for the expert's episodes).
        intervene: in a rollout, the supervisor takes over where it leaves a sub-goal's envelope.
        checkpoint, guidance_scale, refinement: the rollout policy's coarse checkpoint, guidance scale and
            refinement (backend, checkpoint) instead of its preset's ("", None, (): the preset's).
        dagger_beta: with ``takeover``, DAgger's expert share of the decisions instead of takeover windows.
    """

    def __init__(self, task: str, params_dir: str = "", max_trial_time: float = 40.0, takeover: str = "",
                 rollout: str = "", intervene: bool = False, checkpoint: str = "",
                 guidance_scale: float | None = None, refinement: tuple[str, str] = (),
                 dagger_beta: float | None = None) -> None:
        from facet0_ros.cell_loop import CellLoop, LoopConfig  # noqa: PLC0415 (the sim loads mujoco: only in a worker)
        from facet0_ros.config.cell import CellParams  # noqa: PLC0415 (with the loop)

        self.task, self.params_dir = task, params_dir
        self.kind = (takeover, rollout, intervene, checkpoint, guidance_scale, tuple(refinement), dagger_beta)
        self._dagger_beta = dagger_beta
        params = CellParams.load(params_dir or None)
        self.switch, backends = None, None
        if takeover or rollout:
            from facet0_policy.presets import resolve_policy  # noqa: PLC0415 (with the loop)

            policy = resolve_policy(takeover or rollout, checkpoint=checkpoint or None)
            if guidance_scale is not None:
                policy = dataclasses.replace(policy, guidance_scale=guidance_scale)
            if refinement:
                policy = dataclasses.replace(policy, refinement_backend=refinement[0],
                                             refinement_checkpoint=refinement[1])
            if rollout:
                params = params.with_policy(policy)
            if takeover or intervene:
                params, backends = self._switched(task, params, policy, takeover)
        self.loop = CellLoop(task, LoopConfig(max_trial_time=max_trial_time), params, backends=backends)

    def _switched(self, task: str, params: Any, policy: Any, takeover: str) -> tuple[Any, Any]:
        """The params and backends of the expert switched with ``policy`` (takeover windows or interventions)."""
        from facet0_ros.demos import intervention  # noqa: PLC0415 (with the loop)
        from facet0_ros.demos import takeover as switch  # noqa: PLC0415 (with the loop)
        from facet0_sim.tasks import TASKS  # noqa: PLC0415 (mujoco: only in a worker)

        spec = TASKS.get(task)
        if takeover and self._dagger_beta is not None:
            self.switch = switch.DecisionMix(self._dagger_beta, 1.0 / params.coarse_policy.rate_hz)
        elif takeover:
            self.switch = switch.TakeoverSchedule(spec)
        else:
            self.switch = intervention.InterventionSupervisor(
                spec, intervention.InterventionConfig.load(intervention.config_path(self.params_dir)))
        return switch.switched_params(task, params, policy, self.switch)

    def record(self, plan: EpisodePlan, out_dir: Path) -> EpisodeOutcome:
        from facet0_ros.bag.sink import MessageBag  # noqa: PLC0415 (rclpy serialization: only in a worker)
        from facet0_ros.demos.perturbation import RecoveryPerturbation  # noqa: PLC0415 (pinocchio: only in a worker)

        if plan.kind != self.kind:
            raise ValueError(f"{plan.name}: (takeover, rollout, intervene, checkpoint, guidance_scale, refinement, "
                             f"dagger_beta) = "
                             f"{plan.kind}, but this recorder was built for {self.kind}")
        partial = _fresh(out_dir / PARTIAL_DIR / plan.name)
        bag = MessageBag(partial, DEMO_TOPICS, _custom_data(plan, PLAIN))
        perturbation = self.switch or (RecoveryPerturbation(self.loop.spec) if plan.perturbed else None)
        self.loop.sink, self.loop.perturbation = bag, perturbation
        try:
            report = self.loop.run_trial(plan.seed)
            interventions = self._finish_interventions(bag, report)
        except BaseException:
            bag.abandon()
            raise
        finally:
            self.loop.sink = self.loop.perturbation = None
        bag.close()
        return _finish(plan, partial, {
            "mode": PLAIN, "success": bool(report.result.success), "reason": report.record.reason,
            "perturbations": len(perturbation.marks) if perturbation and not interventions else 0,
            "sim_time_s": report.sim_time,
            "wall_time_s": report.wall_time, "interventions": interventions})

    def _finish_interventions(self, bag: Any, report: Any) -> tuple[dict[str, Any], ...]:
        """An intervention running at the trial's end written to the bag; every one with whether its sub-goal
        was completed (the success filter)."""
        from facet0_ros.demos.intervention import InterventionSupervisor  # noqa: PLC0415 (with the loop)
        from facet0_ros.plumbing.messages import to_msg  # noqa: PLC0415 (rclpy messages: only in a worker)
        from msg_schemas.wire import encode_intervention  # noqa: PLC0415 (as above)

        if not isinstance(self.switch, InterventionSupervisor):
            return ()
        now = self.loop.clock_s
        self.switch.finish(now)
        for mark in self.switch.drain():
            bag.write(INTERVENTION, to_msg(encode_intervention(mark)), now)
        completed = [s.completed for s in report.subgoals]
        return tuple({**asdict(m), "completed": bool(completed[m.subgoal_index])} for m in self.switch.marks)

    def close(self) -> None:
        self.loop.close()


def record_lockstep(plan: EpisodePlan, out_dir: Path, params_dir: str = "", max_trial_time: float = 40.0
                    ) -> EpisodeOutcome:
    """One episode through the lockstep ROS graph, recorded by the recorder node (as ``facet0 run`` records)."""
    if plan.perturbed or plan.takeover or plan.rollout:
        raise ValueError(f"{plan.name}: recovery perturbations, takeovers and rollouts run in the plain loop only "
                         "(--mode plain)")

    from facet0_ros.bag.recorder import Recorder, TopicSelection  # noqa: PLC0415 (rclpy)
    from facet0_ros.commands.run import TrialClient, start_trial  # noqa: PLC0415 (rclpy)
    from facet0_ros.lockstep import LockstepCell, LockstepConfig, sim_time_node  # noqa: PLC0415 (mujoco, rclpy)

    holder: dict[str, Any] = {}

    def client_node(context: Any) -> Any:
        node = sim_time_node("demos_client", context)
        holder["client"] = TrialClient(node)
        holder["node"] = node
        return node

    partial = _fresh(out_dir / PARTIAL_DIR / plan.name)
    config = LockstepConfig(task=plan.task, base_seed=plan.seed, trial_timeout_s=max_trial_time,
                            params_dir=params_dir)
    wall_start = time.perf_counter()
    with LockstepCell(config, extra_nodes=(client_node,)) as cell:
        client = holder["client"]
        if not cell.settle(client.ready, 30.0):
            raise RuntimeError("lockstep: the supervisor's start service did not come up within 30 s")
        recorder = Recorder(holder["node"], TopicSelection(names=DEMO_TOPICS), partial,
                            custom_data=_custom_data(plan, LOCKSTEP))
        recorder.start()
        try:
            # Discovery runs on its own thread: whether the latched samples from before the trial (cell_sim's
            # frames at start-up) reach the bag must not depend on when it completes.
            if not cell.settle(recorder.matched, 30.0):
                raise RuntimeError("lockstep: the recorder did not match the cell's publishers within 30 s")
            start_trial(client, cell.run_until, 1)
            if not cell.run_until(lambda: bool(client.results), max_trial_time + 5.0):
                raise RuntimeError(f"{plan.name}: no trial result within {max_trial_time + 5.0} s of sim time")
            cell.run_for(0.05)  # the result's own delivery to the recorder
        finally:
            recorder.stop()
        result = client.results[-1]
    return _finish(plan, partial, {
        "mode": LOCKSTEP, "success": bool(result.metrics.success), "reason": result.reason, "perturbations": 0,
        "sim_time_s": result.duration_s, "wall_time_s": time.perf_counter() - wall_start})


def _fresh(path: Path) -> Path:
    """An empty place for a bag directory (a leftover of the same episode is removed; the writer creates it)."""
    if path.exists():
        shutil.rmtree(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def _custom_data(plan: EpisodePlan, mode: str) -> dict[str, str]:
    return {"facet0_episode": plan.name, "facet0_task": plan.task, "facet0_seed": str(plan.seed),
            "facet0_perturbed": str(plan.perturbed).lower(), "facet0_mode": mode, "facet0_takeover": plan.takeover,
            "facet0_rollout": plan.rollout, "facet0_intervene": str(plan.intervene).lower()}


def record_batch(plans: Sequence[EpisodePlan], out_dir: str, mode: str, params_dir: str = "",
                 max_trial_time: float = 40.0) -> Iterator[EpisodeOutcome]:
    """Record ``plans`` (one task) one after the other; yields each outcome as it is written."""
    out = Path(out_dir)
    if mode == LOCKSTEP:
        for plan in plans:
            yield record_lockstep(plan, out, params_dir, max_trial_time)
        return
    first = plans[0]
    recorder = PlainRecorder(first.task, params_dir, max_trial_time, *first.kind)
    try:
        for plan in plans:
            yield recorder.record(plan, out)
    finally:
        recorder.close()


def batches(plans: Sequence[EpisodePlan], size: int) -> list[tuple[EpisodePlan, ...]]:
    """Plans grouped by task into batches of at most ``size`` (one loop is built per batch), the tasks'
    batches interleaved, so that a recording stopped early has every task in about equal measure."""
    by_task: dict[str, list[EpisodePlan]] = {}
    for plan in plans:
        by_task.setdefault(plan.task, []).append(plan)
    per_task = [[tuple(group[i:i + size]) for i in range(0, len(group), size)] for group in by_task.values()]
    return [batch for round_ in itertools.zip_longest(*per_task) for batch in round_ if batch is not None]
