"""``facet0 bag``: record, play, info, check, reindex and plot rosbag2 MCAP bags (ros2 bag's options)."""
from __future__ import annotations

import argparse
import sys
import time
from datetime import datetime
from pathlib import Path
from typing import Sequence

from facet0_ros.bag.check import check_bag, format_check
from facet0_ros.bag.info import format_bag_info
from facet0_ros.bag.player import Player, PlayerConfig
from facet0_ros.bag.plot import plot_trial
from facet0_ros.bag.recorder import Recorder, RecorderConfig, TopicSelection, format_stats
from facet0_ros.bag.reindex import reindex
from facet0_ros.bag.writer import WriterConfig
from facet0_ros.commands.tooling import guarded, ros_session

PROG = "facet0 bag"


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``bag`` command group."""
    parser = subparsers.add_parser("bag", help="record, replay and inspect bags", description=__doc__)
    commands = parser.add_subparsers(dest="bag_command", metavar="VERB", required=True)

    record = commands.add_parser("record", help="record topics to a bag")
    record.add_argument("topics", nargs="*", help="topics to record (default: every contract topic)")
    record.add_argument("-o", "--output", type=Path, help="bag directory (default: rosbag2_<date-time>)")
    record.add_argument("-e", "--regex", help="also record graph topics whose name matches this regex")
    record.add_argument("-a", "--all", action="store_true", help="record every topic on the graph")
    record.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd", help="MCAP chunk compression")
    record.add_argument("--chunk-size", type=int, default=256 * 1024, help="MCAP chunk size, bytes")
    record.add_argument(
        "--flush-interval", type=float, default=0.25, help="close the open chunk at least this often, s"
    )
    record.add_argument("--duration", type=float, help="stop after this many seconds (default: at Ctrl-C)")
    record.set_defaults(func=guarded(f"{PROG} record", _record))

    play = commands.add_parser("play", help="replay a bag")
    play.add_argument("bag", type=Path)
    play.add_argument("-r", "--rate", type=float, default=1.0, help="playback speed factor")
    play.add_argument("-l", "--loop", action="store_true", help="loop until Ctrl-C")
    play.add_argument("--topics", nargs="+", default=(), help="replay only these topics")
    play.add_argument("-m", "--remap", nargs="+", default=(), metavar="FROM:=TO", help="rename topics")
    play.add_argument("--start-offset", type=float, default=0.0, help="skip this many seconds of the bag's start")
    play.add_argument(
        "--clock", type=float, nargs="?", const=40.0, default=0.0, metavar="HZ", help="publish /clock (default 40 Hz)"
    )
    play.add_argument("-d", "--delay", type=float, default=0.0, help="wait this long after creating publishers, s")
    play.set_defaults(func=guarded(f"{PROG} play", _play))

    info = commands.add_parser("info", help="print a bag's summary")
    info.add_argument("bag", type=Path)
    info.set_defaults(func=guarded(f"{PROG} info", _info))

    check = commands.add_parser(
        "check", help="check that every message decodes with rosbags' strict CDR reader",
        description="Read every message of every topic of each bag with rosbags' strict CDR reader (no rclpy). "
        "A message that does not decode, or that holds bytes after its CDR (beyond the padding to a "
        "multiple of 4 bytes that RTPS allows), is an error naming the topic and the byte count; so is an unfinished "
        "bag (run `facet0 bag reindex`). Prints a summary per bag (topics, types, message counts, OK or the "
        "errors) and exits 1 if any bag has an error.")
    check.add_argument("bags", type=Path, nargs="+", metavar="BAG", help="bag directory or .mcap file")
    check.set_defaults(func=guarded(f"{PROG} check", _check))

    reindex = commands.add_parser("reindex", help="repair a bag without a summary (recorder crashed)")
    reindex.add_argument("bag", type=Path)
    reindex.set_defaults(func=guarded(f"{PROG} reindex", _reindex))

    plot = commands.add_parser("plot", help="plot a trial: wrench, pose vs target, gripper, sub-goals, events")
    plot.add_argument("bag", type=Path)
    plot.add_argument("-o", "--output", type=Path, default=Path("trial.png"), help="PNG to write")
    plot.set_defaults(func=guarded(f"{PROG} plot", _plot))


def _record(args: argparse.Namespace) -> int:
    output = args.output or Path(datetime.now().strftime("rosbag2_%Y_%m_%d-%H_%M_%S"))
    selection = TopicSelection(names=tuple(args.topics), regex=args.regex, all_topics=args.all)
    if not (args.topics or args.regex or args.all):
        selection = None
    config = RecorderConfig(
        writer=WriterConfig(
            chunk_size_bytes=args.chunk_size, compression=args.compression, flush_interval_s=args.flush_interval
        )
    )
    with ros_session("recorder_cli") as (context, _):
        recorder = Recorder(context, selection, output, config)
        recorder.start()
        print(f"recording to {output} (Ctrl-C to stop)", flush=True)
        deadline = None if args.duration is None else time.monotonic() + args.duration
        try:
            while deadline is None or time.monotonic() < deadline:
                time.sleep(0.05)
        except KeyboardInterrupt:
            pass
        stats = recorder.stop()
    print(format_stats(stats), flush=True)
    return 0


def _parse_remaps(pairs: Sequence[str]) -> dict[str, str]:
    remap = {}
    for pair in pairs:
        source, sep, target = pair.partition(":=")
        if not sep or not source or not target:
            raise ValueError(f"remap {pair!r} is not of the form FROM:=TO")
        remap[source] = target
    return remap


def _play(args: argparse.Namespace) -> int:
    config = PlayerConfig(
        rate=args.rate,
        loop=args.loop,
        topics=tuple(args.topics),
        remap=_parse_remaps(args.remap),
        start_offset_s=args.start_offset,
        clock_hz=args.clock,
        delay_s=args.delay,
    )
    with ros_session("player_cli") as (context, _):
        player = Player(context, args.bag, config)
        try:
            result = player.play()
        except KeyboardInterrupt:
            player.stop()
            result = None
        finally:
            player.close()
    if result is not None:
        p50, p99 = result.lateness_percentiles(50, 99)
        print(
            f"published {sum(result.published.values())} messages; timing error p50 {p50 * 1e3:.2f} ms, p99 "
            f"{p99 * 1e3:.2f} ms"
        )
    return 0


def _info(args: argparse.Namespace) -> int:
    print(format_bag_info(args.bag))
    return 0


def _check(args: argparse.Namespace) -> int:
    failed = 0
    for bag in args.bags:
        result = check_bag(bag)
        print(format_check(result), flush=True)
        failed += not result.ok
    if failed:
        print(f"{PROG}: error: {failed} of {len(args.bags)} bag(s) failed the check", file=sys.stderr)
    return 1 if failed else 0


def _reindex(args: argparse.Namespace) -> int:
    metadata = reindex(args.bag)
    print(f"reindexed {args.bag}: {metadata.message_count} messages on {len(metadata.topics)} topics")
    return 0


def _plot(args: argparse.Namespace) -> int:
    for note in plot_trial(args.bag, args.output):
        print(f"note: {note}")
    print(f"wrote {args.output}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m facet0_ros.bag.cli VERB ...`` (the same as ``facet0 bag VERB ...``)."""
    parser = argparse.ArgumentParser(prog="facet0")
    add_parser(parser.add_subparsers(dest="group", required=True))
    args = parser.parse_args(["bag", *(sys.argv[1:] if argv is None else argv)])
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
