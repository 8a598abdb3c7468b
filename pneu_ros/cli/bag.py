"""``pneu bag record|play|info``: rosbag2 bags of the pneu topics, via rosbags."""

from __future__ import annotations

import argparse
import signal
import threading
from collections.abc import Callable
from types import FrameType
from typing import Any

# What signal.signal takes and returns: a function, SIG_DFL or SIG_IGN, or None (not set from Python).
_Handler = Callable[[int, FrameType | None], Any] | int | None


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


class StopSignals:
    """While entered, SIGINT and SIGTERM only record that a stop was asked for (``stop()`` turns
    true); on exit the previous handlers are back.

    The recorder then stops where it checks, never in the middle of a step: Python's SIGINT
    handler raises KeyboardInterrupt wherever the main thread is (an import, ``rclpy.init``,
    the node's construction, the writer's close), which left a recorder half-started or half-
    stopped. A repeated signal changes nothing: the bag is finished first. Outside the main
    thread (where Python cannot install handlers) nothing is installed.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.received: int | None = None
        self._previous: dict[int, _Handler] = {}

    def __call__(self) -> bool:
        return self.received is not None

    def __enter__(self) -> StopSignals:
        from .main import unblock_stop_signals

        if threading.current_thread() is threading.main_thread():
            for number in self.SIGNALS:
                self._previous[number] = signal.signal(number, self._on_signal)
        # `pneu` held them back until now (cli/main.py): one sent while it started is taken here.
        unblock_stop_signals()
        return self

    def __exit__(self, *exc_info: object) -> None:
        for number, previous in self._previous.items():
            # None: the previous handler was not installed from Python; the default is the nearest.
            signal.signal(number, previous if previous is not None else signal.SIG_DFL)
        self._previous.clear()

    def _on_signal(self, number: int, _frame: object) -> None:
        if self.received is None:
            self.received = number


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
