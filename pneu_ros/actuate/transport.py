"""Transports: how request frames reach the valve array and answers come back.

:class:`Transport` is the interface :class:`~pneu_ros.actuate.client.ValveArrayClient` uses:
stop-and-wait requests, each answered by an ACK or NACK with the same sequence number.

- :class:`SerialTransport`: any pyserial URL (``/dev/ttyACM0``, a pty path from
  ``pneu firmware sim``, ``socket://host:port``, ``loop://``). A dedicated reader thread
  splits the byte stream into frames; a request is retransmitted with the *same* sequence
  number on timeout (the device re-ACKs a duplicate without executing it again), and a
  broken port is reopened with exponential backoff. Every (re)open bumps ``generation`` so
  the client knows the board was reset and must say HELLO again.
- :class:`EmulatorTransport`: the pure-Python :class:`~pneu_ros.actuate.emulator.DeviceEmulator`
  behind the same interface, on a real or manual clock, for fast tests.
"""

from __future__ import annotations

import abc
import queue
import threading
import time
from collections.abc import Callable
from typing import Any

from ..errors import HardwareError, InputError
from .emulator import DeviceEmulator
from .protocol import Frame, FrameError, FrameSplitter, MessageType, Reason, encode_frame

#: NACK reasons that mean "your frame did not arrive intact": retransmit at once.
_RETRANSMIT_REASONS = frozenset({Reason.BAD_FRAME, Reason.BAD_CRC, Reason.FRAME_TOO_LONG})


class LinkReset(HardwareError):
    """The port broke and was reopened: the device was reset and needs a HELLO."""


class Transport(abc.ABC):
    """Request/answer link to one valve array."""

    #: Incremented on every successful (re)open; a change means the device was reset.
    generation: int = 0

    @abc.abstractmethod
    def open(self) -> None: ...

    @abc.abstractmethod
    def close(self) -> None: ...

    @property
    @abc.abstractmethod
    def is_open(self) -> bool: ...

    @abc.abstractmethod
    def request(self, msg_type: int, body: bytes = b"", timeout: float | None = None) -> Frame:
        """Send one frame, return the ACK or NACK frame answering it; HardwareError if none."""

    @abc.abstractmethod
    def write_raw(self, data: bytes) -> None:
        """Put bytes on the link as they are (tests: garbage, corrupted and burst frames)."""

    @abc.abstractmethod
    def unsolicited(self, timeout: float = 0.0) -> list[Frame | FrameError]:
        """Frames received that answered no pending request (answers to write_raw)."""

    def __enter__(self) -> Transport:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class SerialTransport(Transport):
    """pyserial link with a reader thread, retries and reconnect with backoff.

    ``timeout`` (s) is how long one attempt waits for its answer; ``retries`` how many
    times a request is retransmitted; ``reconnect_attempts``, ``backoff_s`` and
    ``backoff_max_s`` shape the reopening of a broken port (delay doubles each attempt).
    """

    def __init__(self, url: str, baudrate: int = 115200, timeout: float = 0.25, retries: int = 3,
                 reconnect_attempts: int = 5, backoff_s: float = 0.1, backoff_max_s: float = 2.0,
                 open_settle_s: float = 0.0) -> None:
        if timeout <= 0 or retries < 0 or reconnect_attempts < 0 or backoff_s <= 0:
            raise InputError(f"serial transport {url}: timeout, backoff must be > 0 and retries >= 0")
        self.url = url
        self.baudrate = baudrate
        self.timeout = timeout
        self.retries = retries
        self.reconnect_attempts = reconnect_attempts
        self.backoff_s = backoff_s
        self.backoff_max_s = backoff_max_s
        self.open_settle_s = open_settle_s
        self.generation = 0
        # A pyserial port (pyserial has no types), None while closed.
        self._serial: Any | None = None
        self._reader: threading.Thread | None = None
        self._stop = threading.Event()
        self._broken: Exception | None = None
        self._lock = threading.Lock()
        self._cond = threading.Condition()
        self._pending_seq: int | None = None
        self._answer: Frame | None = None
        self._retransmit = False
        self._unsolicited: queue.Queue[Frame | FrameError] = queue.Queue()
        self._seq = 0
        #: Called with every chunk of bytes written to the port (logging, tests).
        self.on_write: Callable[[bytes], None] | None = None

    # -------------------------------------------------------------- open/close

    @property
    def is_open(self) -> bool:
        return self._serial is not None and self._broken is None

    def open(self) -> None:
        import serial

        self._close_port()
        try:
            self._serial = serial.serial_for_url(self.url, baudrate=self.baudrate, timeout=0.02,
                                                 write_timeout=1.0)
        except (serial.SerialException, OSError, ValueError) as exc:
            self._serial = None
            raise HardwareError(f"{self.url}: cannot open ({exc})") from None
        if self.open_settle_s > 0:
            # Opening a real board's port pulses DTR and resets it; its bootloader eats
            # what arrives in the first moments.
            time.sleep(self.open_settle_s)
        port = self._serial
        port.reset_input_buffer()
        self._broken = None
        self._stop.clear()
        self._reader = threading.Thread(target=self._read_loop, args=(port,), name=f"pneu-serial-{self.url}",
                                        daemon=True)
        self._reader.start()
        self.generation += 1

    def _close_port(self) -> None:
        self._stop.set()
        if self._reader is not None and self._reader is not threading.current_thread():
            self._reader.join(timeout=1.0)
        self._reader = None
        if self._serial is not None:
            try:
                self._serial.close()
            except OSError:
                pass  # the device is already gone; closing is best effort by nature
            self._serial = None

    def close(self) -> None:
        self._close_port()

    def _reconnect(self) -> None:
        delay = self.backoff_s
        last: Exception | None = self._broken
        for _ in range(self.reconnect_attempts):
            time.sleep(delay)
            try:
                self.open()
                return
            except HardwareError as exc:
                last = exc
            delay = min(2 * delay, self.backoff_max_s)
        raise HardwareError(f"{self.url}: link lost and {self.reconnect_attempts} reopen attempts failed ({last})")

    # -------------------------------------------------------------- reader thread

    def _read_loop(self, port: Any) -> None:
        import serial

        splitter = FrameSplitter()
        while not self._stop.is_set():
            try:
                data = port.read(max(1, port.in_waiting))
            except (serial.SerialException, OSError, TypeError) as exc:
                # TypeError: pyserial's posix read on a closed fd; same meaning.
                if not self._stop.is_set():
                    self._broken = exc
                with self._cond:
                    self._cond.notify_all()
                return
            if not data:
                continue
            for item in splitter.feed(data):
                self._dispatch(item)

    def _dispatch(self, item: Frame | FrameError) -> None:
        with self._cond:
            pending = self._pending_seq
            if isinstance(item, Frame) and pending is not None and item.seq == pending and \
                    item.type in (MessageType.ACK, MessageType.NACK) and \
                    not (item.type == MessageType.NACK and item.body[:1] and item.body[0] in _RETRANSMIT_REASONS):
                self._answer = item
                self._cond.notify_all()
                return
            if pending is not None and (isinstance(item, FrameError) or (
                    item.type == MessageType.NACK and item.body[:1] and item.body[0] in _RETRANSMIT_REASONS)):
                self._retransmit = True
                self._cond.notify_all()
            self._unsolicited.put(item)

    # -------------------------------------------------------------- requests

    def request(self, msg_type: int, body: bytes = b"", timeout: float | None = None) -> Frame:
        import serial

        wait = self.timeout if timeout is None else timeout
        with self._lock:
            if self._serial is None:
                raise HardwareError(f"{self.url}: transport is not open")
            seq = self._seq
            self._seq = (self._seq + 1) & 0xFF
            frame = encode_frame(seq, msg_type, body)
            for _attempt in range(self.retries + 1):
                if self._broken is not None:
                    self._reconnect()
                    # The board was reset by the reopen: this request's effect is unknown
                    # to it, and the client must HELLO first. Tell the caller.
                    raise LinkReset(f"{self.url}: link was lost and reopened (device reset); retry after HELLO")
                with self._cond:
                    self._pending_seq, self._answer, self._retransmit = seq, None, False
                try:
                    self._serial.write(frame)
                except (serial.SerialException, OSError) as exc:
                    self._broken = exc
                    continue
                if self.on_write is not None:
                    self.on_write(frame)
                deadline = time.monotonic() + wait
                with self._cond:
                    while self._answer is None and not self._retransmit and self._broken is None:
                        left = deadline - time.monotonic()
                        if left <= 0:
                            break
                        self._cond.wait(left)
                    answer, self._pending_seq = self._answer, None
                if answer is not None:
                    return answer
            raise HardwareError(f"{self.url}: no answer to {MessageType(msg_type).name} seq {seq} "
                                f"after {self.retries + 1} attempts of {wait:.3g} s")

    def write_raw(self, data: bytes) -> None:
        import serial

        if self._serial is None:
            raise HardwareError(f"{self.url}: transport is not open")
        with self._lock:
            try:
                self._serial.write(data)
            except (serial.SerialException, OSError) as exc:
                self._broken = exc
                raise HardwareError(f"{self.url}: write failed ({exc})") from None
            if self.on_write is not None:
                self.on_write(data)

    def unsolicited(self, timeout: float = 0.0) -> list[Frame | FrameError]:
        out: list[Frame | FrameError] = []
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            try:
                out.append(self._unsolicited.get(timeout=max(left, 0.0)) if left > 0 and not out
                           else self._unsolicited.get_nowait())
            except queue.Empty:
                if left <= 0 or out:
                    return out


class ManualClock:
    """A clock for deterministic tests: time (s) moves only when ``advance`` is called."""

    def __init__(self, t: float = 0.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t

    def advance(self, seconds: float) -> None:
        self.t += seconds


class EmulatorTransport(Transport):
    """The device emulator behind the Transport interface; ``open`` resets it like a real board."""

    def __init__(self, emulator: DeviceEmulator | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.emulator = emulator if emulator is not None else DeviceEmulator()
        self.clock = clock
        self.generation = 0
        self._t0 = clock()
        self._open = False
        self._seq = 0
        self._unsolicited: list[Frame | FrameError] = []
        self.emulator.reset(self.now_us())

    def now_us(self) -> int:
        return int(round((self.clock() - self._t0) * 1e6))

    @property
    def is_open(self) -> bool:
        return self._open

    def open(self) -> None:
        self.emulator.reset(self.now_us(), reset_cause=0x02)  # EXTRF: DTR pulse on port open
        self._open = True
        self.generation += 1

    def close(self) -> None:
        self._open = False

    def advance(self) -> None:
        """Let the emulated device run up to the clock's present time."""
        self.emulator.advance(self.now_us())

    def _exchange(self, data: bytes) -> list[Frame | FrameError]:
        if not self._open:
            raise HardwareError("emulator: transport is not open")
        return FrameSplitter().feed(self.emulator.feed(data, self.now_us()))

    def request(self, msg_type: int, body: bytes = b"", timeout: float | None = None) -> Frame:
        seq = self._seq
        self._seq = (self._seq + 1) & 0xFF
        for item in self._exchange(encode_frame(seq, msg_type, body)):
            if isinstance(item, Frame) and item.seq == seq and item.type in (MessageType.ACK, MessageType.NACK):
                return item
            self._unsolicited.append(item)
        raise HardwareError(f"emulator: no answer to {MessageType(msg_type).name} seq {seq}")

    def write_raw(self, data: bytes) -> None:
        self._unsolicited.extend(self._exchange(data))

    def unsolicited(self, timeout: float = 0.0) -> list[Frame | FrameError]:
        out, self._unsolicited = self._unsolicited, []
        return out
