"""Build the firmware and run it in simavr: a real valve array on a pty, for tests and demos.

::

    with FirmwareSimulator(pin_log="pins.csv") as sim:
        client = ValveArrayClient(SerialTransport(sim.pty_path))
        client.connect()
        client.wait_vented(timeout_s=10.0)  # inflates wait for the boot vent (full_vent_ms)
        ...
        events = sim.pin_events()          # PinEvent(t_ms, pin, value), simulated clock

Each instance makes its own pty link in a fresh temporary directory, so simulators can run
in parallel (pytest-xdist, several ROS graphs). ``build_firmware`` runs ``make`` in
``firmware/`` (incremental; the output is ``firmware/build/`` in a checkout, a cache folder
for an install: :func:`firmware_build_dir`).
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import signal
import subprocess
import tempfile
import time
import weakref
from pathlib import Path

from ..errors import HardwareError
from ..processes import die_with_parent
from .protocol import FIRMWARE_DIR


def firmware_build_dir() -> Path:
    """Where the firmware and its simavr harness are built: ``firmware/build`` in a source
    checkout; for an install, a cache folder (``$XDG_CACHE_HOME/pneu_ros/firmware``, else
    ``~/.cache/pneu_ros/firmware``), since an install's share/ is not ours to write to (and may
    be read-only)."""
    if (FIRMWARE_DIR.parent / "setup.py").is_file():
        return FIRMWARE_DIR / "build"
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return cache / "pneu_ros" / "firmware"


BUILD_DIR = firmware_build_dir()
FIRMWARE_ELF = BUILD_DIR / "valve_array.elf"
HARNESS = BUILD_DIR / "pneu_sim"


def build_firmware(quiet: bool = True, target: str = "all") -> Path:
    """Run ``make -C firmware <target>`` into :data:`BUILD_DIR`; returns the firmware ELF.
    HardwareError on failure."""
    make = shutil.which("make")
    if make is None:
        raise HardwareError("firmware build: `make` is not installed")
    proc = subprocess.run([make, "-C", str(FIRMWARE_DIR), f"BUILD={BUILD_DIR}", target], capture_output=quiet,
                          text=True, check=False)
    if proc.returncode != 0:
        tail = (proc.stderr or "").strip().splitlines()[-5:] if quiet else []
        raise HardwareError(f"firmware build: make {target} failed ({' | '.join(tail) or f'exit {proc.returncode}'})")
    return FIRMWARE_ELF


@dataclasses.dataclass(frozen=True)
class PinEvent:
    """One line of the pin log: simulated time (ms), pin name, 0/1."""

    t_ms: float
    pin: str
    value: int


def read_pin_log(path: str | os.PathLike[str]) -> list[PinEvent]:
    """Parse a ``t_ms,pin,value`` CSV (header line first); an unfinished last line is skipped."""
    events: list[PinEvent] = []
    lines = Path(path).read_text().split("\n")
    for line in lines[1:-1]:  # the last element is '' or a line still being written
        t, pin, value = line.split(",")
        events.append(PinEvent(float(t), pin, int(value)))
    return events


def open_intervals(events: list[PinEvent], pin: str, until_ms: float | None = None) -> list[tuple[float, float]]:
    """(open_ms, close_ms) of every time ``pin`` was high; still open at the end → ``until_ms`` or inf."""
    out: list[tuple[float, float]] = []
    opened: float | None = None
    for e in events:
        if e.pin != pin:
            continue
        if e.value and opened is None:
            opened = e.t_ms
        elif not e.value and opened is not None:
            out.append((opened, e.t_ms))
            opened = None
    if opened is not None:
        out.append((opened, until_ms if until_ms is not None else float("inf")))
    return out


def interlock_violations(events: list[PinEvent], n_chambers: int) -> list[str]:
    """Every moment a chamber had its inflation and exhaust valves open together."""
    state = {e.pin: 0 for e in events}
    bad: list[str] = []
    for e in events:
        state[e.pin] = e.value
        chamber = e.pin.split("_")[0]
        if state.get(f"{chamber}_inflate") and state.get(f"{chamber}_exhaust"):
            bad.append(f"{chamber} inflate and exhaust both open at {e.t_ms:.4f} ms")
    return bad


def _cleanup(tmp: Path, procs: list[subprocess.Popen[str]]) -> None:
    for proc in procs:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    shutil.rmtree(tmp, ignore_errors=True)


class FirmwareSimulator:
    """The built firmware running in the simavr harness as a subprocess.

    ``speed`` 1.0 paces simulated time to the wall clock (never faster), 0 free-runs.
    ``pin_log`` None logs into the simulator's temporary directory. ``sensor_mv`` is the
    voltage every pressure sensor input reads (500 mV = 0 Pa on the default sensor).
    """

    def __init__(self, pin_log: str | os.PathLike[str] | None = None, speed: float = 1.0,
                 build: bool = True, start_timeout_s: float = 10.0, sensor_mv: float = 500.0) -> None:
        self.speed = speed
        self.sensor_mv = sensor_mv
        self.build = build
        self.start_timeout_s = start_timeout_s
        self._tmp = Path(tempfile.mkdtemp(prefix="pneu-sim-"))
        self.pin_log_path = Path(pin_log) if pin_log is not None else self._tmp / "pins.csv"
        self.link_path = self._tmp / "uart"
        self.clock_path = self._tmp / "clock"
        self.rx_log_path = self._tmp / "rx.txt"
        self.pty_path = ""
        self._proc: subprocess.Popen[str] | None = None
        self.stderr_path = self._tmp / "stderr.txt"
        self._stderr = self.stderr_path.open("w")
        # Whatever happens to this object, the harness and its directory do not outlive it.
        self._procs: list[subprocess.Popen[str]] = []
        self._finalizer = weakref.finalize(self, _cleanup, self._tmp, self._procs)

    def start(self) -> FirmwareSimulator:
        if self.build:
            build_firmware()
        if not HARNESS.exists() or not FIRMWARE_ELF.exists():
            raise HardwareError(f"simulator: {HARNESS} or {FIRMWARE_ELF} missing; run `pneu firmware build`")
        self._proc = subprocess.Popen(
            [str(HARNESS), str(FIRMWARE_ELF), "--link", str(self.link_path), "--pin-log", str(self.pin_log_path),
             "--speed", repr(self.speed), "--clock-file", str(self.clock_path),
             "--rx-log", str(self.rx_log_path), "--sensor-mv", repr(self.sensor_mv)],
            stdout=subprocess.PIPE, stderr=self._stderr, text=True, preexec_fn=die_with_parent(signal.SIGTERM))
        self._procs.append(self._proc)
        assert self._proc.stdout is not None
        line = self._proc.stdout.readline().strip()
        if not line:
            self._proc.wait()
            err = self.stderr_path.read_text()
            self.stop()
            raise HardwareError(f"simulator: harness exited before printing its pty ({err.strip()[-200:]})")
        self.pty_path = line
        deadline = time.monotonic() + self.start_timeout_s
        while not Path(self.pty_path).exists():
            if time.monotonic() > deadline:
                self.stop()
                raise HardwareError(f"simulator: pty {self.pty_path} did not appear")
            time.sleep(0.01)
        return self

    def pin_events(self) -> list[PinEvent]:
        """The pin log so far (the harness flushes it whenever it waits for the wall clock)."""
        return read_pin_log(self.pin_log_path)

    def rx_frame_times(self) -> list[float]:
        """Simulated ms at which each received frame's 0x00 delimiter entered the UART."""
        try:
            return [float(x) for x in self.rx_log_path.read_text().split()]
        except FileNotFoundError:
            return []

    def sim_time_ms(self) -> float:
        """The simulated time (ms) the harness last reported (it rewrites it every few ms)."""
        try:
            text = self.clock_path.read_text().strip()
        except FileNotFoundError:
            return 0.0
        return float(text) if text else 0.0

    def wait_sim_time(self, t_ms: float, timeout_s: float = 30.0) -> float:
        """Block until the simulated clock reaches ``t_ms``; returns it. HardwareError on timeout.

        Timing tests wait on the simulated clock: on a loaded machine simulated time runs
        slower than the wall clock.
        """
        deadline = time.monotonic() + timeout_s
        while (now := self.sim_time_ms()) < t_ms:
            if not self.running:
                raise HardwareError("simulator: harness is not running")
            if time.monotonic() > deadline:
                raise HardwareError(f"simulator: simulated clock at {now:.1f} ms, waited for {t_ms:.1f} ms")
            time.sleep(0.005)
        return now

    @property
    def running(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def stop(self) -> None:
        """Stop the harness (SIGTERM, it flushes the pin log) and remove its temporary directory."""
        if self._proc is not None:
            if self._proc.poll() is None:
                self._proc.terminate()
                try:
                    self._proc.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    self._proc.kill()
                    self._proc.wait()
            if self._proc.stdout is not None:
                self._proc.stdout.close()
            self._proc = None
        self._stderr.close()
        if self.link_path.is_symlink():
            self.link_path.unlink()

    def cleanup(self) -> None:
        """Stop, then delete the temporary directory (and the pin log, if it lives there)."""
        self.stop()
        self._finalizer()

    def __enter__(self) -> FirmwareSimulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        """Stop and clean up: read pin_events() inside the with-block (or pass ``pin_log``)."""
        self.cleanup()
