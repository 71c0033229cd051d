"""The hang watchdog's relay (started by tests/conftest.py): passes faulthandler's dump of a hung test run through
to stderr, adds the native stacks (gdb, where installed), ends the run, and closes with a short summary.

A hang in native code shows in the Python stacks only as the call that never returned; which lock it waits on is in
the native stacks, and a CI log keeps only its tail. So the summary comes last: one line per thread, innermost frame
first, then the hung test's id.

Usage: ``python watchdog_relay.py PID`` with faulthandler's output on stdin; it exits at end of input.
"""
from __future__ import annotations

import os
import re
import select
import shutil
import signal
import subprocess
import sys
from typing import TextIO

DUMP_HEADER = re.compile(r"^Timeout \(\d+:\d\d:\d\d\)!")
_PY_THREAD = re.compile(r"^(Current thread|Thread) (0x[0-9a-f]+)")
_PY_FRAME = re.compile(r'^\s+File "(.+)", line (\d+) in (\S+)')
_TEST_FRAME = re.compile(r'File "<test (.+)>"')
_GDB_THREAD = re.compile(r"^Thread (\d+) \(.*?LWP (\d+)\)")
_GDB_FRAME = re.compile(r"^#\d+\s+(?:0x[0-9a-f]+ in )?(.+?) \(")
# libc's and CPython's own frames: the first one says how a thread waits (kept), the rest say nothing more
_PLUMBING = re.compile(r"^(_|futex|pthread|syscall|clone|start_thread|Py|cfunction|method_vectorcall|"
                       r"call_function|function_code_fastcall|slot_tp|vectorcall|object_vacall)")
_QUIET_S = 1.0  # a dump is complete once faulthandler has written nothing for this long
FRAMES_PER_LINE = 5


def _short_native(name: str) -> str:
    """``ns::Class<T>::method`` -> ``Class::method``: the part that says what waits."""
    name = re.sub(r"<[^<>]*>", "", re.sub(r"<[^<>]*>", "", name))
    parts = [p for p in name.split("::") if p]
    return "::".join(parts[-2:]) if parts else name


def summarize_python(dump: str) -> list[str]:
    """One line per thread of a faulthandler dump: its innermost frames, innermost first."""
    lines, thread, frames = [], "", []
    for line in dump.splitlines() + [""]:
        header, frame = _PY_THREAD.match(line), _PY_FRAME.match(line)
        if frame:
            frames.append(f"{frame.group(3)} ({os.path.basename(frame.group(1))}:{frame.group(2)})")
        elif thread and (header or not line.strip()):
            lines.append(f"python {thread}: " + " < ".join(frames[:FRAMES_PER_LINE]))
            thread, frames = "", []
        if header:
            thread = ("main? " if header.group(1) == "Current thread" else "") + header.group(2)
    return lines


def summarize_native(gdb_output: str) -> list[str]:
    """One line per thread of gdb's ``thread apply all bt``: its innermost named frames, innermost first."""
    lines, thread, frames = [], "", []
    for line in gdb_output.splitlines() + [""]:
        header, frame = _GDB_THREAD.match(line), _GDB_FRAME.match(line)
        if frame and thread:
            name = _short_native(frame.group(1))
            if not frames or (not _PLUMBING.match(name) and name not in frames):
                frames.append(name)
        elif thread and (header or not line.strip()):
            lines.append(f"native {thread}: " + " < ".join(frames[:FRAMES_PER_LINE]))
            thread, frames = "", []
        if header:
            thread = f"thread {header.group(1)} (lwp {header.group(2)})"
    return lines


def hung_test(dump: str) -> str:
    """The test id the dump's named frame carries, or 'unknown'."""
    match = _TEST_FRAME.search(dump)
    return match.group(1) if match else "unknown"


def native_stacks(pid: int, timeout_s: float = 60.0) -> str:
    """gdb's backtrace of every thread of ``pid``, or '' without gdb."""
    gdb = shutil.which("gdb")
    if gdb is None:
        return ""
    try:
        result = subprocess.run([gdb, "-p", str(pid), "-batch", "-nx", "-ex", "set pagination off",
                                 "-ex", "thread apply all bt 30"], capture_output=True, text=True, timeout=timeout_s)
    except (subprocess.TimeoutExpired, OSError) as error:
        return f"gdb failed: {error}"
    return result.stdout


class _LineReader:
    """Lines from a file descriptor, read as they come (no buffering past what has been asked for)."""

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self._pending = b""
        self._ready: list[str] = []
        self.ended = False

    def readline(self, quiet_s: float | None = None) -> str | None:
        """The next line; None at end of input or, with ``quiet_s``, after that long without input."""
        while not self._ready and not self.ended:
            if quiet_s is not None and not select.select([self.fd], [], [], quiet_s)[0]:
                return None
            chunk = os.read(self.fd, 65536)
            if not chunk:
                self.ended = True
                if self._pending:
                    self._ready.append(self._pending.decode(errors="replace"))
                break
            *complete, self._pending = (self._pending + chunk).split(b"\n")
            self._ready.extend(line.decode(errors="replace") + "\n" for line in complete)
        return self._ready.pop(0) if self._ready else None


def relay(pid: int, fd: int, out: TextIO) -> int:
    """Copy ``fd`` to ``out``; on a watchdog dump, add native stacks, SIGKILL ``pid`` and summarise.

    Returns 1 when a dump came through, else 0.
    """
    reader = _LineReader(fd)
    while (line := reader.readline()) is not None:
        out.write(line)
        out.flush()
        if DUMP_HEADER.match(line):
            break
    else:
        return 0
    dump = [line]
    while (line := reader.readline(quiet_s=_QUIET_S)) is not None:
        out.write(line)
        dump.append(line)
    native = native_stacks(pid)
    out.write(native)
    try:
        os.kill(pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    text = "".join(dump)
    out.write("\n==== watchdog summary (innermost frame first; full stacks above) ====\n")
    out.write("\n".join(summarize_native(native) + summarize_python(text)) + "\n")
    out.write(f"==== watchdog: {hung_test(text)} hung past its timeout; the run was ended ====\n")
    out.flush()
    return 1


if __name__ == "__main__":
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C at the terminal is pytest's to handle; end of input ends this
    sys.exit(relay(int(sys.argv[1]), sys.stdin.fileno(), sys.stderr))
