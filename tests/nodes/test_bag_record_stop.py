"""`pneu bag record` stops promptly on SIGINT and SIGTERM, at any moment, with a complete bag
(issue 19.8; the 50-cycle stress under CPU load is benchmarks/bench_bag_record_stop.py).

The start-up moments are hit exactly: the recorder runs under a prelude that makes it signal
itself while `pneu` parses its arguments (signals are held back then: cli/main.py), right after
``rclpy.init()`` or while its node is being constructed. Before the fix, a
SIGINT there raised KeyboardInterrupt in the middle of start-up (exit 130, a node never
destroyed, a spin thread left running).
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rclpy.duration import Duration
from std_msgs.msg import String

from pneu_ros.bags import deserialize, read_bag
from pneu_ros.nodes import qos

VENV_BIN = Path(sys.executable).parent

# How long a stop may take (s): well under the 30 s after which `pneu demo` kills the recorder.
PROMPT_S = 10.0

# Runs `pneu` (its arguments after -c's code) with the recorder made to signal itself at MOMENT.
PRELUDE = """
import os, signal, sys
from pneu_ros.cli.main import main
# rclpy is imported only where a moment needs it: importing it starts threads, which would take a
# signal that the main thread holds back.

def signal_self():
    os.kill(os.getpid(), signal.SIGNAL_NAME)

if "MOMENT" == "parsing":
    import pneu_ros.cli.main as cli_main
    real_build_parser = cli_main.build_parser
    def build_parser():  # while `pneu` imports its subcommands, before any command runs
        signal_self()
        return real_build_parser()
    cli_main.build_parser = build_parser
elif "MOMENT" == "init":
    import rclpy
    real_init = rclpy.init
    def init(*args, **kwargs):
        real_init(*args, **kwargs)
        signal_self()
    rclpy.init = init
elif "MOMENT" == "construction":
    from pneu_ros.nodes import bag_nodes
    real_discover = bag_nodes.BagRecorder._discover
    def discover(self):  # first called from BagRecorder.__init__
        bag_nodes.BagRecorder._discover = real_discover
        signal_self()
        real_discover(self)
    bag_nodes.BagRecorder._discover = discover
sys.exit(main(sys.argv[1:]))
"""


def _check_bag(ros, bag, log: str) -> list[bytes]:
    """The bag's messages (CDR), after checking that read_bag and `pneu bag info` read it and
    that it holds what the recorder said it wrote."""
    messages = [m.data for m in read_bag(bag)]
    assert f"{bag}: {len(messages)} message(s)" in log, log
    info = subprocess.run([str(VENV_BIN / "pneu"), "bag", "info", str(bag)],
                          capture_output=True, text=True, env=ros.env, timeout=60, check=False)
    assert info.returncode == 0, info.stderr
    assert sum(int(line.split()[-1]) for line in info.stdout.splitlines() if line.strip()) == len(messages)
    return messages


def _wait(proc: subprocess.Popen[bytes], timeout: float) -> None:
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        pytest.fail(f"the recorder did not exit within {timeout} s of the signal")


def _stop(proc: subprocess.Popen[bytes], number: int) -> float:
    """Send signal ``number``; the seconds until the recorder exited."""
    proc.send_signal(number)
    start = time.monotonic()
    _wait(proc, PROMPT_S)
    return time.monotonic() - start


@pytest.mark.parametrize("moment", ["parsing", "init", "construction"])
def test_a_sigint_during_start_up_stops_the_recorder_with_a_complete_bag(ros, tmp_path, moment):
    bag = tmp_path / "bag"
    code = PRELUDE.replace("MOMENT", moment).replace("SIGNAL_NAME", "SIGINT")
    proc = ros.start("python", "-c", code, "bag", "record", "/pneu_stop_test", "-o", str(bag))
    # It signals itself; it must then finish the step it is in and stop (start-up: seconds under load).
    _wait(proc, 120.0)
    log = ros.log_of(proc)
    assert proc.returncode == 0, log
    assert _check_bag(ros, bag, log) == []
    assert not (tmp_path / ".bag.partial").exists()


@pytest.mark.parametrize("number", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_while_recording_stops_the_recorder_promptly_with_the_messages_received(ros, tmp_path, number):
    topic = "/pneu_stop_test"
    node = ros.node("stop_test_publisher")
    publisher = node.create_publisher(String, topic, qos.COMMANDS)
    sent: list[int] = []

    def publish() -> None:
        publisher.publish(String(data=str(len(sent))))
        sent.append(len(sent))

    bag = tmp_path / "bag"
    proc = ros.start("pneu", "bag", "record", topic, "-o", str(bag))
    assert ros.spin_until(lambda: publisher.get_subscription_count() > 0, timeout=120), ros.log_of(proc)
    node.create_timer(0.01, publish)
    assert ros.spin_until(lambda: len(sent) >= 20)
    # The executor is not spun here, so nothing more is published; everything sent has reached the
    # recorder's reader, and the stop must write it (KEEP_LAST may have dropped older ones under load).
    assert publisher.wait_for_all_acked(Duration(seconds=10))
    last = sent[-1]
    seconds = _stop(proc, number)
    log = ros.log_of(proc)
    assert proc.returncode == 0, log
    assert seconds < PROMPT_S
    _check_bag(ros, bag, log)
    values = [int(deserialize(m).data) for m in read_bag(bag)]
    assert values == sorted(set(values)) and values[-1] == last
