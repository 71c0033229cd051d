"""What the command-line tools (``facet0 bag``, ``facet0 topic``, ``cell check``, ``run``, ``demos``) share: the
one-line user error, an integer option in a range, ``--policy`` and its checkpoints, a success rate with its
confidence interval, a tool's own ROS session, spinning a node for a while, message classes by type name."""
from __future__ import annotations

import argparse
import dataclasses
import math
import os
import signal
import sys
import time
from contextlib import contextmanager
from typing import Any, Callable, Iterator

from facet0_policy.presets import (
    DEFAULT_LEARNED,
    DEFAULT_POLICY,
    POLICIES,
    ResolvedPolicy,
    require_backends,
    resolve_policy,
)
from facet0_sim.tasks import TASKS
from msg_schemas.contract import import_message_type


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
    return _in_range(name, low, high, int, "an integer")


def float_in_range(name: str, low: float, high: float) -> Callable[[str], float]:
    """An argparse ``type`` for a number option in [low, high] (NaN is out of range); the error names the option and
    the range."""
    return _in_range(name, low, high, float, "a number")


def _in_range(name: str, low: Any, high: Any, convert: Callable[[str], Any], noun: str) -> Callable[[str], Any]:
    def parse(text: str) -> Any:
        try:
            value = convert(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be {noun}, got {text!r}") from None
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


def policy_name(text: str) -> str:
    """An argparse ``type`` for ``--policy``: a name of facet0_policy.presets.POLICIES; a typo names the closest."""
    try:
        POLICIES.get(text)
    except KeyError as error:
        raise argparse.ArgumentTypeError(str(error.args[0])) from None
    return text


def add_policy_arguments(parser: argparse.ArgumentParser) -> None:
    """``--policy NAME``, ``--checkpoint DIR`` (the coarse slot's) and ``--refinement-checkpoint DIR``."""
    parser.add_argument("--policy", type=policy_name, default=DEFAULT_POLICY,
                        help=f"the policy by name: {', '.join(POLICIES.names())} (default: {DEFAULT_POLICY}; "
                             f"learned: an alias of {DEFAULT_LEARNED})")
    parser.add_argument("--checkpoint", default=None, metavar="DIR",
                        help="the coarse policy's checkpoint folder instead of the policy's own (a path, or a "
                             "shipped checkpoint's name)")
    parser.add_argument("--refinement-checkpoint", default=None, metavar="DIR",
                        help="the refinement slot's checkpoint folder instead of the policy's own")
    parser.add_argument("--guidance-scale", type=float, default=None, metavar="S",
                        help="classifier-free guidance scale of a value-refined coarse policy, [0, 10], instead "
                             "of the policy's own (0: unguided)")


def policy_from_args(args: argparse.Namespace, registered: Any = None) -> ResolvedPolicy:
    """The policy ``--policy`` / ``--checkpoint`` / ``--refinement-checkpoint`` name, its backends registered.

    Args:
        args: parsed with :func:`add_policy_arguments`.
        registered: the backend names to check against (default: the installed packages' registry).

    Raises:
        KeyError, ValueError, FileNotFoundError: an unknown name, a checkpoint for a backend without
            weights, a checkpoint that is not there, a backend no package registers (one line each).
    """
    policy = resolve_policy(args.policy, args.checkpoint, args.refinement_checkpoint)
    scale = getattr(args, "guidance_scale", None)
    if scale is not None:
        if not (math.isfinite(scale) and 0.0 <= scale <= 10.0):
            raise ValueError(f"--guidance-scale {scale}: allowed [0, 10]")
        policy = dataclasses.replace(policy, guidance_scale=scale)
    if registered is None:
        from facet0_policy.interface import default_backends  # noqa: PLC0415 (reads the entry points: only when a command runs)

        registered = default_backends()
    require_backends(policy, registered)
    return policy


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval of a success rate ``successes / n`` (z = 1.96: 95 %); 8/10 -> (0.490, 0.943).

    Args:
        successes: [0, n]; n: trials, >= 1; z: the normal quantile of the confidence level.
    """
    if n < 1 or not 0 <= successes <= n:
        raise ValueError(f"wilson_interval: {successes} successes of {n} trials, need 0 <= successes <= n, n >= 1")
    p, z2 = successes / n, z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def format_rate(successes: int, n: int) -> str:
    """``84% [71-92]``: the rate and its 95 % Wilson interval, in percent."""
    low, high = wilson_interval(successes, n)
    return f"{successes / n:.0%} [{100 * low:.0f}-{100 * high:.0f}]"


def policy_line(policy: str, checkpoint: str, refinement_checkpoint: str) -> str:
    """``policy NAME`` and its checkpoints, one line above a results table."""
    folders = [f"{slot} checkpoint {path}" for slot, path in (("coarse", checkpoint),
                                                               ("refinement", refinement_checkpoint)) if path]
    return f"policy {policy}" + (f" ({', '.join(folders)})" if folders else "")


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
