"""``facet0 topic``: list, echo, hz, bw, info, pub (as the ros2 commands of the same names) and
check (the live graph against the topic contract)."""
from __future__ import annotations

import argparse
import sys
import time
from typing import Any, Callable, Sequence

import yaml

from facet0_ros.commands.tooling import guarded, message_class, ros_session, spin_for
from facet0_ros.plumbing.qos import profile
from facet0_ros.topic_tools.graph import check_against_contract, resolve_type, subscription_qos, wait_for_type
from facet0_ros.topic_tools.message_fields import fill_message, get_field, message_to_csv, message_to_yaml, to_plain
from facet0_ros.topic_tools.monitors import TopicMonitor
from msg_schemas.contract import load_contract

PROG = "facet0 topic"
FOREVER_S = 1e9
ACK_TIMEOUT_S = 5.0  # s `pub` waits for matched readers to acknowledge its last message


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``topic`` command group."""
    parser = subparsers.add_parser("topic", help="inspect live topics", description=__doc__)
    verbs = parser.add_subparsers(dest="topic_command", metavar="VERB", required=True)

    listing = verbs.add_parser("list", help="topics on the graph")
    listing.add_argument("-t", "--show-types", action="store_true")
    _spin_time(listing)
    listing.set_defaults(func=guarded(f"{PROG} list", _list))

    echo = verbs.add_parser("echo", help="print messages of a topic")
    echo.add_argument("topic")
    echo.add_argument("type", nargs="?", help="message type (default: contract, then graph)")
    echo.add_argument("--once", action="store_true", help="print one message and exit")
    echo.add_argument("--field", help="print only this field (a.b.0.c)")
    echo.add_argument("--csv", action="store_true", help="one comma-separated line per message")
    echo.add_argument("--truncate-length", type=int, default=128, help="cut arrays longer than this (0: never)")
    _window(echo, duration=True)
    _spin_time(echo)
    echo.set_defaults(func=guarded(f"{PROG} echo", _echo))

    for verb, helptext, func in (("hz", "receive rate", _hz), ("bw", "bandwidth", _bw)):
        sub = verbs.add_parser(verb, help=helptext)
        sub.add_argument("topic")
        _window(sub, duration=True)
        sub.add_argument("--window", type=int, default=10_000, help="messages the statistics cover")
        _spin_time(sub)
        sub.set_defaults(func=guarded(f"{PROG} {verb}", func))

    info = verbs.add_parser("info", help="type, publishers and subscriptions of a topic")
    info.add_argument("topic")
    info.add_argument("-v", "--verbose", action="store_true", help="endpoints with node, GID and QoS")
    _spin_time(info)
    info.set_defaults(func=guarded(f"{PROG} info", _info))

    pub = verbs.add_parser("pub", help="publish a message built from YAML")
    pub.add_argument("topic")
    pub.add_argument("type", help="pkg/msg/Type")
    pub.add_argument("values", nargs="?", default="{}", help="YAML mapping of fields")
    pub.add_argument("-r", "--rate", type=float, default=1.0, help="publishing rate, Hz")
    pub.add_argument("-1", "--once", action="store_true", help="publish once and exit")
    pub.add_argument("-t", "--times", type=int, default=0, help="publish this many times and exit (0: forever)")
    pub.add_argument(
        "-w",
        "--wait-matching-subscriptions",
        type=int,
        default=None,
        help="wait for N subscriptions first (default: 1 with --once/--times)",
    )
    pub.add_argument("--max-wait-time", type=float, default=10.0, help="give up waiting for subscriptions after S s")
    pub.set_defaults(func=guarded(f"{PROG} pub", _pub))

    check = verbs.add_parser("check", help="compare the live graph with the topic contract (exit 1 on a mismatch)")
    check.add_argument("topics", nargs="*", help="contract topics to check (default: all)")
    check.add_argument("--exclude", nargs="+", default=(), help="contract topics not to check")
    check.add_argument("--duration", type=float, default=3.0, help="how long to measure rates, s")
    check.add_argument("--tolerance", type=float, default=0.2, help="allowed relative rate deviation")
    _spin_time(check)
    check.set_defaults(func=guarded(f"{PROG} check", _check))


def _spin_time(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--spin-time", type=float, default=1.0, help="how long to wait for graph discovery, s")


def _window(parser: argparse.ArgumentParser, duration: bool) -> None:
    parser.add_argument("--count", type=int, default=0, help="stop after this many messages (0: never)")
    if duration:
        parser.add_argument("--duration", type=float, default=FOREVER_S, help="stop after this many seconds")


def _list(args: argparse.Namespace) -> int:
    with ros_session("topic_list") as (_, node):
        time.sleep(args.spin_time)
        for name, types in sorted(node.get_topic_names_and_types()):
            print(f"{name} [{', '.join(types)}]" if args.show_types else name)
    return 0


def _subscribe_raw(node: Any, topic: str, type_name: str, callback: Callable[[bytes], None]) -> Any:
    return node.create_subscription(message_class(type_name), topic, callback, subscription_qos(node, topic), raw=True)


def _echo(args: argparse.Namespace) -> int:
    from rclpy.serialization import deserialize_message  # noqa: PLC0415 (the topic group's parser loads without rclpy)

    limit = 1 if args.once else args.count
    with ros_session("topic_echo") as (_, node):
        type_name = resolve_type(node, args.topic, args.type, args.spin_time)
        cls = message_class(type_name)
        printed = []

        def show(data: bytes) -> None:
            if limit and len(printed) >= limit:
                return
            value = deserialize_message(data, cls)
            if args.field:
                value = get_field(value, args.field)
            if args.csv:
                text = message_to_csv(value) if hasattr(value, "get_fields_and_field_types") else str(to_plain(value))
            elif hasattr(value, "get_fields_and_field_types"):
                text = message_to_yaml(value, args.truncate_length) + "---"
            else:
                plain = to_plain(value)
                text = (
                    yaml.safe_dump(plain, sort_keys=False).strip() if isinstance(plain, (dict, list)) else str(plain)
                ) + "\n---"
            print(text, flush=True)
            printed.append(1)

        _subscribe_raw(node, args.topic, type_name, show)
        _spin_quietly(node, args.duration, lambda: bool(limit) and len(printed) >= limit)
    return 0


def _spin_quietly(node: Any, seconds: float, until: Callable[[], bool] | None = None) -> None:
    """Spin until done, or until Ctrl-C (the normal way to stop a streaming command)."""
    try:
        spin_for(node, seconds, until)
    except KeyboardInterrupt:
        pass


def _monitor(args: argparse.Namespace, report: Callable[[Any], Any]) -> int:
    monitor = TopicMonitor(args.window)
    with ros_session("topic_monitor") as (_, node):
        type_name = resolve_type(node, args.topic, None, args.spin_time)
        _subscribe_raw(node, args.topic, type_name, lambda data: monitor.add(time.monotonic(), len(data)))
        deadline = time.monotonic() + args.duration
        try:
            while time.monotonic() < deadline and not (args.count and monitor.total >= args.count):
                spin_for(
                    node,
                    min(1.0, deadline - time.monotonic()),
                    lambda: bool(args.count) and monitor.total >= args.count,
                )
                stats = report(monitor)
                print(stats.format() if stats else "waiting for messages ...", flush=True)
        except KeyboardInterrupt:
            pass
    return 0


def _hz(args: argparse.Namespace) -> int:
    return _monitor(args, lambda m: m.rate())


def _bw(args: argparse.Namespace) -> int:
    return _monitor(args, lambda m: m.bandwidth())


def _info(args: argparse.Namespace) -> int:
    with ros_session("topic_info") as (_, node):
        if wait_for_type(node, args.topic, args.spin_time) is None:
            raise KeyError(f"unknown topic {args.topic}: not on the graph after {args.spin_time:g} s")
        time.sleep(0.2)  # the topic's other endpoints are usually discovered within this
        types = dict(node.get_topic_names_and_types())[args.topic]
        publishers = node.get_publishers_info_by_topic(args.topic)
        subscriptions = [s for s in node.get_subscriptions_info_by_topic(args.topic)]
        print(f"Type: {', '.join(types)}\n")
        for label, endpoints in (("Publisher", publishers), ("Subscription", subscriptions)):
            print(f"{label} count: {len(endpoints)}\n")
            if args.verbose:
                for endpoint in endpoints:
                    print(f"{endpoint}\n")
    return 0


def _pub(args: argparse.Namespace) -> int:
    if not args.rate > 0:
        raise ValueError(f"rate = {args.rate}, must be > 0 Hz")
    times = 1 if args.once else args.times
    try:
        values = yaml.safe_load(args.values)
    except yaml.YAMLError as exc:
        raise ValueError(f"values are not valid YAML: {str(exc).splitlines()[0]}") from None
    cls = message_class(args.type)
    msg = fill_message(cls(), values)
    from rclpy.duration import Duration  # noqa: PLC0415 (the topic group's parser loads without rclpy)

    with ros_session("topic_pub") as (_, node):
        publisher = node.create_publisher(cls, args.topic, _publisher_qos(args.topic))
        wanted = (
            args.wait_matching_subscriptions if args.wait_matching_subscriptions is not None else (1 if times else 0)
        )
        deadline = time.monotonic() + args.max_wait_time
        while publisher.get_subscription_count() < wanted and time.monotonic() < deadline:
            time.sleep(0.02)
        print("publisher: beginning loop", flush=True)
        count = 0
        try:
            while not times or count < times:
                publisher.publish(msg)
                count += 1
                print(f"publishing #{count}: {msg}", flush=True)
                if not times or count < times:
                    time.sleep(1.0 / args.rate)
            # a reliable write must reach the matched readers before the publisher goes (a fixed pause
            # lost it on a loaded machine); best-effort returns at once
            publisher.wait_for_all_acked(Duration(seconds=ACK_TIMEOUT_S))
        except KeyboardInterrupt:
            pass
    return 0


def _publisher_qos(topic: str) -> Any:
    from rclpy.qos import QoSProfile  # noqa: PLC0415 (the topic group's parser loads without rclpy)

    contract = load_contract()
    return profile(contract.topic(topic).qos) if topic in contract.topic_names() else QoSProfile(depth=10)


def _check(args: argparse.Namespace) -> int:
    contract = load_contract()
    unknown = [t for t in [*args.topics, *args.exclude] if t not in contract.topic_names()]
    if unknown:
        raise KeyError(f"not contract topics: {', '.join(unknown)}")
    names = [t for t in (args.topics or contract.topic_names()) if t not in args.exclude]
    with ros_session("topic_check") as (_, node):
        time.sleep(args.spin_time)
        monitors = {name: TopicMonitor() for name in names if contract.topic(name).rate_hz > 0}
        for name, monitor in monitors.items():
            _subscribe_raw(
                node, name, contract.topic(name).type, lambda data, m=monitor: m.add(time.monotonic(), len(data))
            )
        spin_for(node, args.duration)
        publisher_types = {name: [e.topic_type for e in node.get_publishers_info_by_topic(name)] for name in names}
    rates = {name: (m.rate().rate_hz if m.rate() else 0.0) for name, m in monitors.items()}
    mismatches = check_against_contract(publisher_types, rates, args.tolerance, names, contract)
    _print_check(names, contract, rates, mismatches)
    return 1 if mismatches else 0


def _print_check(names: Sequence[str], contract: Any, rates: dict, mismatches: list) -> None:
    by_topic = {m.topic: m for m in mismatches}
    width = max(len(n) for n in names) if names else 5
    for name in names:
        spec = contract.topic(name)
        measured = f"{rates[name]:8.1f} Hz" if name in rates else "   event"
        problem = by_topic.get(name)
        verdict = "ok" if problem is None else f"{problem.kind.upper()}: {problem.detail}"
        print(f"{name:<{width}}  {spec.type:<36} {spec.rate_hz:6g} Hz {measured}  {verdict}")
    print(f"{len(mismatches)} mismatch(es) against the contract" if mismatches else "graph matches the contract")


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m facet0_ros.topic_tools.cli VERB ...`` (the same as ``facet0 topic VERB ...``)."""
    parser = argparse.ArgumentParser(prog="facet0")
    add_parser(parser.add_subparsers(dest="group", required=True))
    args = parser.parse_args(["topic", *(sys.argv[1:] if argv is None else argv)])
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
