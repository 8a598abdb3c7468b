"""Stress of `pneu graph`'s stop: start, play a sequence, Ctrl-C, under CPU load.

Each cycle starts ``pneu graph --bundle B --sim --sequence S`` (all four nodes, the firmware in
simavr), waits for "sequence started", sends SIGINT at a moment drawn from a seeded generator
0 to 2 s later (the simulation node is then solving, the driver timing valves), and checks that
every node exits 0 ("stopped: ... 0" for each) within ``--hang-timeout`` s. A graph that never
starts its sequence within ``--start-timeout`` s, or does not stop in time, is a hang: it gets
SIGUSR1 first, so its output keeps the Python stacks of its threads (faulthandler), and is
killed. The output of every failed cycle, and the node logs, are kept under ``--keep``.

The bundle is the graph soak's synthetic one-chamber design (tests/nodes/graph_soak.py), or
``--bundle DIR``. ``--load N`` busy-loop processes compete for the cores meanwhile (default 1).

    .venv/bin/python benchmarks/bench_graph_stop.py [--cycles 50] [--seed 0] [--load 1] [--keep DIR]
"""

from __future__ import annotations

import argparse
import fcntl
import json
import math
import multiprocessing
import os
import random
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "nodes"))
import graph_soak  # noqa: E402

from pneu_ros.cli.demo import MAX_DOMAIN, MIN_DOMAIN  # noqa: E402
from pneu_ros.graph import dump_stacks_and_kill  # noqa: E402

PNEU = Path(sys.executable).parent / "pneu"


def busy_loop() -> None:
    while True:
        pass


def read_until(proc: subprocess.Popen[bytes], marker: bytes, timeout: float) -> tuple[bytes, bool]:
    """What ``proc`` printed until ``marker`` appeared (True) or ``timeout`` s passed (False)."""
    assert proc.stdout is not None
    fcntl.fcntl(proc.stdout, fcntl.F_SETFL, os.O_NONBLOCK)
    output = b""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            output += proc.stdout.read() or b""
        except BlockingIOError:
            pass
        if marker in output:
            return output, True
        time.sleep(0.05)
    return output, False


def dump_and_kill(proc: subprocess.Popen[bytes]) -> bytes:
    """What a hung graph printed still, with the stacks of its threads."""
    dump_stacks_and_kill(proc)
    return proc.communicate()[0] or b""


def run_cycle(bundle: Path, sequence: Path, logs: Path, env: dict[str, str], delay: float,
              start_timeout: float, hang_timeout: float) -> tuple[str, float, str]:
    """One start/stop cycle: (outcome, seconds from SIGINT to exit, everything printed)."""
    proc = subprocess.Popen([str(PNEU), "graph", "--bundle", str(bundle), "--sim", "--sequence", str(sequence),
                             "--log-dir", str(logs)], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    output, started = read_until(proc, b"sequence started", start_timeout)
    if not started:
        return ("exited before the sequence" if proc.poll() is not None else "start hang"), float("nan"), (
            output + dump_and_kill(proc)).decode(errors="replace")
    time.sleep(delay)
    proc.send_signal(signal.SIGINT)
    sent = time.monotonic()
    try:
        output += proc.communicate(timeout=hang_timeout)[0] or b""
    except subprocess.TimeoutExpired:
        return "stop hang", float("nan"), (output + dump_and_kill(proc)).decode(errors="replace")
    stop_s = time.monotonic() - sent
    text = output.decode(errors="replace")
    stopped = [line for line in text.splitlines() if line.startswith("stopped: ")]
    clean = proc.returncode == 0 and stopped and all(part.endswith(" 0") for part in stopped[0][9:].split(", "))
    return ("clean" if clean else "node failed: " + (stopped[0][9:] if stopped else f"exit {proc.returncode}")), \
        stop_s, text


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=50, help="start/stop cycles (default 50)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the stop moments (default 0)")
    parser.add_argument("--load", type=int, default=1, help="busy-loop processes (default 1)")
    parser.add_argument("--bundle", default=None, metavar="DIR",
                        help="design bundle (default: the soak's synthetic one)")
    parser.add_argument("--start-timeout", type=float, default=120.0, metavar="S",
                        help="s for the sequence to start (default 120; the first cycle sweeps V(p))")
    parser.add_argument("--hang-timeout", type=float, default=60.0, metavar="S", help="s for the graph to stop (60)")
    parser.add_argument("--keep", default=None, metavar="DIR", help="keep failed cycles' output and logs here")
    parser.add_argument("--ros-domain", type=int, default=None, metavar="N",
                        help=f"ROS domain, {MIN_DOMAIN}..{MAX_DOMAIN} (default: one from the process id)")
    args = parser.parse_args()
    if args.cycles < 1 or args.load < 0:
        parser.error("--cycles must be >= 1 and --load >= 0")
    domain = args.ros_domain if args.ros_domain is not None else MIN_DOMAIN + os.getpid() % (MAX_DOMAIN - MIN_DOMAIN)
    scratch = Path(tempfile.mkdtemp(prefix="pneu-graph-stop-"))
    keep = Path(args.keep) if args.keep else scratch / "failed"
    bundle = Path(args.bundle) if args.bundle else graph_soak.synthetic_bundle(scratch / "bundle")
    target = json.loads((bundle / "design.json").read_text())["target_names"][0]
    sequence = scratch / "sequence.json"
    sequence.write_text(json.dumps({"loop": True, "steps": [{"target": target, "hold": 0.4},
                                                            {"target": "rest", "hold": 0.4}]}))
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED="1")
    rng = random.Random(args.seed)
    loaders = [multiprocessing.Process(target=busy_loop, daemon=True) for _ in range(args.load)]
    for loader in loaders:
        loader.start()
    outcomes: dict[str, int] = {}
    stop_times: list[float] = []
    load_before = os.getloadavg()[0]
    try:
        for cycle in range(args.cycles):
            logs = scratch / f"logs{cycle}"
            outcome, stop_s, text = run_cycle(bundle, sequence, logs, env, rng.uniform(0.0, 2.0),
                                              args.start_timeout, args.hang_timeout)
            outcomes[outcome] = outcomes.get(outcome, 0) + 1
            if outcome == "clean":
                stop_times.append(stop_s)
                shutil.rmtree(logs, ignore_errors=True)
            else:
                keep.mkdir(parents=True, exist_ok=True)
                (keep / f"cycle{cycle}.txt").write_text(text)
                if logs.is_dir():
                    shutil.copytree(logs, keep / f"cycle{cycle}_logs", dirs_exist_ok=True)
            timing = "" if math.isnan(stop_s) else f", stopped in {stop_s:.2f} s"
            print(f"cycle {cycle + 1}/{args.cycles}: {outcome}{timing}", file=sys.stderr, flush=True)
    finally:
        for loader in loaders:
            loader.terminate()
    print(f"{args.cycles} cycles of `pneu graph --sim --sequence` and Ctrl-C, {args.load} busy loop(s), "
          f"load average {load_before:.1f} at the start, seed {args.seed}\n")
    print("| outcome | cycles |")
    print("|---|---|")
    for outcome, count in sorted(outcomes.items(), key=lambda item: -item[1]):
        print(f"| {outcome} | {count} |")
    if stop_times:
        print(f"\nSIGINT to exit, clean cycles: median {statistics.median(stop_times):.2f} s, "
              f"max {max(stop_times):.2f} s")
    if len(outcomes) > 1 or "clean" not in outcomes:
        print(f"\nfailed cycles' output and logs: {keep}")
    else:
        shutil.rmtree(scratch, ignore_errors=True)
    return 0 if outcomes.get("clean", 0) == args.cycles else 1


if __name__ == "__main__":
    raise SystemExit(main())
