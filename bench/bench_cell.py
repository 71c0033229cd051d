"""The whole cell: realtime (a process per node) periods, latency, topic rates, realtime factor; lockstep speed.

Realtime: the launcher starts ``params/cell.yaml`` (a task of its own, a device segment of its own, a
ROS domain derived from this process's id, UDP only); a probe node here starts a RAM trial
through ``/task_supervisor/start_trial`` (and the next when one ends), lets the chain settle, then
for ``FACET0_BENCH_SECONDS`` (default 60 s) counts every contract topic's arrivals and collects the
nodes' ``/diagnostics``. Controller period and observation-to-command latency are the controller's
own figures (its DiagnosticStatus values); the realtime factor is cell_sim's sim time over the
wall time between its statuses. Lockstep: the whole cell in this process, sim seconds per wall
second over a fixed span of a RAM trial.
"""
from __future__ import annotations

import math
import os
import re
import tempfile
import time
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping

import numpy as np
from rclpy.logging import LoggingSeverity

from facet0_policy.presets import DEFAULT_POLICY, resolve_policy
from facet0_ros.commands.run import RunOptions, TrialClient, realtime_description, spinner, start_trial
from facet0_ros.commands.tooling import ros_session
from facet0_ros.launch.launcher import Launcher, load_cell_description
from facet0_ros.lockstep import LockstepCell, LockstepConfig, sim_time_node
from facet0_ros.plumbing.diagnostics import RateMonitor
from facet0_ros.plumbing.executors import make_executor
from facet0_ros.topic_tools.graph import subscription_qos
from facet0_sim.devices.shm.segment import new_session_name
from msg_schemas.contract import load_contract
from msg_schemas.share import params_dir
from msg_schemas.wire import status_values

SECONDS_ENV = "FACET0_BENCH_SECONDS"
# Fast DDS's shared-memory transport leaves /dev/shm segments behind when a process is killed; UDP
# keeps nothing on disk. Not LOCALHOST: with that range rmw_fastrtps sets its own transports, shared
# memory included, whatever FASTDDS_BUILTIN_TRANSPORTS says (seen: fastrtps_port* segments appear).
TRANSPORT_ENV = {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4", "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}
# Only in lockstep (sim time): no realtime rate to measure.
LOCKSTEP_ONLY = frozenset({"/clock"})
CONTROLLER = "hybrid_controller"
CELL_SIM = "cell_sim"
CPU_NODES = (CONTROLLER, CELL_SIM, "coarse_policy", "refinement_expert", "viewer")  # nodes whose own CPU is a figure
DIAGNOSTICS = "/diagnostics"
Figure = tuple[str, float, str]


@dataclass(frozen=True)
class CellBenchConfig:
    """What the cell bench runs.

    Args:
        realtime_s: s of wall time measured with the cell running, [5, 300].
        warmup_s: s between the trial start and the measurement window, [0, 30].
        ready_timeout_s: s the launched cell may take to serve start_trial, [5, 300].
        lockstep_span_s: s of sim time the lockstep cell runs from a trial's start, [0.5, 60].
        task: the task of both modes; seed: the first trial's seed.
    """

    realtime_s: float = 60.0
    warmup_s: float = 3.0
    ready_timeout_s: float = 60.0
    lockstep_span_s: float = 10.0
    task: str = "ram"
    seed: int = 0

    def __post_init__(self) -> None:
        for name, value, low, high in (("realtime_s", self.realtime_s, 5.0, 300.0),
                                       ("warmup_s", self.warmup_s, 0.0, 30.0),
                                       ("ready_timeout_s", self.ready_timeout_s, 5.0, 300.0),
                                       ("lockstep_span_s", self.lockstep_span_s, 0.5, 60.0)):
            if not low <= value <= high:
                raise ValueError(f"CellBenchConfig.{name} = {value} s, allowed range [{low:g}, {high:g}] s")

    @classmethod
    def from_environment(cls, environ: Mapping[str, str] = os.environ) -> CellBenchConfig:
        """The defaults, with ``realtime_s`` from FACET0_BENCH_SECONDS when set."""
        text = environ.get(SECONDS_ENV)
        if text is None:
            return cls()
        try:
            seconds = float(text)
        except ValueError:
            raise ValueError(f"{SECONDS_ENV} = {text!r}, expected a number of seconds in [5, 300]") from None
        return cls(realtime_s=seconds)

    @property
    def trial_timeout_s(self) -> float:
        """One trial may span the whole run (a trial that ends is followed by the next)."""
        return min(600.0, self.warmup_s + self.realtime_s + 30.0)


def domain_id_for_process(pid: int) -> int:
    """A ROS_DOMAIN_ID in 1..101 from a process id, so the bench's cell meets no other graph."""
    return 1 + pid % 101


@contextmanager
def environment(overrides: Mapping[str, str]) -> Iterator[None]:
    """``os.environ`` with ``overrides`` inside the block (read by rclpy when a participant is created)."""
    previous = {key: os.environ.get(key) for key in overrides}
    os.environ.update(overrides)
    try:
        yield
    finally:
        for key, value in previous.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


# ----- what the probe collects ----------------------------------------------------------------------

@dataclass(frozen=True)
class StatusSample:
    """One node's DiagnosticStatus: its header stamp (s, the node's clock) and values as text."""

    stamp_s: float
    values: Mapping[str, str]

    def number(self, key: str) -> float:
        return float(self.values.get(key, "nan"))


@dataclass
class Window:
    """What arrived while the window was open.

    Args:
        arrivals: topic -> receive times, s (monotonic).
        statuses: node name -> its diagnostics, in arrival order.
        image_latency_s: camera frame stamp -> receipt here, s, every frame of every view.
    """

    arrivals: dict[str, list[float]] = field(default_factory=dict)
    statuses: dict[str, list[StatusSample]] = field(default_factory=dict)
    image_latency_s: list[float] = field(default_factory=list)
    open: bool = False
    opened_s: float = math.nan
    closed_s: float = math.nan

    def start(self) -> None:
        self.opened_s, self.open = time.monotonic(), True

    def stop(self) -> None:
        self.closed_s, self.open = time.monotonic(), False

    @property
    def duration_s(self) -> float:
        return self.closed_s - self.opened_s


def _stamp_s(stamp: Any) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


class CellProbe:
    """Subscribes every rated contract topic; only images (their stamps) and /diagnostics are deserialised.

    Args:
        node: the probe's rclpy node (spun by the caller).
        window: where arrivals go while it is open.
    """

    def __init__(self, node: Any, window: Window) -> None:
        self.window = window
        self.rates: dict[str, float] = {}
        for spec in load_contract().topics:
            if spec.rate_hz <= 0 or spec.name in LOCKSTEP_ONLY:
                continue
            self.rates[spec.name] = spec.rate_hz
            arrivals = window.arrivals.setdefault(spec.name, [])
            if spec.name == DIAGNOSTICS:
                callback, raw = (lambda msg, a=arrivals: self._on_diagnostics(msg, a)), False
            elif spec.name.endswith("/image_raw"):
                callback, raw = (lambda msg, a=arrivals: self._on_image(msg, a)), False
            else:
                callback, raw = (lambda _, a=arrivals: self._arrived(a)), True
            node.create_subscription(spec.msg_class(), spec.name, callback, subscription_qos(node, spec.name), raw=raw)

    def _arrived(self, arrivals: list[float]) -> bool:
        if self.window.open:
            arrivals.append(time.monotonic())
        return self.window.open

    def _on_image(self, msg: Any, arrivals: list[float]) -> None:
        if self._arrived(arrivals):
            self.window.image_latency_s.append(time.time() - _stamp_s(msg.header.stamp))

    def _on_diagnostics(self, msg: Any, arrivals: list[float]) -> None:
        if self._arrived(arrivals):
            for status in msg.status:
                sample = StatusSample(_stamp_s(msg.header.stamp), status_values(status))
                self.window.statuses.setdefault(status.name, []).append(sample)


# ----- figures from what was collected --------------------------------------------------------------

def _median(samples: list[StatusSample], key: str) -> float:
    values = [v for v in (s.number(key) for s in samples) if math.isfinite(v)]
    return float(np.median(values)) if values else math.nan


def _worst(samples: list[StatusSample], key: str) -> float:
    values = [v for v in (s.number(key) for s in samples) if math.isfinite(v)]
    return max(values) if values else math.nan


def _growth(samples: list[StatusSample], key: str) -> float:
    """How much a counter grew between the first and the last sample."""
    return samples[-1].number(key) - samples[0].number(key) if len(samples) >= 2 else math.nan


def realtime_factor(samples: list[StatusSample]) -> float:
    """Sim s per wall s between consecutive cell_sim statuses; an interval with a trial reset is skipped."""
    sim, wall = 0.0, 0.0
    for before, after in zip(samples, samples[1:]):
        advanced = after.number("sim_time_s") - before.number("sim_time_s")
        if advanced >= 0.0:
            sim += advanced
            wall += after.stamp_s - before.stamp_s
    return sim / wall if wall > 0.0 else math.nan


def reset_times(sim: list[StatusSample]) -> list[float]:
    """Stamps (s) of the cell_sim statuses after which its sim time went back: a trial reset fell between."""
    return [after.stamp_s for before, after in zip(sim, sim[1:])
            if after.number("sim_time_s") < before.number("sim_time_s")]


def misses_near_resets(controller: list[StatusSample], resets: list[float],
                       margin_s: float = 1.0) -> tuple[float, float]:
    """The controller's missed deadlines split into (within ``margin_s`` of a trial reset, elsewhere).

    A reset is known to within one status period, so a report interval counts as "near" when a
    reset stamp lies within ``margin_s`` of either end.
    """
    near = elsewhere = 0.0
    for before, after in zip(controller, controller[1:]):
        grew = after.number("control_deadline_misses") - before.number("control_deadline_misses")
        if any(before.stamp_s - margin_s <= t <= after.stamp_s + margin_s for t in resets):
            near += grew
        else:
            elsewhere += grew
    return near, elsewhere


def controller_figures(samples: list[StatusSample], arrivals: list[float]) -> list[Figure]:
    """The controller's period and latency figures; the max period from /arm/effort_command arrivals."""
    rate = _median(samples, "expected_rate_hz")
    deadline_ms = 1e3 * RateMonitor(rate).deadline_s if math.isfinite(rate) else math.nan
    target = f"ms (target {1e3 / rate:g} ± 0.5 ms)" if math.isfinite(rate) else "ms"
    gaps = np.diff(arrivals) if len(arrivals) >= 2 else np.array([math.nan])
    return [
        ("controller period p50 (node, median of its 1 Hz reports)",
         1e3 * _median(samples, "control_period_p50_s"), "ms"),
        ("controller period p99 (node, median of its 1 Hz reports)",
         1e3 * _median(samples, "control_period_p99_s"), target),
        ("controller period p99 (node, worst of its 1 Hz reports)",
         1e3 * _worst(samples, "control_period_p99_s"), target),
        ("controller period max (/arm/effort_command arrivals here)", 1e3 * float(gaps.max()), "ms"),
        ("controller step rate (node, median of its 1 Hz reports)", _median(samples, "control_rate_hz"),
         f"Hz (contract {rate:g} Hz)"),
        ("controller steps in the window", _growth(samples, "control_steps"), "steps"),
        ("controller missed deadlines in the window", _growth(samples, "control_deadline_misses"),
         f"count (period > {deadline_ms:g} ms)"),
        ("observation -> executed command latency p50", 1e3 * _median(samples, "command_latency_p50_s"),
         "ms (target <= 50 ms)"),
        ("observation -> executed command latency p99", 1e3 * _median(samples, "command_latency_p99_s"), "ms"),
    ]


def rate_figures(window: Window, rates: Mapping[str, float], nodes: int) -> list[Figure]:
    """One "rate /topic" per rated contract topic: arrivals per second of the window."""
    figures = []
    for name, contract_hz in rates.items():
        achieved = len(window.arrivals[name]) / window.duration_s
        unit = (f"Hz (contract {contract_hz:g} Hz per node, {nodes} nodes)" if name == DIAGNOSTICS
                else f"Hz (contract {contract_hz:g} Hz)")
        figures.append((f"rate {name}", achieved, unit))
    return figures


def loop_figures(statuses: Mapping[str, list[StatusSample]]) -> list[Figure]:
    """Each node's own loop rate (its RateMonitor) against the rate it expects."""
    return [(f"loop rate {name}", _median(samples, "rate_hz"),
             f"Hz (expected {_median(samples, 'expected_rate_hz'):g} Hz)")
            for name, samples in sorted(statuses.items())]


def window_figures(window: Window, rates: Mapping[str, float], nodes: int) -> list[Figure]:
    """Every realtime figure of one measurement window."""
    controller = window.statuses.get(CONTROLLER, [])
    sim = window.statuses.get(CELL_SIM, [])
    latency = np.asarray(window.image_latency_s) if window.image_latency_s else np.array([math.nan])
    resets = reset_times(sim)
    near_reset, elsewhere = misses_near_resets(controller, resets)
    return [
        *controller_figures(controller, window.arrivals["/arm/effort_command"]),
        ("controller missed deadlines within 1 s of a trial reset", near_reset,
         f"count ({len(resets)} resets in the window)"),
        ("controller missed deadlines elsewhere", elsewhere, "count (steady trial execution)"),
        ("camera frame stamp -> receipt here p50", 1e3 * float(np.median(latency)), "ms (transport of image_raw)"),
        ("realtime factor (cell_sim sim s / wall s)", realtime_factor(sim), "(target >= 1.0)"),
        ("cell_sim control periods dropped (overrun) in the window", _growth(sim, "overrun_steps"), "steps"),
        *rate_figures(window, rates, nodes),
        *loop_figures(window.statuses),
    ]


class CpuMeter:
    """CPU time of the cell's processes, of this process and of the whole machine over the window.

    Args:
        pids: node name -> process id (each node's own process; what it spawned is not counted).
    """

    def __init__(self, pids: Mapping[str, int]) -> None:
        self.pids = dict(pids)
        self._start: tuple[float, dict[str, float], float, tuple[float, float]] | None = None
        self._stop: tuple[float, dict[str, float], float, tuple[float, float]] | None = None

    @staticmethod
    def process_seconds(pid: int) -> float:
        """s of user + system CPU of one process (NaN once it is gone)."""
        try:
            text = Path(f"/proc/{pid}/stat").read_text(encoding="ascii")
        except OSError:
            return math.nan
        fields = text.rsplit(")", 1)[1].split()  # after "pid (comm)": field 3 (state) is fields[0]
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    @staticmethod
    def machine_seconds() -> tuple[float, float]:
        """(busy, stolen): s of CPU all cores spent running (user, nice, system, irq, softirq) and
        s the hypervisor took from them, since boot."""
        values = [int(v) for v in Path("/proc/stat").read_text(encoding="ascii").split("\n", 1)[0].split()[1:9]]
        user, nice, system, _, _, irq, softirq, steal = values
        tick = os.sysconf("SC_CLK_TCK")
        return (user + nice + system + irq + softirq) / tick, steal / tick

    def _snapshot(self) -> tuple[float, dict[str, float], float, tuple[float, float]]:
        own = os.times()
        return (time.monotonic(), {name: self.process_seconds(pid) for name, pid in self.pids.items()},
                own.user + own.system, self.machine_seconds())

    def start(self) -> None:
        self._start = self._snapshot()

    def stop(self) -> None:
        self._stop = self._snapshot()

    def figures(self) -> list[Figure]:
        """Shares of the machine's cores, % (100 % = all of them), over the window."""
        if self._start is None or self._stop is None:
            return []
        cores = os.cpu_count() or 1
        wall = self._stop[0] - self._start[0]
        nodes = {name: self._stop[1][name] - self._start[1][name] for name in self.pids}
        cell = sum(nodes.values())
        probe = self._stop[2] - self._start[2]
        busy, stolen = (after - before for after, before in zip(self._stop[3], self._start[3]))
        unit = f"% of {cores} cores"
        return [
            ("CPU, whole machine busy", 100.0 * busy / (wall * cores), unit),
            ("CPU, stolen by the hypervisor", 100.0 * stolen / (wall * cores), unit),
            ("CPU, the cell's nodes", 100.0 * cell / (wall * cores), unit),
            *[(f"CPU, {name}", 100.0 * nodes[name] / wall, "% of one core") for name in CPU_NODES if name in nodes],
            ("CPU, this probe (subscribes every rated topic)", 100.0 * probe / (wall * cores), unit),
            ("CPU, other work on the machine", 100.0 * (busy - cell - probe) / (wall * cores), unit),
        ]


# ----- realtime run ---------------------------------------------------------------------------------

def _measure(client: Any, window: Window, cpu: CpuMeter, spin_until: Callable[[Callable[[], bool], float], bool],
             config: CellBenchConfig, log_path: Path) -> int:
    """Start a trial, settle, then hold the window open for ``realtime_s``; the number of trials started."""
    if not spin_until(client.ready, config.ready_timeout_s):
        tail = log_path.read_text(encoding="utf-8")[-3000:]
        raise RuntimeError(f"start_trial not served within {config.ready_timeout_s:g} s; cell log tail:\n{tail}")
    start_trial(client, spin_until, 1)
    trials = 1
    spin_until(lambda: False, config.warmup_s)
    window.start()
    cpu.start()
    end = window.opened_s + config.realtime_s
    while time.monotonic() < end:
        results = len(client.results)
        spin_until(lambda: len(client.results) > results, end - time.monotonic())
        if len(client.results) > results and time.monotonic() < end:
            trials += 1
            start_trial(client, spin_until, trials)  # keep the cell working: the next trial
    cpu.stop()
    window.stop()
    return trials


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def dds_port_range(domain_id: int) -> range:
    """The ports Fast DDS derives for a domain (7400 + 250 * domain, 250 of them); its shared-memory
    port segments are named after them (``fastrtps_port<N>``)."""
    return range(7400 + 250 * domain_id, 7400 + 250 * (domain_id + 1))


def cell_shm_entries(names: list[str], segment: str, domain_id: int) -> list[str]:
    """The /dev/shm names that are the cell's: its device segment and Fast DDS port segments of its domain."""
    ports = dds_port_range(domain_id)
    found = []
    for name in names:
        match = re.fullmatch(r"(?:sem\.)?fastrtps_port(\d+)(?:_el|_mutex)?", name)
        if name.startswith(segment) or (match is not None and int(match.group(1)) in ports):
            found.append(name)
    return found


def _leftovers(pids: Mapping[str, int], segment: str, domain_id: int, grace_s: float = 5.0) -> tuple[int, int]:
    """(process groups of the cell still alive ``grace_s`` after shutdown, /dev/shm entries of the cell);
    the device segment's entries are removed. What a node spawned (multiprocessing's resource tracker)
    is killed with its group by the launcher and needs a moment to be reaped."""
    deadline = time.monotonic() + grace_s
    while any(_group_alive(pid) for pid in pids.values()) and time.monotonic() < deadline:
        time.sleep(0.05)
    alive = sum(_group_alive(pid) for pid in pids.values())
    entries = cell_shm_entries(os.listdir("/dev/shm"), segment, domain_id)
    for name in entries:
        if name.startswith(segment):
            (Path("/dev/shm") / name).unlink(missing_ok=True)
    return alive, len(entries)


def run_realtime_cell(config: CellBenchConfig, policy: str = DEFAULT_POLICY,
                      viewer: Callable[[Any, Path], Any] | None = None) -> list[Figure]:
    """Launch the cell, measure one window, stop the cell; the realtime figures.

    Args:
        config: what to run.
        policy: what the policy nodes run, a name of facet0_policy.presets.POLICIES (FileNotFoundError
            when its checkpoints are neither paths nor shipped).
        viewer: ``(description, work_dir) -> (description, watching)``: the cell to launch instead, and a
            context manager held open from the launch to the shutdown (bench_viewer: the viewer and a client).
    """
    options = RunOptions(task=config.task, trials=1, mode="realtime", seed=config.seed, record=False,
                         trial_timeout_s=config.trial_timeout_s, policy=resolve_policy(policy))
    segment = new_session_name("facet0_bench")
    domain_id = domain_id_for_process(os.getpid())
    domain = {"ROS_DOMAIN_ID": str(domain_id), **TRANSPORT_ENV}
    window = Window()
    started = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="facet0_bench_cell_") as work:
        work_dir = Path(work)
        description = load_cell_description(realtime_description(options, work_dir, params_dir() / "cell.yaml",
                                                                  segment))
        log_path = work_dir / "cell.log"
        description, watching = viewer(description, work_dir) if viewer else (description, nullcontext())
        # ros_session: Ctrl-C and SIGTERM raise KeyboardInterrupt here, so the finally stops the cell.
        with open(log_path, "w", encoding="utf-8") as log, environment(domain), \
                ros_session("bench_cell_probe") as (context, node):
            launcher = Launcher(description, output=log, env={**os.environ, "MUJOCO_GL": "egl"})
            executor = make_executor(context)
            executor.add_node(node)
            probe = CellProbe(node, window)
            client = TrialClient(node)
            cpu = CpuMeter({})
            try:
                launcher.start()
                cpu = CpuMeter(launcher.pids())
                with watching:
                    trials = _measure(client, window, cpu, spinner(executor), config, log_path)
            finally:
                launcher.shutdown()
                executor.shutdown(timeout_sec=1.0)
                alive, entries = _leftovers(launcher.pids(), segment, domain_id)
    return [
        *window_figures(window, probe.rates, len(description.nodes)),
        *cpu.figures(),
        ("trials started", float(trials), f"(task {config.task}, first seed {config.seed}, policy {policy})"),
        ("measured window", window.duration_s, "s"),
        ("launch + settle + window + shutdown", time.monotonic() - started, "s wall"),
        ("cell process groups still alive (5 s grace after shutdown)", float(alive), "(expected 0)"),
        ("cell /dev/shm entries left after shutdown", float(entries), "(expected 0)"),
    ]


# ----- lockstep run ---------------------------------------------------------------------------------

@contextmanager
def quiet_loggers(nodes: list[Any]) -> Iterator[None]:
    """The nodes' loggers at ERROR inside the block (their trial progress is not a figure)."""
    loggers = [node.get_logger() for node in nodes]
    previous = [logger.get_effective_level() for logger in loggers]
    for logger in loggers:
        logger.set_level(LoggingSeverity.ERROR)
    try:
        yield
    finally:
        for logger, level in zip(loggers, previous):
            logger.set_level(level)


def run_lockstep_cell(config: CellBenchConfig) -> list[Figure]:
    """Sim seconds per wall second of the in-process cell over ``lockstep_span_s`` from a trial's start."""
    holder: dict[str, Any] = {}

    def client_node(context: Any) -> Any:
        node = sim_time_node("bench_cell_client", context)
        holder["client"] = TrialClient(node)
        return node

    lockstep = LockstepConfig(task=config.task, base_seed=config.seed, trial_timeout_s=config.lockstep_span_s + 5.0)
    with environment(TRANSPORT_ENV):
        with LockstepCell(lockstep, extra_nodes=(client_node,)) as cell, quiet_loggers(list(cell.nodes.values())):
            client = holder["client"]
            if not cell.settle(client.ready, 30.0):
                raise RuntimeError("lockstep: start_trial not served within 30 s")
            start_trial(client, cell.run_until, 1)
            sim_start, wall_start = cell.time_s, time.perf_counter()
            cell.run_for(config.lockstep_span_s)
            wall = time.perf_counter() - wall_start
            sim = cell.time_s - sim_start
            periods = round(sim / cell.sim.core.control_period)
    return [
        (f"lockstep {config.task}: sim s per wall s", sim / wall, f"over {sim:.1f} s of sim time from the trial start"),
        ("lockstep: wall time per control period", 1e3 * wall / periods,
         "ms (every node, one process)"),
    ]


def run() -> list[Figure]:
    config = CellBenchConfig.from_environment()
    return [*run_realtime_cell(config), *run_lockstep_cell(config)]
