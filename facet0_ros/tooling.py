"""What the command-line tools (``facet0 bag``, ``facet0 topic``, ``cell check``, ``demos``) share: the
one-line user error, an integer option in a range, a tool's own ROS session, spinning a node for a while,
message classes by type name."""
from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from contextlib import contextmanager
from typing import Any, Callable, Iterator

from facet0_ros.contract import import_message_type
from facet0_sim.tasks import TASKS


class ToolError(Exception):
    """Input a tool cannot use (a bag, topic or type); the message is one line meant for the user."""


# Errors the tools turn into one line on stderr and exit status 1, never a traceback.
USER_ERRORS: tuple[type[BaseException], ...] = (ToolError, ValueError, KeyError, OSError)


def guarded(prog: str, func: Callable[[Any], int]) -> Callable[[Any], int]:
    """``func`` as a command: a user error prints ``prog: error: ...`` (one line) and returns 1."""

    def command(args: Any) -> int:
        try:
            return int(func(args) or 0)
        except USER_ERRORS as exc:
            message = str(exc.args[0] if isinstance(exc, KeyError) and exc.args else exc)
            print(f"{prog}: error: {message.splitlines()[0] if message else type(exc).__name__}", file=sys.stderr)
            return 1

    return command


def int_in_range(name: str, low: int, high: int) -> Callable[[str], int]:
    """An argparse ``type`` for an integer option in [low, high]; the error names the option and the range."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {text!r}") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"{name} = {value} out of range [{low}, {high}]")
        return value
    return parse


ALL_TASKS = "all"


def task_selection(text: str) -> tuple[str, ...]:
    """An argparse ``type`` for ``--task``: one task name, or ``all``; a typo names the closest task."""
    if text == ALL_TASKS:
        return TASKS.names()
    try:
        TASKS.get(text)
    except KeyError as error:
        raise argparse.ArgumentTypeError(str(error.args[0])) from None
    return (text,)


def message_class(type_name: str) -> type:
    """The Python class of ``pkg/msg/Type``; ToolError if it is not installed."""
    try:
        return import_message_type(type_name)
    except (ImportError, ValueError) as exc:
        raise ToolError(f"unknown message type {type_name!r} ({exc})") from None


@contextmanager
def ros_session(node_name: str) -> Iterator[tuple[Any, Any]]:
    """``(context, node)`` on ROS_DOMAIN_ID; Ctrl-C and SIGTERM raise KeyboardInterrupt in the
    main thread (not a context shutdown), so a tool can stop cleanly and print its summary."""
    import rclpy  # noqa: PLC0415 (the bag and topic tools load without rclpy until a tool runs)
    from rclpy.context import Context  # noqa: PLC0415 (the bag and topic tools load without rclpy until a tool runs)
    from rclpy.signals import SignalHandlerOptions  # noqa: PLC0415 (the bag and topic tools load without rclpy until a tool runs)

    context = Context()
    rclpy.init(
        context=context,
        domain_id=int(os.environ.get("ROS_DOMAIN_ID", "0")),
        signal_handler_options=SignalHandlerOptions.NO,
    )
    previous = signal.signal(signal.SIGTERM, _raise_keyboard_interrupt)
    node = rclpy.create_node(node_name, context=context, start_parameter_services=False)
    try:
        yield context, node
    finally:
        signal.signal(signal.SIGTERM, previous)
        node.destroy_node()
        context.try_shutdown()


def _raise_keyboard_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def spin_for(node: Any, seconds: float, until: Callable[[], bool] | None = None) -> None:
    """Spin ``node`` alone for ``seconds`` of wall time, or until ``until()`` is true."""
    from rclpy.executors import SingleThreadedExecutor  # noqa: PLC0415 (the bag and topic tools load without rclpy until a tool runs)

    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    deadline = time.monotonic() + seconds
    try:
        while time.monotonic() < deadline and not (until and until()):
            executor.spin_once(timeout_sec=min(0.05, max(0.0, deadline - time.monotonic())))
    finally:
        executor.remove_node(node)
        executor.shutdown(timeout_sec=0.5)
