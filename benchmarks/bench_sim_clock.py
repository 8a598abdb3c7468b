"""What /clock costs a ``use_sim_time`` pose sequencer, per executor and clock rate.

    .venv/bin/python benchmarks/bench_sim_clock.py [--seconds 8] [--rates 100,200,1000]

A publisher process sends /clock at each rate; pose_sequencer_node (idle: no sequence playing)
runs in this process, spun as ``pneu_ros.nodes.runner.run_node`` spins it, under each executor in
turn. Prints one markdown table: the node's CPU time over the wall time (% of one core), and how
far its clock trails the publisher's, sampled every 10 ms (ms, mean and largest): a step the
sequencer publishes is that late on the publisher's clock.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

from pneu_ros.cli.demo import MAX_DOMAIN, MIN_DOMAIN

CLOCK_EPOCH_S = 1000.0  # the publisher's clock starts here, so that a node that got no clock shows 0
EXECUTORS = ("MultiThreadedExecutor", "InlineDefaultGroupExecutor", "SingleThreadedExecutor")


def publish_clock(rate_hz: float, start: float) -> None:
    """The publisher process: /clock = CLOCK_EPOCH_S + the monotonic time (s) since ``start``."""
    import rclpy
    from rosgraph_msgs.msg import Clock

    rclpy.init()
    node = rclpy.create_node("bench_clock_publisher")
    publisher = node.create_publisher(Clock, "/clock", 10)

    def publish() -> None:
        ns = int((CLOCK_EPOCH_S + time.monotonic() - start) * 1e9)
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = ns // 1_000_000_000, ns % 1_000_000_000
        if rclpy.ok():  # the SIGTERM that ends the row shuts the context down
            publisher.publish(msg)

    node.create_timer(1.0 / rate_hz, publish)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass


def measure(executor_name: str, seconds: float, start: float) -> tuple[float, float, float]:
    """(CPU % of one core, mean and largest ms by which the node's clock trails the publisher's,
    whose clock started at ``start`` on the monotonic clock)."""
    import threading

    import rclpy
    from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor

    from pneu_ros.nodes.pose_sequencer_node import PoseSequencerNode
    from pneu_ros.nodes.runner import InlineDefaultGroupExecutor

    factories = {"MultiThreadedExecutor": lambda: MultiThreadedExecutor(num_threads=4),
                 "InlineDefaultGroupExecutor": lambda: InlineDefaultGroupExecutor(num_threads=4),
                 "SingleThreadedExecutor": SingleThreadedExecutor}
    rclpy.init(args=["bench", "--ros-args", "-p", "use_sim_time:=true"])
    node = PoseSequencerNode()
    executor = factories[executor_name]()
    executor.add_node(node)
    try:
        # Until the first /clock arrived, then the measured interval.
        deadline = time.monotonic() + 10.0
        while node.get_clock().now().nanoseconds == 0 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        behind_ms: list[float] = []
        done = threading.Event()

        def sample() -> None:
            while not done.wait(0.01):
                publisher_s = CLOCK_EPOCH_S + time.monotonic() - start
                behind_ms.append((publisher_s - node.get_clock().now().nanoseconds * 1e-9) * 1e3)

        sampler = threading.Thread(target=sample, daemon=True)
        cpu0, wall0 = time.process_time(), time.monotonic()
        sampler.start()
        while time.monotonic() - wall0 < seconds:
            executor.spin_once(timeout_sec=0.1)
        done.set()
        sampler.join()
        # The sampler's own CPU (100 reads a second) is counted too, alike for every executor.
        cpu_percent = 100.0 * (time.process_time() - cpu0) / (time.monotonic() - wall0)
        return cpu_percent, sum(behind_ms) / len(behind_ms), max(behind_ms)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=8.0, help="s measured per row (default 8)")
    parser.add_argument("--rates", default="100,200,1000", help="/clock rates, Hz (default 100,200,1000)")
    parser.add_argument("--ros-domain", type=int, default=None, metavar="N",
                        help=f"ROS domain, {MIN_DOMAIN}..{MAX_DOMAIN} (default: one from the process id)")
    parser.add_argument("--_publisher", type=float, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--_executor", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--_start", type=float, default=0.0, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args._publisher is not None:
        publish_clock(args._publisher, args._start)
        return 0
    if args._executor is not None:
        # One row, in a process of its own (rclpy's default context is initialized once per process).
        cpu, mean_ms, max_ms = measure(args._executor, args.seconds, args._start)
        print(f"{cpu:.1f} {mean_ms:.1f} {max_ms:.1f}")
        return 0
    rates = [float(r) for r in args.rates.split(",") if r.strip()]
    if not args.seconds > 0 or not rates or min(rates) <= 0:
        parser.error("--seconds must be > 0 and --rates a comma-separated list of rates > 0 Hz")
    if args.ros_domain is not None and not MIN_DOMAIN <= args.ros_domain <= MAX_DOMAIN:
        parser.error(f"--ros-domain must be in {MIN_DOMAIN}..{MAX_DOMAIN}")
    domain = (args.ros_domain if args.ros_domain is not None
              else MIN_DOMAIN + os.getpid() % (MAX_DOMAIN - MIN_DOMAIN + 1))
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    print(f"load average before: {os.getloadavg()[0]:.2f}; {args.seconds:g} s per row; ROS domain {domain}")
    print("| /clock (Hz) | executor | CPU (% of a core) | node clock behind the publisher's, mean / max (ms) |")
    print("|---|---|---|---|")
    for rate in rates:
        for executor in EXECUTORS:
            # Both processes read the same monotonic clock: the publisher's /clock at any moment is
            # known to the measuring process without a message.
            start = time.monotonic()
            publisher = subprocess.Popen([sys.executable, __file__, "--_publisher", str(rate),
                                          "--_start", repr(start)], env=env)
            try:
                row = subprocess.run([sys.executable, __file__, "--_executor", executor, "--_start", repr(start),
                                      "--seconds", str(args.seconds)], env=env, check=True,
                                     capture_output=True, text=True).stdout.split()
            finally:
                publisher.terminate()
                publisher.wait()
            print(f"| {rate:g} | {executor} | {row[0]} | {row[1]} / {row[2]} |", flush=True)
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
