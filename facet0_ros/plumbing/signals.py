"""Stop requests from signals, safe in a signal handler (what a node process and the launcher stop on), and
SIGTERM as Ctrl-C for a command."""
from __future__ import annotations

import math
import signal
import time
from contextlib import contextmanager
from typing import Any, Iterator, Sequence

_REPEAT_S = 0.5  # stop signals closer together than this are one request (a dying launcher sends a burst)
# s from a node's stop request to SIGALRM ending it: past the launcher's SIGINT -> SIGTERM -> SIGKILL steps (5 s each)
SHUTDOWN_DEADLINE_S = 15.0


class StopRequest:
    """A stop asked for by a signal, set without a lock: safe to set from a signal handler.

    ``threading.Event.set`` takes a lock; a handler that runs while the main thread holds it, or a
    second signal arriving inside the first handler, deadlocks the process for good. A launcher that
    dies sends such a burst: the kernel delivers the parent-death signal each time a thread of the
    launcher's thread group exits (the child is handed to the next thread, then signalled again).
    """

    def __init__(self) -> None:
        self.requested_at: float | None = None  # time.monotonic() of the first request

    def set(self) -> None:
        if self.requested_at is None:
            self.requested_at = time.monotonic()

    def is_set(self) -> bool:
        return self.requested_at is not None


def stop_on_signals(signals: Sequence[signal.Signals] = (signal.SIGINT, signal.SIGTERM),
                    deadline_s: float = SHUTDOWN_DEADLINE_S) -> StopRequest:
    """A stop request the first of ``signals`` sets; a second one, ``_REPEAT_S`` or more later, raises
    KeyboardInterrupt (a shutdown that hangs). Signals closer together than that are one request.

    rclpy's own handler shuts the context down at once, under a callback still running: the callback's
    next publish or log then fails ("publisher's context is invalid") and the EventsExecutor can raise
    from ``spin_once``. With this request the spin loop ends between callbacks, and the node shuts down
    in order. The first request also arms ``deadline_s`` of SIGALRM (its default action ends the
    process): a shutdown stuck where no Python handler runs (the middleware's native code) still ends,
    so an orphaned node cannot outlive its launcher.
    """
    stop = StopRequest()

    def handle(signum: int, frame: Any) -> None:
        if stop.requested_at is None:
            stop.set()
            signal.alarm(max(1, math.ceil(deadline_s)))
        elif time.monotonic() - stop.requested_at >= _REPEAT_S:
            raise KeyboardInterrupt

    signal.signal(signal.SIGALRM, signal.SIG_DFL)
    for sig in signals:
        signal.signal(sig, handle)
    return stop


@contextmanager
def interrupt_on_sigterm() -> Iterator[None]:
    """While in the block, SIGTERM interrupts as Ctrl-C does (KeyboardInterrupt: the command's cleanup runs, its
    bags are closed); a SIGTERM after the first is ignored, so that cleanup is not cut short. Restored after."""
    interrupted = False

    def handle(signum: int, frame: Any) -> None:
        nonlocal interrupted
        if not interrupted:
            interrupted = True
            raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, handle)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
