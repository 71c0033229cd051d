"""Process launcher: start every node of a cell description as its own process, prefix its log, stop all cleanly.

Each node runs as ``EXECUTABLE [ARGS] --ros-args --params-file FILE`` in its own
process group, so a signal reaches the node and anything it spawned. Ctrl-C or SIGTERM to the
launcher, or any node exiting on its own, stops the whole cell: SIGINT to every node, then SIGTERM,
then SIGKILL, each after ``shutdown_timeout_s``. A node never outlives its launcher: each child
asks the kernel for SIGTERM when the launcher dies (``PR_SET_PDEATHSIG``), however it died, SIGKILL
included. The ROS wheels re-exec Python once at start-up
(ros-wheels-bootstrapper); the process id stays the same across that execve, and the launcher passes
its environment through, so a child started from an already bootstrapped launcher does not re-exec.
"""
from __future__ import annotations

import collections
import ctypes
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, TextIO

import yaml

from facet0_ros.plumbing.signals import StopRequest

# A node stopped by the very signal the launcher sent it has shut down as asked.
_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_POLL_S = 0.05
_LOG_TAIL_LINES = 20
_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
_PR_SET_CHILD_SUBREAPER = 36
_REAP_WAIT_S = 2.0  # at shutdown, how long to wait for what the nodes left behind to exit


def _die_with_parent(parent_pid: int) -> Callable[[], None]:
    """A ``preexec_fn``: SIGTERM this child when its parent dies (kept across the wheels' re-exec)."""
    def arrange() -> None:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0) != 0:
            os._exit(127)
        if os.getppid() != parent_pid:  # the parent died before the request was in place
            os._exit(1)
    return arrange


def _set_child_subreaper(on: bool) -> None:
    """Orphaned descendants are handed to this process instead of init (which, in a container, may never
    reap them: a node's helper process, e.g. multiprocessing's resource tracker, stayed a zombie)."""
    ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_CHILD_SUBREAPER, int(on), 0, 0, 0)


def _children_by_session(parent: int) -> dict[int, int]:
    """pid -> session id of every process whose parent is ``parent`` (zombies included)."""
    found = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            fields = Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == parent:
            found[int(entry)] = int(fields[3])
    return found


@dataclass(frozen=True)
class NodeSpec:
    """One node of the cell.

    Args:
        name: the node's name in the cell (its log prefix; the node's own ROS name is its executable's).
        executable: a console script (looked up beside the running Python first, then on PATH) or a path.
        params_file: its ROS 2 params file; relative paths are relative to the description's folder root.
        args: arguments placed before ``--ros-args``.
    """

    name: str
    executable: str
    params_file: Path | None = None
    args: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not self.name or not self.name.replace("_", "").isalnum():
            raise ValueError(f"NodeSpec.name {self.name!r}: expected letters, digits and underscores")
        if self.params_file is not None and not self.params_file.is_file():
            raise ValueError(f"node {self.name!r}: params_file {self.params_file} does not exist")

    def command(self) -> list[str]:
        """The argv that starts this node."""
        executable = self.executable
        beside_python = Path(sys.executable).parent / executable
        if beside_python.is_file():
            executable = str(beside_python)
        elif os.sep not in executable:
            executable = shutil.which(executable) or executable
        argv = [executable, *self.args, "--ros-args"]
        if self.params_file is not None:
            argv += ["--params-file", str(self.params_file)]
        return argv


@dataclass(frozen=True)
class CellDescription:
    """The nodes of a cell and how long each may take to stop.

    Args:
        nodes: in start order.
        shutdown_timeout_s: s, wait after SIGINT (and again after SIGTERM) before escalating.
    """

    nodes: tuple[NodeSpec, ...]
    shutdown_timeout_s: float = 5.0

    def __post_init__(self) -> None:
        if not self.nodes:
            raise ValueError("CellDescription.nodes is empty")
        names = [n.name for n in self.nodes]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ValueError(f"CellDescription.nodes: duplicate node names {duplicates}")
        if not 0.1 <= self.shutdown_timeout_s <= 60.0:
            raise ValueError(f"CellDescription.shutdown_timeout_s {self.shutdown_timeout_s} out of range [0.1, 60]")


def load_cell_description(path: Path | str, root: Path | None = None) -> CellDescription:
    """Read ``params/cell.yaml``: ``cell: {shutdown_timeout_s, nodes: [{name, executable, params_file, args}]}``.

    Args:
        path: the description file.
        root: folder that relative params_file paths start from (default: the file's parent's parent,
            i.e. the repository root for ``params/cell.yaml``).
    """
    path = Path(path)
    root = path.resolve().parent.parent if root is None else root
    with open(path, encoding="utf-8") as stream:
        raw = (yaml.safe_load(stream) or {}).get("cell")
    if not isinstance(raw, Mapping) or "nodes" not in raw:
        raise ValueError(f"{path}: expected a 'cell:' mapping with a 'nodes:' list")
    known = {"name", "executable", "params_file", "args"}
    nodes = []
    for entry in raw["nodes"]:
        unknown = sorted(set(entry) - known)
        if unknown:
            raise ValueError(f"{path}: node {entry.get('name')!r} has unknown keys {unknown}; known: {sorted(known)}")
        params = entry.get("params_file")
        nodes.append(NodeSpec(
            name=entry["name"], executable=entry["executable"],
            params_file=None if params is None else (root / params if not Path(params).is_absolute() else Path(params)),
            args=tuple(str(a) for a in entry.get("args", ())),
        ))
    return CellDescription(tuple(nodes), float(raw.get("shutdown_timeout_s", 5.0)))


@dataclass
class _Running:
    spec: NodeSpec
    process: subprocess.Popen
    reader: threading.Thread
    exit_code: int | None = None
    log_tail: collections.deque = field(default_factory=lambda: collections.deque(maxlen=_LOG_TAIL_LINES))


@dataclass(frozen=True)
class NodeDeath:
    """A node that exited while the cell was meant to run: its name, exit code and last log lines."""

    name: str
    exit_code: int
    log_tail: tuple[str, ...]

    def describe(self) -> str:
        how = f"signal {signal.Signals(-self.exit_code).name}" if self.exit_code < 0 else f"exit code {self.exit_code}"
        lines = "\n".join(f"  {line}" for line in self.log_tail) or "  (it logged nothing)"
        return f"node {self.name} died ({how}); the last lines of its log:\n{lines}"


@dataclass
class LaunchReport:
    """How the cell ended: each node's exit code and the node that brought it down, if any."""

    exit_codes: dict[str, int] = field(default_factory=dict)
    failed_node: str | None = None

    @property
    def ok(self) -> bool:
        return self.failed_node is None


class Launcher:
    """Runs a cell description: one process per node, prefixed logs, clean shutdown.

    Args:
        description: the nodes.
        output: where prefixed log lines go.
        env: the children's environment (default: this process's).
    """

    def __init__(self, description: CellDescription, output: TextIO = sys.stdout,
                 env: Mapping[str, str] | None = None) -> None:
        self.description = description
        self._output = output
        self._env = {**(os.environ if env is None else env), "PYTHONUNBUFFERED": "1",
                     "RCUTILS_COLORIZED_OUTPUT": "0"}
        self._lock = threading.Lock()
        self._running: list[_Running] = []
        self._stop = StopRequest()  # set from a signal handler: no lock

    def log(self, name: str, line: str) -> None:
        """Write one line with its ``[name]`` prefix."""
        with self._lock:
            self._output.write(f"[{name}] {line.rstrip()}\n")
            self._output.flush()

    def pids(self) -> dict[str, int]:
        return {r.spec.name: r.process.pid for r in self._running}

    def request_stop(self) -> None:
        """Ask ``run`` to shut the cell down (thread- and signal-safe)."""
        self._stop.set()

    def start(self) -> None:
        """Start every node, in description order (call from the thread that lives as long as the launcher:
        the kernel's parent-death signal follows the thread that started a child). Until :meth:`shutdown`,
        this process is the subreaper of what the nodes start, and the shutdown reaps what a dead node left behind
        (not each poll: a scan of /proc costs about 1 ms)."""
        _set_child_subreaper(True)
        for spec in self.description.nodes:
            process = subprocess.Popen(
                spec.command(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                env=self._env, start_new_session=True, text=True, bufsize=1,
                preexec_fn=_die_with_parent(os.getpid()),
            )
            log_tail: collections.deque = collections.deque(maxlen=_LOG_TAIL_LINES)
            reader = threading.Thread(target=self._forward, args=(spec.name, process.stdout, log_tail), daemon=True)
            reader.start()
            self._running.append(_Running(spec, process, reader, log_tail=log_tail))
            self.log("launcher", f"started {spec.name} (pid {process.pid}): {' '.join(spec.command())}")

    def _forward(self, name: str, stream: Any, log_tail: collections.deque) -> None:
        for line in stream:
            log_tail.append(line.rstrip())
            self.log(name, line)
        stream.close()

    def first_death(self) -> NodeDeath | None:
        """The first node found to have exited (none should while the cell runs), or None."""
        for running in self._running:
            code = running.process.poll()
            if code is not None:
                running.exit_code = code
                running.reader.join(timeout=1.0)  # its last lines are what tell why
                return NodeDeath(running.spec.name, code, tuple(running.log_tail))
        return None

    def run(self) -> LaunchReport:
        """Start the cell and supervise it until a stop request or a node exits; then stop everything."""
        report = LaunchReport()
        previous = {sig: signal.signal(sig, lambda *_: self.request_stop()) for sig in _STOP_SIGNALS}
        try:
            self.start()
            report.failed_node = self._supervise()
        finally:
            self.shutdown()
            for sig, handler in previous.items():
                signal.signal(sig, handler)
        report.exit_codes = {r.spec.name: r.exit_code for r in self._running}
        return report

    def _supervise(self) -> str | None:
        while not self._stop.is_set():
            time.sleep(_POLL_S)
            death = self.first_death()
            if death is not None:
                self.log("launcher", f"{death.describe()}\nstopping the cell")
                return death.name
        self.log("launcher", "stop requested; shutting the cell down")
        return None

    def shutdown(self) -> None:
        """SIGINT every live node's process group, then SIGTERM, then SIGKILL; reap all of them and what they left."""
        timeout = self.description.shutdown_timeout_s
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            alive = [r for r in self._running if r.process.poll() is None]
            if not alive:
                break
            if sig != signal.SIGINT:
                self.log("launcher", f"{', '.join(r.spec.name for r in alive)} still running: {sig.name}")
            for running in alive:
                self._signal_group(running.process, sig)
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline and any(r.process.poll() is None for r in alive):
                time.sleep(_POLL_S)
        for running in self._running:
            running.exit_code = running.process.wait()
            running.reader.join(timeout=1.0)
            self.log("launcher", f"{running.spec.name} exited with code {running.exit_code}")
        # What the nodes started gets time to end on its own: a killed cell_sim's resource tracker unlinks its
        # shared memory, and SIGKILL of its group at once left the segment in /dev/shm.
        left = self.reap_orphans(_REAP_WAIT_S)
        if left:
            self.log("launcher", f"processes the nodes started still running after {_REAP_WAIT_S:g} s: {left}; SIGKILL")
        for running in self._running:
            self._signal_group(running.process, signal.SIGKILL)  # whatever is still left in a node's group
        self.reap_orphans(_REAP_WAIT_S if left else 0.0)
        _set_child_subreaper(False)

    def reap_orphans(self, wait_s: float = 0.0) -> list[int]:
        """Reap the exited processes that a node started and the kernel handed to this subreaper (those of a
        node's session, never another child of this process), for up to ``wait_s``; the pids still running."""
        sessions = {r.process.pid for r in self._running}
        deadline = time.monotonic() + wait_s
        while True:
            orphans = [pid for pid, session in _children_by_session(os.getpid()).items()
                       if session in sessions and pid not in sessions]
            running = [pid for pid in orphans if not _reaped(pid)]
            if not running or time.monotonic() >= deadline:
                return running
            time.sleep(_POLL_S)

    @staticmethod
    def _signal_group(process: subprocess.Popen, sig: signal.Signals) -> None:
        try:
            os.killpg(process.pid, sig)
        except ProcessLookupError:
            pass


def _reaped(pid: int) -> bool:
    """Reap ``pid`` if it has exited; False while it runs."""
    try:
        done, _ = os.waitpid(pid, os.WNOHANG)
    except ChildProcessError:
        return True
    return done == pid


def clean_exit(code: int) -> bool:
    """0, or death by the stop signal the launcher sent (a node still starting up has no handler yet)."""
    return code == 0 or -code in _STOP_SIGNALS
