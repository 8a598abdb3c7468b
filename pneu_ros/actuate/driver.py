"""From pose targets to valve pulses: the logic behind valve_driver_node, with no ROS in it.

:class:`PoseDriver` holds the design's pressure table (gauge Pa per target and chamber), the
inflation-time model with its pressure observer, and a :class:`ValveArrayClient`. For each
pose target it computes inflate/exhaust durations from the observer's current estimate,
sends them in one PULSE frame, and advances the observer by what the device accepted.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Literal, overload

import numpy as np
from numpy.typing import NDArray

from ..errors import HardwareError, InputError, RefusedError
from .client import ValveArrayClient
from .hardware import SerialParams
from .model import InflationModel, ObserverState, PressureObserver, VolumeCurve
from .protocol import PulseCommand
from .sequence import REST_INDEX
from .transport import EmulatorTransport, SerialTransport, Transport

EMULATOR_URL = "emulator://"


def settle_time(url: str, open_settle_s: float) -> float:
    """Seconds to wait after opening ``url`` before the first frame: ``open_settle_s`` for a port
    that may be a real board (opening it resets an Uno, whose bootloader then runs), 0 for a
    pseudo-terminal (``pneu firmware sim``) or a network socket, which never reset."""
    if url.startswith(("socket://", "rfc2217://", "loop://")) or os.path.realpath(url).startswith("/dev/pts/"):
        return 0.0
    return open_settle_s


def open_transport(url: str, baudrate: int = 115200, timeout_s: float = 0.25, retries: int = 3,
                   serial: SerialParams | None = None, settle_s: float | None = None) -> Transport:
    """A transport for ``url``: ``emulator://`` is the in-process device emulator; anything
    else is a pyserial URL (``/dev/ttyACM0``, a simulator pty, ``socket://host:port``), opened
    with ``serial``'s reconnect backoff and settle time (see :func:`settle_time`; ``settle_s``
    overrides it)."""
    if not url:
        raise InputError("port: empty; give a pyserial URL such as /dev/ttyACM0, or emulator://")
    if url == EMULATOR_URL:
        return EmulatorTransport()
    s = serial or SerialParams()
    return SerialTransport(url, baudrate=baudrate, timeout=timeout_s, retries=retries,
                           reconnect_attempts=s.reconnect_attempts, backoff_s=s.backoff_s,
                           backoff_max_s=s.backoff_max_s,
                           open_settle_s=settle_time(url, s.open_settle_s) if settle_s is None else settle_s)


@dataclasses.dataclass(frozen=True)
class PressureTable:
    """The design's optimized pressures: ``pressures (K, C)`` Pa gauge for K targets, C chambers."""

    chamber_names: tuple[str, ...]
    target_names: tuple[str, ...]
    pressures: NDArray[np.float64]

    def __post_init__(self) -> None:
        p = np.asarray(self.pressures, dtype=np.float64).reshape(len(self.target_names), len(self.chamber_names))
        if not np.all(np.isfinite(p)):
            raise InputError("design pressures: non-finite values")
        object.__setattr__(self, "pressures", np.maximum(p, 0.0))

    @classmethod
    def from_flat(cls, chamber_names: Sequence[str], target_names: Sequence[str],
                  flat: Sequence[float]) -> PressureTable:
        if len(flat) != len(chamber_names) * len(target_names):
            raise InputError(f"design pressures: {len(flat)} values for {len(target_names)} target(s) x "
                             f"{len(chamber_names)} chamber(s)")
        return cls(tuple(chamber_names), tuple(target_names), np.asarray(flat, dtype=np.float64))

    def for_target(self, index: int) -> NDArray[np.float64]:
        """Gauge pressures (C,) Pa of target ``index``; the rest pose (-1) is all zeros."""
        if index == REST_INDEX:
            return np.zeros(len(self.chamber_names))
        if not 0 <= index < len(self.target_names):
            raise InputError(f"pose target {index}: the design has {len(self.target_names)} target(s)")
        return self.pressures[index].copy()


@overload
def load_volume_curves(path: str | os.PathLike[str], with_names: Literal[False] = ...) -> list[VolumeCurve]: ...
@overload
def load_volume_curves(path: str | os.PathLike[str],
                       with_names: Literal[True]) -> tuple[list[VolumeCurve], list[str]]: ...


def load_volume_curves(path: str | os.PathLike[str],
                       with_names: bool = False) -> list[VolumeCurve] | tuple[list[VolumeCurve], list[str]]:
    """Read ``{"curves": [{"chamber": name, "pressures": [...Pa], "volumes": [...m^3]}, ...]}``.

    With ``with_names`` also returns the chamber names ('' where a curve has none), so the
    caller can check them against the design's."""
    p = Path(path)
    try:
        data = json.loads(p.read_text())
        curves = [VolumeCurve(np.asarray(c["pressures"], float), np.asarray(c["volumes"], float))
                  for c in data["curves"]]
        names = [str(c.get("chamber", "")) for c in data["curves"]]
        return (curves, names) if with_names else curves
    except OSError as exc:
        raise InputError(f"{p}: cannot read ({exc.strerror})") from None
    except (ValueError, KeyError, TypeError) as exc:
        raise InputError(f"{p}: not a volume-curve file ({exc})") from None


@dataclasses.dataclass(frozen=True)
class SentCommand:
    """What one pose target made the driver send: pulses, and the pressures aimed at and estimated (Pa).

    ``estimated_pressures (C,)`` Pa is where the model expects each chamber once its pulse has
    run in full. ``frame_seq`` is the protocol sequence number of the frame that carried the
    pulses (0..255), or None when the client did not report it.
    """

    target_index: int
    pulses: tuple[PulseCommand, ...]
    target_pressures: NDArray[np.float64]
    estimated_pressures: NDArray[np.float64]
    frame_seq: int | None = None


@dataclasses.dataclass(frozen=True)
class _Running:
    """A pulse the device accepted and may still be running: ``ms`` None = latched (VENT)."""

    kind: str
    ms: int | None
    sent_s: float


class PoseDriver:
    """Pose target in, one PULSE frame out. Not thread-safe; the node serializes calls.

    The firmware lets a new PULSE (or VENT) replace whatever a chamber is doing, so a pulse
    is credited to the pressure observer only for the part that ran: ``min(ms, elapsed)``,
    with ``elapsed`` measured by ``clock`` (s, monotonic; injectable for tests) from when it
    was sent to when the next command replaced it. A chamber is re-zeroed only once its
    exhaust has been open ``full_vent_ms``; a shorter exhaust is estimated by the model.
    Pulse start delays from the firmware's min-off time and switch gap are not modelled.
    """

    def __init__(self, client: ValveArrayClient, model: InflationModel, table: PressureTable,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if model.n_chambers != len(table.chamber_names):
            raise InputError(f"inflation model has {model.n_chambers} chamber(s), the design "
                             f"{len(table.chamber_names)}")
        self.client = client
        self.model = model
        self.table = table
        self.clock = clock
        self.observer = PressureObserver(model)
        self._running: list[_Running | None] = [None] * model.n_chambers
        # (why, until when) pose targets are refused while an unknown state is vented away.
        self._venting: tuple[str, float] | None = None
        if client.on_handshake is None:  # the node installs its own hook, which calls link_reset
            client.on_handshake = lambda _info: self.link_reset()

    # ------------------------------------------------------------ pressure bookkeeping

    def _partial(self, chamber: int, p0: float, run: _Running, now_s: float) -> float | None:
        """Pressure (Pa) after the part of ``run`` that has run by ``now_s``; None = fully vented."""
        elapsed_ms = max(0.0, (now_s - run.sent_s) * 1000.0)
        ms = elapsed_ms if run.ms is None else min(float(run.ms), elapsed_ms)
        if run.kind == "exhaust" and ms >= self.model.full_vent_ms:
            return None
        if run.kind == "hold" or ms <= 0.0:
            return p0
        # Fractional ms on purpose: rounding the elapsed time would add a 1 ms quantization step.
        return self.model.pressure_after(chamber, p0, run.kind, ms)

    def estimate(self, now_s: float | None = None) -> NDArray[np.float64]:
        """Estimated gauge pressures ``(C,)`` Pa at ``now_s`` (default: now), pulses still running included."""
        now_s = self.clock() if now_s is None else now_s
        p = self.observer.state.pressures
        for c, run in enumerate(self._running):
            if run is not None:
                partial = self._partial(c, float(p[c]), run, now_s)
                p[c] = 0.0 if partial is None else partial
        return p

    def _settle(self, now_s: float) -> None:
        """Credit the observer with what the running pulses did up to ``now_s``, when they were replaced."""
        for c, run in enumerate(self._running):
            if run is None:
                continue
            partial = self._partial(c, float(self.observer.state.pressures[c]), run, now_s)
            if partial is None:
                self.observer.vented(c)
            else:
                self.observer.assume(c, partial)
            self._running[c] = None

    def take_over(self, previous: PoseDriver) -> None:
        """Continue from ``previous`` (same valves, new design or curves): its pressure estimate
        and the pulses it sent, which the valves may still be running."""
        if previous.model.n_chambers != self.model.n_chambers:
            raise InputError(f"driver: cannot take over the estimate of {previous.model.n_chambers} chamber(s) "
                             f"for {self.model.n_chambers}")
        self.observer = previous.observer
        self._running = list(previous._running)
        self._venting = previous._venting

    def vent_unknown(self, why: str) -> int | None:
        """VENT every chamber when what the valves hold is unknown (a link reset, a frame that got
        no answer, a new design on other chambers), and refuse pose targets until the vent has
        run ``full_vent_ms``: then every chamber is empty and the estimate is exact again. The
        firmware does the same after a reset: it refuses inflates until its boot vent has run.
        Meanwhile each chamber is estimated down from the supply pressure, the most it can hold.

        Raises HardwareError if the VENT is not acknowledged (the firmware's heartbeat watchdog
        vents once the host goes quiet); pose targets stay refused until a VENT is.
        """
        for c in range(self.model.n_chambers):
            self.observer.assume(c, self.model.params[c].supply_pressure)
        self._running = [None] * self.model.n_chambers
        self._venting = (why, float("inf"))
        return self.vent_all()

    def link_reset(self) -> None:
        """The link was reset and the board said HELLO again. A real Uno reboots and vents when the
        port reopens, but a simulator, a socket or a USB bridge without auto-reset keeps its
        valves, and a pulse may have run unacknowledged: :meth:`vent_unknown`."""
        self.vent_unknown("a link reset")

    # ------------------------------------------------------------ commands

    def go_to(self, index: int) -> SentCommand:
        targets = self.table.for_target(index)
        # Re-handshake first if the link was reset, so that durations start from the board's state.
        self.client.ensure_session()
        if index == REST_INDEX:
            seq = self.vent_all()
            pulses = tuple(PulseCommand(c, "exhaust", self.model.full_vent_ms) for c in range(self.model.n_chambers))
            return SentCommand(index, pulses, targets, np.zeros(self.model.n_chambers), seq)
        now = self.clock()
        if self._venting is not None:
            why, until = self._venting
            if now < until:
                left = "until a VENT is acknowledged" if until == float("inf") else f"{until - now:.2f} s left"
                raise RefusedError(f"pose target {index}: venting after {why} ({left}); the pressure "
                                   f"estimate restarts from 0 Pa then")
            self._venting = None
        state = ObserverState(self.estimate(now), self.observer.state.sensed)
        durations = self.model.durations(targets, state)
        pulses = tuple(PulseCommand(c, "inflate", int(i)) if i > 0 else
                       PulseCommand(c, "exhaust", int(e)) if e > 0 else PulseCommand(c, "hold", 0)
                       for c, (i, e) in enumerate(durations))
        try:
            seq = self.client.command(list(pulses))
        except RefusedError:
            raise  # refused as a whole: the previous pulses run on
        except HardwareError:
            # No answer: the device may have run the frame or not. Vent, and wait for it to empty.
            with contextlib.suppress(HardwareError):
                self.vent_unknown("a PULSE that got no answer")
            raise
        # Settled only now: a refused frame leaves the previous pulses running.
        self._settle(now)
        self._running = [_Running(p.kind, p.ms, now) for p in pulses]
        expected = self.estimate(now + self.model.max_pulse_ms / 1000.0 + 1.0)
        return SentCommand(index, pulses, targets, expected, seq)

    def vent_all(self) -> int | None:
        """VENT every chamber (exhaust latched open); returns the frame's sequence number. While an
        unknown state is vented away (:meth:`vent_unknown`), pose targets stay refused until
        this VENT has run ``full_vent_ms``."""
        now = self.clock()
        seq = self.client.vent_all()
        self._settle(now)
        self._running = [_Running("exhaust", None, now)] * self.model.n_chambers
        if self._venting is not None:
            # Timed from the acknowledgement: the exhaust opened before it, so the vent is not cut short.
            self._venting = (self._venting[0], self.clock() + self.model.full_vent_ms / 1000.0)
        return seq
