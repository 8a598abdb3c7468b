"""``pneu bag record|play|info``: rosbag2 bags of the pneu topics, via rosbags."""

from __future__ import annotations

import argparse

from .main import StopSignals


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser("bag", help="record, play and inspect rosbag2 bags (mcap or sqlite3)")
    sub = p.add_subparsers(dest="bag_command", metavar="ACTION", required=True)

    rec = sub.add_parser("record", help="record topics into a new bag until Ctrl-C, --duration or --count")
    rec.add_argument("topics", nargs="+", metavar="TOPIC")
    rec.add_argument("-o", "--output", required=True, metavar="BAG", help="bag directory to create")
    rec.add_argument("--storage", default="mcap", choices=["mcap", "sqlite3"], help="default: mcap")
    rec.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    rec.add_argument("--count", type=int, default=None, metavar="N", help="stop after N messages")
    rec.set_defaults(func=run_record, handles_stop_signals=True)

    play = sub.add_parser("play", help="publish a bag's messages on its timing")
    play.add_argument("bag", metavar="BAG")
    play.add_argument("--rate", type=float, default=1.0, help="playback speed factor (default 1)")
    play.add_argument("--wait-subscribers", type=float, default=0.0, metavar="S",
                      help="wait up to S seconds for every topic to have a subscriber before playing")
    play.add_argument("--clock", nargs="?", type=float, const=40.0, default=None, metavar="HZ",
                      help="publish /clock with the bag's time, at HZ (default 40, as ros2 bag play) and at "
                           "every message's time stamp")
    play.set_defaults(func=run_play)

    info = sub.add_parser("info", help="print a bag's topics, types and message counts")
    info.add_argument("bag", metavar="BAG")
    info.set_defaults(func=run_info)


def run_record(args: argparse.Namespace) -> int:
    from ..atomic import check_creatable
    from ..errors import InputError

    if args.duration is not None and not 0 < args.duration < float("inf"):
        raise InputError(f"--duration: must be a finite number > 0 s, got {args.duration}")
    if args.count is not None and args.count <= 0:
        raise InputError(f"--count: must be > 0, got {args.count}")
    check_creatable(args.output)
    from ..nodes.bag_nodes import check_topic_names

    check_topic_names(args.topics)
    # `pneu` holds SIGINT and SIGTERM back until StopSignals has its handlers in place
    # (cli/main.py), so one sent at any moment after the start gives a complete bag, empty if it
    # came before the recording started.
    with StopSignals() as stop:
        from ..bags import BagWriter

        writer = BagWriter(args.output, args.storage)
        try:
            if not stop():  # else rclpy is not even imported
                from ..nodes.bag_nodes import record_topics

                record_topics(args.topics, writer, duration=args.duration, count=args.count, stop=stop)
        finally:
            writer.close()
    print(f"{args.output}: {writer.count} message(s)")
    return 0


def run_play(args: argparse.Namespace) -> int:
    from ..bags import read_bag
    from ..errors import InputError
    from ..nodes.bag_nodes import play_messages

    if not 0 < args.rate < float("inf"):
        raise InputError(f"--rate: must be a finite number > 0, got {args.rate}")
    if args.clock is not None and not 0 < args.clock <= 1000:
        raise InputError(f"--clock: must be a rate in (0, 1000] Hz, got {args.clock}")
    if not 0 <= args.wait_subscribers < float("inf"):
        raise InputError(f"--wait-subscribers: must be a finite number >= 0 s, got {args.wait_subscribers}")
    messages = list(read_bag(args.bag))
    count, all_subscribed = play_messages(messages, rate=args.rate, clock_rate=args.clock,
                                          wait_subscribers=args.wait_subscribers)
    if not all_subscribed:
        print(f"pneu bag play: warning: not every topic had a subscriber after {args.wait_subscribers} s")
    print(f"{args.bag}: played {count} message(s)")
    return 0


def run_info(args: argparse.Namespace) -> int:
    from collections import Counter

    from ..bags import read_bag

    counts: Counter[tuple[str, str]] = Counter((m.topic, m.msgtype) for m in read_bag(args.bag))
    for (topic, msgtype), count in sorted(counts.items()):
        print(f"{topic:32s} {msgtype:36s} {count}")
    return 0
