"""`pneu firmware sim` and `pneu valves` against the simulated board."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

from pneu_ros.actuate.emulator import FIRMWARE_VERSION
from pneu_ros.actuate.simulator import FirmwareSimulator, open_intervals, read_pin_log
from pneu_ros.cli.main import main

from firmware_rig import settle_log


def test_firmware_sim_prints_pty_first_and_logs_named_pins(tmp_path, firmware_built):
    log = tmp_path / "pins.csv"
    proc = subprocess.Popen([sys.executable, "-m", "pneu_ros.cli.main", "firmware", "sim", "--pin-log", str(log),
                             "--link", str(tmp_path / "uart")], stdout=subprocess.PIPE, text=True,
                            cwd=Path(__file__).resolve().parents[2])
    try:
        first = proc.stdout.readline().strip()
        assert first == str(tmp_path / "uart") and os.path.exists(os.path.realpath(first))
        assert main(["valves", "--port", first, "--settle", "0", "pulse", "6", "inflate", "40", "--wait"]) == 0
        deadline = time.monotonic() + 20  # the simulated clock may lag the wall clock under load
        while time.monotonic() < deadline and not any(
                e.pin == "c6_inflate" and e.value == 0 and e.t_ms > 0 for e in read_pin_log(log)):
            time.sleep(0.05)
    finally:
        proc.terminate()
        proc.wait(timeout=10)
        proc.stdout.close()
    lines = log.read_text().splitlines()
    assert lines[0] == "t_ms,pin,value"
    [(a, b)] = open_intervals(read_pin_log(log), "c6_inflate")
    assert abs((b - a) - 40) <= 1.1
    assert not (tmp_path / "uart").exists()  # the harness removed its link


def test_valves_status_pulse_vent(firmware_built, capsys):
    sim = FirmwareSimulator(build=False).start()
    try:
        t = time.monotonic()
        assert main(["valves", "--port", sim.pty_path, "status"]) == 0  # a pty: no settle time
        assert time.monotonic() - t < 1.5
        out = capsys.readouterr().out
        version = ".".join(map(str, FIRMWARE_VERSION))
        assert f"firmware {version}  protocol 1  chambers 8" in out and out.count("VENTING") == 8
        assert main(["valves", "--port", sim.pty_path, "--settle", "0", "pulse", "1", "inflate", "9999"]) == 2
        assert "PULSE_CAP" in capsys.readouterr().err
        assert main(["valves", "--port", sim.pty_path, "--settle", "0", "pulse", "1", "exhaust", "30"]) == 0
        assert main(["valves", "--port", sim.pty_path, "--settle", "0", "vent"]) == 0
        time.sleep(0.05)
        ev = settle_log(sim)
        assert open_intervals(ev, "c1_exhaust")[-1][1] == float("inf")
    finally:
        sim.cleanup()


def test_valves_refuses_a_negative_settle_time_before_opening_the_port(capsys):
    assert main(["valves", "--port", "/dev/does-not-exist", "--settle", "-1", "status"]) == 2
    assert capsys.readouterr().err.strip().endswith("--settle: must be >= 0 s, got -1.0")


def test_firmware_build_cli(capsys):
    assert main(["firmware", "build"]) == 0
    assert capsys.readouterr().out.strip().endswith("valve_array.elf")
    assert main(["firmware", "sim", "--speed", "-1"]) == 2
    assert "--speed: -1.0 must be >= 0" in capsys.readouterr().err
