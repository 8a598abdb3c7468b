"""Stress of `pneu bag record`'s stop (issue 19.8): record/stop cycles under CPU load.

Each cycle starts ``pneu bag record`` on a topic that a publisher in this process fills at
200 Hz, sends it SIGINT (or SIGTERM with ``--signal TERM``) at a moment drawn from a seeded
generator, and measures how long it takes to exit. The moments come in three kinds, in turn:
within 0.5 s of the start (Python still importing), 0.5 to 4 s after it (imports, rclpy.init,
the node's construction, or the first messages, depending on the load), and 0 to 2 s after the
recorder logged that it subscribed (recording at full rate). Its bag is then read back with
:func:`pneu_ros.bags.read_bag` and ``pneu bag info``; the
bag must hold as many messages as the recorder reported. A recorder still running
``--hang-timeout`` s after the signal is a hang: its threads' Python stacks (faulthandler, on
SIGABRT) and C stacks (gdb, when installed) go into its log, kept under ``--keep``.

``--load N`` busy-loop processes compete for the cores meanwhile (default 2).

    .venv/bin/python benchmarks/bench_bag_record_stop.py [--cycles 50] [--seed 0] [--load 2]
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import random
import re
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

PNEU = Path(sys.executable).parent / "pneu"
KINDS = ("early", "startup", "recording")
KIND_NAMES = {"early": "0-0.5 s after start", "startup": "0.5-4 s after start",
              "recording": "0-2 s after subscribing", "all": "all"}


def busy_loop() -> None:
    while True:
        pass


class Publisher:
    """A std_msgs/String publisher on ``topic`` at ``rate`` Hz, spun in a thread of this process."""

    def __init__(self, topic: str, domain: int, rate: float = 200.0) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from std_msgs.msg import String

        from pneu_ros.nodes import qos

        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("bench_record_stop_publisher", context=self.context)
        publisher = self.node.create_publisher(String, topic, qos.COMMANDS)
        self.sent = 0

        def publish() -> None:
            self.sent += 1
            publisher.publish(String(data=f"message {self.sent}"))

        self.node.create_timer(1.0 / rate, publish)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException

        try:
            self.executor.spin()
        except ExternalShutdownException:
            pass  # close()

    def close(self) -> None:
        import rclpy

        rclpy.try_shutdown(context=self.context)
        self.thread.join()
        self.executor.shutdown()
        self.node.destroy_node()


def wait_for_line(log: Path, text: str, proc: subprocess.Popen[bytes], timeout: float) -> None:
    """Poll ``log`` until it holds ``text`` (the recorder writes it; there is no event to wait on)."""
    deadline = time.monotonic() + timeout
    while text not in log.read_text(errors="replace"):
        if proc.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError(f"the recorder never logged {text!r}; see {log}")
        time.sleep(0.02)


def dump_stacks(proc: subprocess.Popen[bytes], log: Path) -> None:
    """Append a hung recorder's C stacks (gdb) and Python stacks (faulthandler on SIGABRT) to its log."""
    if shutil.which("gdb"):
        result = subprocess.run(["gdb", "-p", str(proc.pid), "-batch", "-ex", "thread apply all bt"],
                                capture_output=True, text=True, timeout=120)
        with log.open("a") as stream:
            stream.write("\n==== gdb: thread apply all bt ====\n" + result.stdout[-60000:])
    proc.send_signal(signal.SIGABRT)
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def check_bag(bag: Path, log_text: str, env: dict[str, str]) -> str:
    """"complete" (read_bag and `pneu bag info` agree with the count the recorder printed), "none"
    (no bag and no staging directory: the signal came before the recorder began one) or why not."""
    from pneu_ros.bags import read_bag
    from pneu_ros.errors import InputError

    if not bag.is_dir():
        return "none" if not bag.with_name(f".{bag.name}.partial").exists() else "a staging directory was left"
    try:
        read = sum(1 for _ in read_bag(bag))
    except InputError as exc:
        return f"read_bag: {exc}"
    info = subprocess.run([str(PNEU), "bag", "info", str(bag)], capture_output=True, text=True, env=env, timeout=120)
    if info.returncode != 0:
        return f"pneu bag info exited with {info.returncode}: {info.stderr.strip()}"
    listed = sum(int(line.split()[-1]) for line in info.stdout.splitlines() if line.strip())
    reported = re.search(r": (\d+) message\(s\)", log_text)
    if reported is None:
        return "the recorder did not report its count"
    if not int(reported.group(1)) == read == listed:
        return f"recorder reported {reported.group(1)}, read_bag read {read}, pneu bag info listed {listed}"
    return "complete"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cycles", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--load", type=int, default=2, help="busy-loop processes (default 2)")
    parser.add_argument("--signal", choices=["INT", "TERM"], default="INT")
    parser.add_argument("--hang-timeout", type=float, default=30.0, metavar="S",
                        help="a recorder still running S s after the signal is a hang (the demo's limit, 30 s)")
    parser.add_argument("--ros-domain", type=int, default=None, help="default: one from the process id")
    parser.add_argument("--inherit-ignored-sigint", action="store_true",
                        help="start the recorders with SIGINT ignored, as a non-interactive shell starts a "
                             "background job")
    parser.add_argument("--keep", type=Path, default=None, help="keep the logs and bags here")
    args = parser.parse_args()

    domain = args.ros_domain if args.ros_domain is not None else os.getpid() % 90 + 10
    # The topic is this run's own, so that another graph on the same domain is not recorded.
    topic = f"/bench_record_stop_{os.getpid()}"
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONFAULTHANDLER="1")
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench_bag_record_stop_"))
    work.mkdir(parents=True, exist_ok=True)
    rng = random.Random(args.seed)
    # The recorders inherit this process's dispositions: an ignored SIGINT (this script run as a
    # background job of a non-interactive shell) would stay ignored until `pneu` restores it.
    signal.signal(signal.SIGINT, signal.SIG_IGN if args.inherit_ignored_sigint else signal.default_int_handler)
    stop_signal = signal.SIGINT if args.signal == "INT" else signal.SIGTERM

    loaders = [multiprocessing.Process(target=busy_loop, daemon=True) for _ in range(args.load)]
    for loader in loaders:
        loader.start()
    publisher = Publisher(topic, domain)
    rows = []
    try:
        for cycle in range(args.cycles):
            kind = KINDS[cycle % len(KINDS)]
            bag, log = work / f"bag_{cycle:03d}", work / f"record_{cycle:03d}.log"
            with log.open("wb") as stream:
                proc = subprocess.Popen([str(PNEU), "bag", "record", topic, "-o", str(bag)], env=env,
                                        stdout=stream, stderr=subprocess.STDOUT)
            started = time.monotonic()
            if kind == "early":
                time.sleep(rng.uniform(0.0, 0.5))
            elif kind == "startup":
                time.sleep(rng.uniform(0.5, 4.0))
            else:
                wait_for_line(log, f"recording {topic}", proc, 120.0)
                time.sleep(rng.uniform(0.0, 2.0))
            proc.send_signal(stop_signal)
            sent = time.monotonic()
            delay = sent - started
            hung = False
            try:
                code = proc.wait(args.hang_timeout)
            except subprocess.TimeoutExpired:
                hung = True
                dump_stacks(proc, log)
                code = proc.returncode
            exit_time = time.monotonic() - sent
            bag_state = check_bag(bag, log.read_text(errors="replace"), env) if not hung else "hung"
            rows.append({"kind": kind, "delay": delay, "exit": exit_time, "code": code, "hung": hung, "bag": bag_state})
            print(f"cycle {cycle:3d} ({kind:9s}): signal after {delay:5.2f} s, exit after {exit_time:6.2f} s, "
                  f"code {code}, {'HANG' if hung else 'ok  '} bag {bag_state}", flush=True)
    finally:
        publisher.close()
        for loader in loaders:
            loader.terminate()

    print()
    print(f"{args.cycles} cycles, SIG{args.signal}, {args.load} busy-loop processes, seed {args.seed}, "
          f"load average at the end {os.getloadavg()[0]:.1f}")
    print()
    print("| signal sent | cycles | max exit time (s) | median exit time (s) | exit 0, bag complete "
          "| stopped before a bag was begun | bad bags | hangs |")
    print("|---|---|---|---|---|---|---|---|")
    for kind in (*KINDS, "all"):
        selected = [r for r in rows if kind in ("all", r["kind"])]
        times = [r["exit"] for r in selected if not r["hung"]]
        print(f"| {KIND_NAMES[kind]} | {len(selected)} | {max(times, default=float('nan')):.2f} "
              f"| {statistics.median(times) if times else float('nan'):.2f} "
              f"| {sum(r['code'] == 0 and r['bag'] == 'complete' for r in selected)} "
              f"| {sum(r['code'] != 0 and r['bag'] == 'none' for r in selected)} "
              f"| {sum(not r['hung'] and r['bag'] not in ('complete', 'none') for r in selected)} "
              f"| {sum(r['hung'] for r in selected)} |")
    if not args.keep:
        shutil.rmtree(work, ignore_errors=True)
    else:
        print(f"\nlogs and bags in {work}")
    # A signal before `pneu bag record` set up its handlers (Python still importing) stops it with
    # KeyboardInterrupt and no bag; anything else must end in exit 0 with a complete bag.
    all_ended_as_expected = all(not r["hung"] and (r["code"] == 0 and r["bag"] == "complete"
                                                   or r["code"] != 0 and r["bag"] == "none")
                                for r in rows)
    return 0 if all_ended_as_expected else 1


if __name__ == "__main__":
    sys.exit(main())
