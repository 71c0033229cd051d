"""The executor every realtime process spins: rclpy's EventsExecutor, or the SingleThreadedExecutor.

The EventsExecutor (``rclpy.experimental``) queues middleware events in C++ instead of rebuilding
a wait set in Python on every pass; on this 2-core machine it dispatches a 500 Hz topic with about
a third of the CPU of the SingleThreadedExecutor, which is what lets nine node processes, a
recorder and a probe share two cores (figures in docs/runtime.md). ``FACET0_EXECUTOR=single``
selects the SingleThreadedExecutor instead, to rule the executor out when debugging. The recorder
always spins a SingleThreadedExecutor: the EventsExecutor cannot call a subscription callback that
takes the ``MessageInfo`` (it raises ``SystemError``), and the recorder needs its source stamps. Lockstep
keeps its own ordered SingleThreadedExecutor (``facet0_ros.lockstep``): its determinism rests on
the order of dispatch, which the EventsExecutor does not fix.

The EventsExecutor's own ``spin()`` in the Jazzy wheels busy-loops without dispatching anything
(seen: 100 % of a core, no callback run, signals ignored), so :func:`spin` drives ``spin_once``.
"""
from __future__ import annotations

import os
import threading
from typing import Any, Mapping

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor

from facet0_ros.plumbing.signals import StopRequest

EXECUTOR_ENV = "FACET0_EXECUTOR"
EXECUTOR_KINDS = ("events", "single")
_SPIN_TIMEOUT_S = 0.1


def executor_kind(environ: Mapping[str, str] = os.environ) -> str:
    """The executor kind FACET0_EXECUTOR names (default ``events``).

    Raises:
        ValueError: on a value other than those in EXECUTOR_KINDS.
    """
    kind = environ.get(EXECUTOR_ENV, "") or "events"
    if kind not in EXECUTOR_KINDS:
        raise ValueError(f"{EXECUTOR_ENV} = {kind!r}, allowed {EXECUTOR_KINDS}")
    return kind


def make_executor(context: Any = None, kind: str | None = None) -> Any:
    """A new executor of ``kind`` (default: :func:`executor_kind`) on ``context`` (default: the global one)."""
    kind = kind or executor_kind()
    if kind == "events":
        return EventsExecutor(context=context)

    return SingleThreadedExecutor(context=context)


def spin(executor: Any, context: Any = None, stop: StopRequest | threading.Event | None = None) -> None:
    """Dispatch callbacks until ``context`` shuts down (or ``stop`` is set).

    Raises:
        KeyboardInterrupt, rclpy.executors.ExternalShutdownException: as the executor raises them.
    """
    while rclpy.ok(context=context) and not (stop is not None and stop.is_set()):
        executor.spin_once(timeout_sec=_SPIN_TIMEOUT_S)
