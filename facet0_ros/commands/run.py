"""``facet0 run``: launch the cell, run N trials through the supervisor's services, print and save the results.

Realtime: the launcher starts every node of ``params/cell.yaml`` as its own process (the cell_sim
and task_supervisor parameters are overridden with ``--task`` / ``--seed``, the policy nodes' backend
and checkpoint with the named ``--policy``'s), and a client node here
calls ``/task_supervisor/start_trial`` and collects the ``/task/trial`` results. Lockstep: the
whole cell in this process (:class:`facet0_ros.lockstep.LockstepCell`). Each trial is recorded to
``runs/<timestamp>/bag_trialN`` unless ``--no-record``; the results table and JSON are written to
``runs/<timestamp>/results.txt`` and ``results.json``.

Realtime, trial 1 starts only once the cell is ready: every node reports on ``/diagnostics``, every
topic that flows before a trial flows, and the supervisor's service answers. A node that dies ends
the run at once: ``facet0 run`` names it with the last lines of its log, writes that to
``results.json`` and exits 1; such a trial is never counted as a failure of the policy.

A trial the cell stopped on a lost F/T wrench ends as ``ft_fault`` (counted in the table, named per
trial); before the next trial the client calls ``/safety/reset`` until the safety operator accepts it
(it refuses while the stream is still missing).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import rclpy
import yaml
from rclpy.context import Context
from std_srvs.srv import Trigger

from facet0_policy.presets import DEFAULT_POLICY, ResolvedPolicy, resolve_policy
from facet0_ros.bag.errors import BagError
from facet0_ros.bag.recorder import Recorder
from facet0_ros.commands.tooling import (
    USER_ERRORS,
    add_policy_arguments,
    format_rate,
    policy_from_args,
    policy_line,
    wilson_interval,
)
from facet0_ros.config.cell import policy_parameters
from facet0_ros.launch.launcher import Launcher, NodeDeath, load_cell_description
from facet0_ros.plumbing import topics
from facet0_ros.plumbing.diagnostics import DEVICE_FAULT_KEY
from facet0_ros.plumbing.domain import DomainBusy, choose_domain
from facet0_ros.plumbing.signals import interrupt_on_sigterm
from facet0_ros.viewer.launching import (
    ViewerError,
    ViewOptions,
    add_view_arguments,
    view_from_args,
    viewer_params_file,
    with_viewer,
)
from facet0_sim.headless import use_headless_gl
from facet0_sim.tasks import TASKS
from msg_schemas.contract import load_contract
from msg_schemas.share import params_dir
from msg_schemas.wire import (
    START_SERVICE,
    STOP_RESET_SERVICE,
    STOP_STATE,
    TRIAL,
    TrialRecord,
    decode_stop_state,
    decode_trial_record,
    status_values,
)

MODES = ("realtime", "lockstep")
DIAGNOSTICS = "/diagnostics"
_CONTROLLER = "hybrid_controller"
_SUPERVISOR = "task_supervisor"
_SIM = "cell_sim"
# Below this mean realtime factor a realtime trial did not run on the wall clock the nodes' timing assumes.
REALTIME_FACTOR_HELD = 0.95
# Nodes whose topics flow before any trial starts (the chunks and sub-goals flow only during a trial).
_PRE_TRIAL_PUBLISHERS = ("arm_driver", "ft_driver", "camera_driver")
STARTUP_TIMEOUT_S = 120.0  # covers a cold machine: first imports, EGL and shared memory set-up


class CellFailure(RuntimeError):
    """The cell could not run the trials: a node died, or the cell never became ready.

    Args:
        message: what happened, for the user.
        node: the node that died or is missing ("" when none is to blame alone).
        exit_code: the dead node's exit code, if one died.
        log_tail: its last log lines.
    """

    def __init__(self, message: str, node: str = "", exit_code: int | None = None,
                 log_tail: Sequence[str] = ()) -> None:
        super().__init__(message)
        self.node, self.exit_code, self.log_tail = node, exit_code, tuple(log_tail)
        self.outcomes: list[TrialOutcome] = []  # the trials completed before the failure
        self.trial: int | None = None  # the trial it happened in, if one was running

    @classmethod
    def from_death(cls, death: NodeDeath) -> "CellFailure":
        return cls(death.describe(), death.name, death.exit_code, death.log_tail)

    def to_json(self) -> dict[str, Any]:
        return {"message": str(self), "node": self.node, "exit_code": self.exit_code, "trial": self.trial,
                "log_tail": list(self.log_tail)}


@dataclass(frozen=True)
class RunOptions:
    """A ``facet0 run`` invocation, validated.

    Args:
        task: a task of TASKS; trials: [1, 1000]; mode: realtime | lockstep.
        seed: base seed of trial 1 (trial k uses seed + k - 1), [0, 2^31 - 1].
        record: record each trial to a bag; trial_timeout_s: [1, 600] s.
        runs_dir: where ``<timestamp>/`` is created.
        policy: what the policy nodes run (facet0_policy.presets.resolve_policy; default: DEFAULT_POLICY).
        realtime_priority: realtime mode: the control chain's nodes run under SCHED_FIFO at the priority
            their params give; False runs every node under the normal scheduler (on a machine that
            cannot hold the 200 Hz chain, SCHED_FIFO starves the policy nodes; docs/runtime.md).
    """

    task: str = "ram"
    trials: int = 1
    mode: str = "lockstep"
    seed: int = 0
    record: bool = True
    trial_timeout_s: float = 40.0
    runs_dir: Path = Path("runs")
    policy: ResolvedPolicy = field(default_factory=lambda: resolve_policy(DEFAULT_POLICY))
    realtime_priority: bool = True
    view: ViewOptions | None = None  # --view: serve the cell to the Foxglove app (facet0_ros.viewer)

    def __post_init__(self) -> None:
        TASKS.get(self.task)  # KeyError: unknown task 'x' (known: ...); did you mean ...?
        if not 1 <= self.trials <= 1000:
            raise ValueError(f"--trials {self.trials} out of range [1, 1000]")
        if self.mode not in MODES:
            raise ValueError(f"--mode {self.mode!r} not one of {MODES}")
        if not 0 <= self.seed <= 2**31 - 1:
            raise ValueError(f"--seed {self.seed} out of range [0, 2147483647]")
        if not 1.0 <= self.trial_timeout_s <= 600.0:
            raise ValueError(f"--timeout {self.trial_timeout_s} s out of range [1, 600]")


@dataclass
class ControllerFigures:
    """The controller's diagnostics at the end of a trial (s; NaN when none arrived), and the mean of the
    sim's realtime factor reported during it."""

    command_latency_p50_s: float = math.nan
    control_period_p50_s: float = math.nan
    control_period_p99_s: float = math.nan
    control_deadline_misses: int = 0
    realtime_factor: float = math.nan


@dataclass
class TrialOutcome:
    """One trial's record and the controller's figures during it."""

    record: TrialRecord
    controller: ControllerFigures = field(default_factory=ControllerFigures)


class TrialClient:
    """A plain node that starts trials and collects their results and the controller's diagnostics.

    Args:
        node: an rclpy node (spun by the caller).
    """

    def __init__(self, node: Any) -> None:
        self.node = node
        self.results: list[TrialRecord] = []
        self.controller = ControllerFigures()
        self._misses_at_start = 0
        self._realtime_factors: list[float] = []
        self._client = topics.create_client(node, START_SERVICE)
        self._reset_client = topics.create_client(node, STOP_RESET_SERVICE)
        self.stopped = False  # a protective stop is latched on /safety/stop_state
        topics.create_subscription(node, STOP_STATE, self._on_stop_state)
        topics.create_subscription(node, TRIAL, self._on_trial)
        topics.create_subscription(node, DIAGNOSTICS, self._on_diagnostics)
        self._future: Any = None
        self.reporting_nodes: set[str] = set()
        self.device_faults: dict[str, str] = {}  # node -> the fault that deactivated it

    def ready(self) -> bool:
        return self._client.service_is_ready()

    def start(self) -> None:
        self._misses_at_start = self.controller.control_deadline_misses
        self._realtime_factors = []
        self._future = self._client.call_async(Trigger.Request())

    def start_answered(self) -> bool:
        return self._future is not None and self._future.done()

    def start_error(self) -> str | None:
        """The supervisor's refusal message, if it refused."""
        result = self._future.result() if self.start_answered() else None
        return None if result is None or result.success else result.message

    def figures(self) -> ControllerFigures:
        """The controller's figures, deadline misses counted since the last start()."""
        figures = ControllerFigures(**asdict(self.controller))
        figures.control_deadline_misses -= self._misses_at_start
        figures.realtime_factor = _mean(self._realtime_factors)
        return figures

    def reset_stop(self) -> Any:
        """Call ``/safety/reset``; its future."""
        return self._reset_client.call_async(Trigger.Request())

    def _on_stop_state(self, msg: Any) -> None:
        self.stopped = decode_stop_state(msg).stopped

    def _on_trial(self, msg: Any) -> None:
        if msg.name == "result":
            self.results.append(decode_trial_record(msg))

    def _on_diagnostics(self, msg: Any) -> None:
        for status in msg.status:
            self.reporting_nodes.add(status.name)
            values = status_values(status)
            if DEVICE_FAULT_KEY in values:
                self.device_faults[status.name] = values[DEVICE_FAULT_KEY]
            else:  # reactivated
                self.device_faults.pop(status.name, None)
            if status.name == _SIM:
                self._realtime_factors.append(float(values.get("realtime_factor", "nan")))
            elif status.name == _CONTROLLER:
                self.controller = ControllerFigures(
                    float(values.get("command_latency_p50_s", "nan")), float(values.get("control_period_p50_s", "nan")),
                    float(values.get("control_period_p99_s", "nan")), int(values.get("control_deadline_misses", "0")))


def device_fault_failure(device_faults: Mapping[str, str], when: str) -> CellFailure:
    """The CellFailure naming the first node of ``device_faults`` (node -> the fault that deactivated it, not empty);
    ``when``: "trial 2", "start-up"."""
    node, fault = next(iter(device_faults.items()))
    return CellFailure(f"{when}: {node} deactivated on a device fault: {fault}", node)


class TopicWatch:
    """Counts the messages arriving on a set of contract topics (to see that they flow).

    Args:
        node: an rclpy node (spun by the caller).
        topic_names: the topics to watch.
    """

    def __init__(self, node: Any, topic_names: Sequence[str]) -> None:
        self.counts = {name: 0 for name in topic_names}
        self._subscriptions = [topics.create_subscription(node, name, lambda _msg, n=name: self._count(n))
                               for name in topic_names]

    def _count(self, name: str) -> None:
        self.counts[name] += 1

    def close(self, node: Any) -> None:
        """Destroy the subscriptions: once the cell is up, their ~900 messages a second are only load."""
        for subscription in self._subscriptions:
            node.destroy_subscription(subscription)
        self._subscriptions = []

    def silent(self) -> list[str]:
        """The watched topics that have not delivered a message yet."""
        return [name for name, count in self.counts.items() if count == 0]


def pre_trial_topics() -> list[str]:
    """The contract topics that flow before any trial: device and driver topics, cameras, /diagnostics."""
    return [spec.name for spec in load_contract().topics if spec.publisher in _PRE_TRIAL_PUBLISHERS] + [DIAGNOSTICS]


def wait_until_ready(client: TrialClient, watch: TopicWatch, nodes: Sequence[str],
                     spin_until: Callable[[Callable[[], bool], float], bool], timeout_s: float = STARTUP_TIMEOUT_S,
                     say: Callable[[str], None] = lambda line: None) -> float:
    """Spin until every node of ``nodes`` reports on /diagnostics, every watched topic flows and the
    supervisor's service is ready; the seconds it took.

    Raises:
        CellFailure: naming what had not come up after ``timeout_s``.
    """
    start = time.monotonic()

    def silent_nodes() -> list[str]:
        return [n for n in nodes if n not in client.reporting_nodes]

    def missing() -> list[str]:
        absent = [f"node {n} (no /diagnostics)" for n in silent_nodes()]
        absent += [f"topic {name}" for name in watch.silent()]
        return absent + ([] if client.ready() else [f"service {START_SERVICE}"])

    if not spin_until(lambda: not missing() or client.device_faults, timeout_s):
        culprit = next(iter(silent_nodes()), "")
        raise CellFailure(f"the cell was not ready after {timeout_s:g} s; missing: {', '.join(missing())}", culprit)
    if client.device_faults:
        raise device_fault_failure(client.device_faults, "start-up")
    waited = time.monotonic() - start
    say(f"cell ready after {waited:.1f} s: {len(nodes)} nodes reporting, {len(watch.counts)} topics flowing, "
        f"{START_SERVICE} answering")
    return waited


def _stop_recording(bag: Any, trial: int) -> None:
    """Close a trial's bag; a recording that failed (disk full) is reported, and the trials go on."""
    try:
        bag.stop()
    except BagError as error:
        print(f"facet0 run: trial {trial}: {error}", file=sys.stderr, flush=True)


def _run_trials(client: TrialClient, trials: int, spin_until: Callable[[Callable[[], bool], float], bool],
                timeout_s: float, recorder: Callable[[int], Any] | None,
                wait_ready: Callable[[Callable[[], bool], float], bool] | None = None) -> list[TrialOutcome]:
    """Run ``trials`` trials one after the other; ``spin_until(predicate, seconds)`` drives the executor,
    ``wait_ready`` waits for the graph (default: spin_until). A CellFailure raised on the way carries
    the trials completed before it."""
    if not (wait_ready or spin_until)(client.ready, 30.0):
        raise CellFailure(f"{START_SERVICE} did not come up within 30 s", _SUPERVISOR)
    outcomes: list[TrialOutcome] = []
    trial = 0
    try:
        for trial in range(1, trials + 1):
            bag = recorder(trial) if recorder is not None else None
            try:
                count = len(client.results)
                release_stop(client, spin_until, trial)
                start_trial(client, spin_until, trial)
                if not spin_until(lambda: len(client.results) > count or client.device_faults, timeout_s + 30.0):
                    raise CellFailure(f"trial {trial}: no result within {timeout_s + 30.0} s", _SUPERVISOR)
                if len(client.results) == count:  # what ended the wait: a node left inactive by a device fault
                    raise device_fault_failure(client.device_faults, f"trial {trial}")
                spin_until(lambda: False, 1.0)  # let the controller's next diagnostics arrive (published at 1 Hz)
            finally:
                if bag is not None:
                    _stop_recording(bag, trial)  # a trial cut short by a failure still leaves a bag that opens
            outcomes.append(TrialOutcome(client.results[-1], client.figures()))
    except CellFailure as failure:
        failure.outcomes, failure.trial = outcomes, trial
        raise
    return outcomes


def release_stop(client: TrialClient, spin_until: Callable[[Callable[[], bool], float], bool], trial: int,
                 timeout_s: float = 30.0) -> None:
    """Before a trial, clear a latched protective stop (an ft_fault one is refused while the F/T stream is still
    missing: ask again every 0.5 s for up to ``timeout_s``)."""
    end = time.monotonic() + timeout_s
    while client.stopped:
        future = client.reset_stop()
        if not spin_until(future.done, 10.0):
            raise CellFailure(f"{STOP_RESET_SERVICE} did not answer within 10 s before trial {trial}",
                              "safety_operator")
        reply = future.result()
        if reply.success:
            spin_until(lambda: not client.stopped, 2.0)
            return
        if time.monotonic() > end:
            raise CellFailure(f"the protective stop could not be reset before trial {trial}: {reply.message}",
                              "safety_operator")
        spin_until(lambda: False, 0.5)


def start_trial(client: TrialClient, spin_until: Callable[[Callable[[], bool], float], bool], trial: int,
           attempts: int = 60) -> None:
    """Start a trial; while the supervisor cannot reach the cell yet (processes still discovering each
    other), ask again every 0.5 s."""
    for _ in range(attempts):
        client.start()
        if not spin_until(client.start_answered, 10.0):
            raise CellFailure(f"{START_SERVICE} did not answer within 10 s", _SUPERVISOR)
        error = client.start_error()
        if error is None:
            return
        if "not available" not in error:
            raise CellFailure(f"the supervisor refused trial {trial}: {error}", _SUPERVISOR)
        spin_until(lambda: False, 0.5)
    raise CellFailure(f"the supervisor could not start trial {trial}: {error}", _SUPERVISOR)


def _bag_factory(context_or_node: Any, run_dir: Path, enabled: bool, task: str = "") -> Callable[[int], Any] | None:
    """Starts trial N's recorder; with a ``task``, each bag gets the contract's bag-only topics (/tf, /tf_static,
    the scene: :mod:`facet0_ros.viewer.scene_topics`) derived from what it records."""
    if not enabled:
        return None
    from facet0_ros.viewer.recording import scene_deriver  # noqa: PLC0415 (loads the sim's model: only when recording)

    new_deriver = scene_deriver(task) if task else (lambda: None)

    def start(trial: int) -> Any:
        recorder = Recorder(context_or_node, None, run_dir / f"bag_trial{trial}", derive=new_deriver())
        recorder.start()
        return recorder

    return start


def run_lockstep(options: RunOptions, run_dir: Path) -> list[TrialOutcome]:
    """The trials in one process, lockstep."""
    from facet0_ros.lockstep import LockstepCell, LockstepConfig, sim_time_node  # noqa: PLC0415 (lockstep loads the sim, mujoco: not for facet0 --help)

    holder: dict[str, Any] = {}

    def client_node(context: Any) -> Any:
        node = sim_time_node("run_client", context)
        holder["client"] = TrialClient(node)
        return node

    def recorder_node(context: Any) -> Any:
        node = sim_time_node("run_recorder", context)
        holder["recorder"] = node
        return node

    factories = (client_node, recorder_node) if options.record else (client_node,)
    if options.view is not None:
        from facet0_ros.nodes.viewer_node import lockstep_viewer  # noqa: PLC0415 (the Foxglove SDK: only with --view)

        factories += (lockstep_viewer(task=options.task, host=options.view.host, port=options.view.port),)
    config = LockstepConfig(task=options.task, base_seed=options.seed, trial_timeout_s=options.trial_timeout_s,
                            policy=options.policy)
    with LockstepCell(config, extra_nodes=factories) as cell:
        return _run_trials(holder["client"], options.trials, cell.run_until, options.trial_timeout_s,
                           _bag_factory(holder.get("recorder"), run_dir, options.record, options.task),
                           wait_ready=cell.settle)


def realtime_description(options: RunOptions, work_dir: Path, description: Path, segment: str) -> Path:
    """A copy of the cell description whose params carry the run's options (task, seed, timeout, the policy
    nodes' backend and checkpoint, ``realtime_priority: 0`` for every node when the run asks for no
    SCHED_FIFO) and a shared-memory segment of its own."""
    work_dir = work_dir.resolve()  # the copy names its params files absolutely: a relative run dir doubled
    with open(description, encoding="utf-8") as stream:
        raw = yaml.safe_load(stream)
    shm = {"device_segment": segment}
    overrides = {"cell_sim": {"task": options.task, "base_seed": options.seed, "mode": "realtime", **shm},
                 "arm_driver": shm, "ft_driver": shm, "camera_driver": shm,
                 "task_supervisor": {"task": options.task, "trial_timeout_s": float(options.trial_timeout_s)},
                 **{node: {"task": options.task, **values}
                    for node, values in policy_parameters(options.policy).items()}}
    for entry in raw["cell"]["nodes"]:
        params = entry.get("params_file")
        if params is not None and not Path(params).is_absolute():
            entry["params_file"] = str(description.resolve().parent.parent / params)
        if params is None:
            continue
        with open(entry["params_file"], encoding="utf-8") as stream:
            values = yaml.safe_load(stream)
        node_params = values[entry["name"]]["ros__parameters"]
        node_overrides = dict(overrides.get(entry["name"], {}))
        if not options.realtime_priority and "realtime_priority" in node_params:
            node_overrides["realtime_priority"] = 0
        if node_overrides:
            node_params.update(node_overrides)
            path = work_dir / f"{entry['name']}.yaml"
            path.write_text(yaml.safe_dump(values), encoding="utf-8")
            entry["params_file"] = str(path)
    path = work_dir / "cell.yaml"
    path.write_text(yaml.safe_dump(raw), encoding="utf-8")
    return path


def spinner(executor: Any, check: Callable[[], None] = lambda: None) -> Callable[[Callable[[], bool], float], bool]:
    """``spin_until(predicate, seconds) -> bool``: spin ``executor`` until the predicate holds or time runs out;
    ``check()`` runs between spins and may raise to end the wait (a node died)."""
    def spin_until(predicate: Callable[[], bool], seconds: float) -> bool:
        deadline = time.monotonic() + seconds
        while not predicate():
            check()
            if time.monotonic() > deadline:
                return predicate()
            executor.spin_once(timeout_sec=0.02)
        return True

    return spin_until


def _raise_on_death(launcher: Any) -> Callable[[], None]:
    def check() -> None:
        death = launcher.first_death()
        if death is not None:
            raise CellFailure.from_death(death)
    return check


def run_realtime(options: RunOptions, run_dir: Path, description: Path | None = None,
                 log: Any = None, say: Callable[[str], None] = lambda line: None) -> list[TrialOutcome]:
    """The trials on the launched cell (one process per node), paced to the wall clock.

    Raises:
        CellFailure: a node died, or the cell was not ready within STARTUP_TIMEOUT_S.
    """
    from facet0_ros.plumbing.executors import make_executor  # noqa: PLC0415 (rclpy executors, ~25 ms: realtime only, not --help)
    from facet0_sim.devices.shm.segment import new_session_name  # noqa: PLC0415 (shared memory, ~10 ms: realtime only)

    cell_yaml = realtime_description(options, run_dir, description or params_dir() / "cell.yaml",
                                     new_session_name("facet0_run"))
    log_file = open(run_dir / "cell.log", "w", encoding="utf-8") if log is None else None
    cell = load_cell_description(cell_yaml)
    if options.view is not None:
        cell = with_viewer(cell, viewer_params_file(run_dir, options.task, options.view))
    launcher = Launcher(cell, output=log or log_file)
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node("run_client", context=context)
    # Not the EventsExecutor: it queues one event per message without bound, so a client that falls behind
    # its subscriptions gets a service answer only after the whole backlog (seen: start_trial unanswered for
    # 10 s on a loaded machine); a wait set drops what the readers' depth does not hold.
    executor = make_executor(context, "single")
    executor.add_node(node)
    client = TrialClient(node)
    watch = TopicWatch(node, pre_trial_topics())
    spin_until = spinner(executor, _raise_on_death(launcher))
    say(f"starting {len(cell.nodes)} nodes (log: {run_dir / 'cell.log'})")
    launcher.start()
    try:
        wait_until_ready(client, watch, [n.name for n in cell.nodes], spin_until, say=say)
        watch.close(node)
        return _run_trials(client, options.trials, spin_until, options.trial_timeout_s,
                           _bag_factory(context, run_dir, options.record, options.task))
    finally:
        launcher.shutdown()
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()
        if log_file is not None:
            log_file.close()


# ----- results ---------------------------------------------------------------------------------------

def _mean(values: Sequence[float]) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return sum(finite) / len(finite) if finite else math.nan


def results_summary(options: RunOptions, outcomes: Sequence[TrialOutcome]) -> dict[str, Any]:
    """Per-sub-goal and per-task figures over the trials, and every trial's record."""
    spec = TASKS.get(options.task)
    records = [o.record for o in outcomes]
    successes = sum(bool(r.metrics.success) for r in records)
    subgoals = []
    for i, goal in enumerate(spec.subgoals):
        runs = [r.subgoals[i] for r in records]
        subgoals.append({
            "index": i, "verb": goal.verb,
            "success_rate": sum(s.completed for s in runs) / len(runs),
            "violations": sum(s.stats.violation for s in runs),
            "peak_off_axis_force_n": max(s.stats.peak_off_axis_force for s in runs),
            "mean_duration_s": _mean([s.stats.duration_s for s in runs if s.completed]),
        })
    task = {
        "task": options.task, "mode": options.mode, **options.policy.report_fields(), "trials": len(records),
        "successes": successes, "success_rate": successes / len(records),
        "success_ci95": list(wilson_interval(successes, len(records))),
        "violations": sum(r.metrics.violation for r in records),
        "ft_faults": sum(r.reason == "ft_fault" for r in records),
        "peak_off_axis_force_n": max(r.metrics.peak_off_axis_force for r in records),
        "placement_error_mm": _mean([r.metrics.placement_error_mm for r in records]),
        "cycle_time_s": _mean([r.metrics.cycle_time_s for r in records]),
        "command_latency_p50_ms": 1e3 * _mean([o.controller.command_latency_p50_s for o in outcomes]),
        "control_period_p50_ms": 1e3 * _mean([o.controller.control_period_p50_s for o in outcomes]),
        "control_period_p99_ms": 1e3 * _mean([o.controller.control_period_p99_s for o in outcomes]),
        "control_deadline_misses": sum(o.controller.control_deadline_misses for o in outcomes),
        "realtime_factor": _mean([o.controller.realtime_factor for o in outcomes]),
    }
    trials = [{**asdict(o.record), "controller": asdict(o.controller)} for o in outcomes]
    return {"task": task, "subgoals": subgoals, "trials": trials}


def format_table(summary: Mapping[str, Any]) -> str:
    """The results as a fixed-width text table."""
    t = summary["task"]
    lines = [f"task {t['task']} ({t['mode']}), {t['trials']} trial(s)",
             policy_line(t["policy"], t["checkpoint"], t["refinement_checkpoint"]), "",
             f"{'#':>2} {'sub-goal':<8} {'success':>8} {'violations':>10} {'peak off-axis N':>16} {'mean time s':>12}"]
    for s in summary["subgoals"]:
        lines.append(f"{s['index']:>2} {s['verb']:<8} {s['success_rate']:>8.0%} {s['violations']:>10d} "
                     f"{s['peak_off_axis_force_n']:>16.2f} {s['mean_duration_s']:>12.2f}")
    lines += [
        "",
        f"{'success [95% CI]':>16} {'violations':>10} {'ft faults':>9} {'peak off-axis N':>16} {'placement mm':>13} "
        f"{'cycle s':>8} {'latency p50 ms':>15} {'ctrl p50/p99 ms':>16} {'misses':>7}",
        f"{format_rate(t['successes'], t['trials']):>16} {t['violations']:>10d} {t['ft_faults']:>9d} "
        f"{t['peak_off_axis_force_n']:>16.2f} "
        f"{t['placement_error_mm']:>13.3f} {t['cycle_time_s']:>8.2f} {t['command_latency_p50_ms']:>15.1f} "
        f"{t['control_period_p50_ms']:>7.2f}/{t['control_period_p99_ms']:<8.2f} {t['control_deadline_misses']:>7d}",
    ]
    ended = [r for r in summary["trials"] if r["reason"] != "complete"]
    if ended:
        lines += ["", "trials that did not complete:"] + [
            f"  trial {r['trial']} (seed {r['seed']}): {r['reason']} after {r['duration_s']:.2f} s, "
            f"{r['metrics']['subgoals_completed']}/{len(summary['subgoals'])} sub-goals" for r in ended]
    return "\n".join(lines)


def realtime_warning(summary: Mapping[str, Any]) -> str | None:
    """A warning when a realtime run's sim fell behind the wall clock (None otherwise)."""
    task = summary["task"]
    factor = task["realtime_factor"]
    if task["mode"] != "realtime" or not factor < REALTIME_FACTOR_HELD:  # NaN: no report, nothing to judge
        return None
    return (f"WARNING: the sim ran at {factor:.2f} x realtime (below {REALTIME_FACTOR_HELD}): this machine did not "
            f"hold the 200 Hz chain ({task['control_deadline_misses']} missed control deadlines), so these results "
            f"are not those of a realtime cell; --mode lockstep runs the same nodes on sim time")


def run(options: RunOptions, json_output: bool = False, stdout: Any = sys.stdout) -> int:
    """Run the trials, write ``results.txt`` / ``results.json`` next to the run's log, print the results."""
    use_headless_gl()  # the camera driver renders headless

    def say(line: str) -> None:
        print(f"facet0 run: {line}", file=sys.stderr, flush=True)

    try:
        choose_domain(say=say)
    except DomainBusy as error:
        say(str(error))
        return 2
    run_dir = options.runs_dir / time.strftime("%Y%m%d-%H%M%S")
    run_dir.mkdir(parents=True, exist_ok=False)
    try:
        if options.mode == "lockstep":
            outcomes = run_lockstep(options, run_dir)
        else:
            outcomes = run_realtime(options, run_dir, say=say)
    except CellFailure as failure:
        return _report_failure(options, run_dir, failure, stdout, json_output)
    except ViewerError as error:  # --view on a port that is taken (lockstep: the viewer is in this process)
        say(str(error))
        return 2
    summary = results_summary(options, outcomes)
    table = format_table(summary)
    (run_dir / "results.txt").write_text(table + "\n", encoding="utf-8")
    (run_dir / "results.json").write_text(json.dumps(summary, indent=2, default=str) + "\n", encoding="utf-8")
    if json_output:
        stdout.write(json.dumps(summary, default=str) + "\n")
    else:
        stdout.write(f"{table}\n\nwritten to {run_dir}/results.txt and results.json\n")
    warning = realtime_warning(summary)
    if warning:
        say(warning)
    return 0


def _report_failure(options: RunOptions, run_dir: Path, failure: CellFailure, stdout: Any, json_output: bool) -> int:
    """Write the failure (and any trials completed before it) to results.json, say it, return 1."""
    summary: dict[str, Any] = {"error": failure.to_json(), **options.policy.report_fields()}
    if failure.outcomes:
        summary.update(results_summary(options, failure.outcomes))
    (run_dir / "results.json").write_text(json.dumps(summary, indent=2, default=str) + "\n", encoding="utf-8")
    where = f" during trial {failure.trial}" if failure.trial else " before trial 1"
    print(f"facet0 run: the run stopped{where}: {failure}\n(written to {run_dir}/results.json; "
          f"the whole cell log is {run_dir}/cell.log)", file=sys.stderr, flush=True)
    if json_output:
        stdout.write(json.dumps(summary, default=str) + "\n")
    return 1


def _command(args: argparse.Namespace) -> int:
    try:
        options = RunOptions(task=args.task, trials=args.trials, mode=args.mode, seed=args.seed,
                             record=not args.no_record, trial_timeout_s=args.timeout, runs_dir=Path(args.runs_dir),
                             policy=policy_from_args(args), realtime_priority=not args.no_realtime_priority,
                             view=view_from_args(args))
    except USER_ERRORS as error:
        print(f"facet0 run: {error.args[0]}", file=sys.stderr)
        return 2
    with interrupt_on_sigterm():  # a service manager's stop ends the run as Ctrl-C does: nodes stopped, bag closed
        return run(options, json_output=args.json)


def add_parser(subparsers: Any) -> None:
    """The ``facet0 run`` command."""
    parser = subparsers.add_parser("run", help="launch the cell and run trials of a task; print the results")
    parser.add_argument("--task", required=True, help=f"one of {', '.join(TASKS.names())}")
    parser.add_argument("--trials", type=int, default=1, help="number of trials [1, 1000]")
    parser.add_argument("--mode", default="realtime", help="realtime (one process per node) or lockstep")
    parser.add_argument("--seed", type=int, default=0, help="seed of trial 1 (trial k: seed + k - 1)")
    parser.add_argument("--timeout", type=float, default=40.0, help="s per trial before it ends as failed")
    add_policy_arguments(parser)
    parser.add_argument("--json", action="store_true", help="print the results as one JSON object")
    parser.add_argument("--no-record", action="store_true", help="do not record the trials to bags")
    parser.add_argument("--runs-dir", default="runs", help="folder the run's <timestamp>/ goes in")
    parser.add_argument("--no-realtime-priority", action="store_true",
                        help="realtime: run every node under the normal scheduler, not the control chain under "
                             "SCHED_FIFO (a machine that cannot hold the 200 Hz chain otherwise starves the policies)")
    add_view_arguments(parser)
    parser.set_defaults(func=_command)


if __name__ == "__main__":
    top = argparse.ArgumentParser(prog="facet0")
    add_parser(top.add_subparsers(dest="group", required=True))
    parsed = top.parse_args(["run", *sys.argv[1:]])
    sys.exit(parsed.func(parsed))
