"""ValveArrayClient: the typed API of the valve array over any :class:`Transport`.

This is what ``valve_driver_node`` and the CLI use::

    client = ValveArrayClient(SerialTransport("/dev/ttyACM0"), limits=hardware.limits)
    info = client.connect()              # open, HELLO, SET_LIMITS
    client.pulse(0, "inflate", 120)      # ms
    client.command([PulseCommand(0, "inflate", 80), PulseCommand(1, "exhaust", 300)])
    client.heartbeat()                   # at least every limits.heartbeat_ms / 3
    status = client.status()
    client.vent_all()

A NACK becomes :class:`CommandRefused` (a RefusedError with the reason code), a missing or
malformed answer a HardwareError. After the transport reopens the port (which resets a
real board) the client says HELLO and re-sends its limits before the next request; a PULSE
that the reset interrupted is not sent again (a HardwareError), since its durations assumed
the valves' state before the reset.

A device just reset is deaf for a moment: the UART receiver is off until ``setup()`` has
vented the chambers and called ``Serial.begin`` (1.1 ms after reset in simavr; before that, a
real Uno's bootloader owns the UART for up to ~1.6 s, which ``open_settle_s`` waits out). The
hardware drops what arrives meanwhile, the whole frame or its head, so no firmware can answer a
HELLO sent straight after boot. The handshake therefore repeats HELLO until it is answered, for
up to ``boot_wait_s`` of wall time: a cut frame is NACKed BAD_FRAME and re-sent at once, a lost
one after one transport timeout. That wait does not depend on the transport's ``retries``,
which are sized for a noisy link, not for a boot.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence

from ..errors import HardwareError, RefusedError
from .protocol import (
    REASON_TEXT,
    DeviceInfo,
    DeviceStatus,
    Frame,
    FrameError,
    Limits,
    MessageType,
    PulseCommand,
    Reason,
    limits_body,
    parse_hello,
    parse_limits,
    parse_status,
    pulse_body,
)
from .transport import LinkReset, Transport


# wait_vented gives up after this many times its timeout on the wall clock, whatever the device's
# clock says (a simulated board on a loaded machine runs slower than the wall, not this much).
WALL_PATIENCE = 10.0

#: s of wall time the handshake keeps saying HELLO to a device that does not answer yet: longer
#: than a real Uno's bootloader (~1.6 s) for a port opened without ``open_settle_s``.
BOOT_WAIT_S = 3.0


class CommandRefused(RefusedError):
    """The device answered NACK; ``reason`` is a :data:`Reason` code, ``detail`` its detail byte."""

    def __init__(self, what: str, reason: int, detail: int) -> None:
        try:
            name = Reason(reason).name
        except ValueError:
            name = f"reason {reason}"
        super().__init__(f"{what} refused by the device: {name} (detail {detail}): {REASON_TEXT.get(reason, '?')}")
        self.reason = reason
        self.detail = detail


class ValveArrayClient:
    """Typed requests to one valve array. Thread-safe (one request at a time)."""

    def __init__(self, transport: Transport, limits: Limits | None = None,
                 on_handshake: Callable[[DeviceInfo], None] | None = None, boot_wait_s: float = BOOT_WAIT_S) -> None:
        self.transport = transport
        self.limits = limits
        #: s the handshake's HELLO is repeated while the device does not answer (it may be booting).
        self.boot_wait_s = boot_wait_s
        self.info: DeviceInfo | None = None
        #: Called after every HELLO exchange but the first (the link was reset; a real board also
        #: rebooted and vented, a simulator or a USB bridge may not have).
        self.on_handshake = on_handshake
        self._handshakes = 0
        self._generation = -1
        self._lock = threading.RLock()
        self._heartbeat_thread: threading.Thread | None = None
        self._heartbeat_stop = threading.Event()

    # -------------------------------------------------------------- session

    def connect(self) -> DeviceInfo:
        """Open the transport if needed, HELLO, and send the configured limits."""
        with self._lock:
            if not self.transport.is_open:
                self.transport.open()
            try:
                return self._handshake()
            except BaseException:
                # No half-open session: a failed HELLO leaves the port closed, not held.
                self.transport.close()
                raise

    def _handshake(self) -> DeviceInfo:
        self._generation = self.transport.generation
        self.info = self._parse_hello(self._checked(self._hello_until_answered(), MessageType.HELLO))
        if self.limits is not None and self.info.limits != self.limits:
            self.info = DeviceInfo(**{**self.info.__dict__, "limits": self.set_limits(self.limits)})
        self._handshakes += 1
        if self._handshakes > 1 and self.on_handshake is not None:
            self.on_handshake(self.info)
        return self.info

    def _hello_until_answered(self) -> Frame:
        """The answer to HELLO, repeated for up to ``boot_wait_s`` s while none comes (the device
        may still be booting: module docstring). HELLO is always executed and never deduplicated
        by the firmware, so a repeat is harmless; a late answer to an earlier one is unsolicited."""
        deadline = time.monotonic() + self.boot_wait_s
        while True:
            try:
                return self.transport.request(MessageType.HELLO)
            except LinkReset:
                # The port was reopened (the board reset once more): HELLO is still the right request.
                self._generation = self.transport.generation
                error: HardwareError | None = None
            except HardwareError as exc:
                if not self.transport.is_open:
                    raise
                error = exc
            if time.monotonic() >= deadline:
                raise error if error is not None else HardwareError(
                    f"HELLO: link reset again and again for {self.boot_wait_s:.3g} s")

    def ensure_session(self) -> None:
        """Re-handshake now if the transport reopened the port since the last HELLO."""
        with self._lock:
            if self._generation != self.transport.generation:
                self._handshake()

    def close(self) -> None:
        self.stop_heartbeat()
        self.transport.close()

    def _request(self, msg_type: int, body: bytes = b"", what: str = "") -> Frame:
        with self._lock:
            if msg_type != MessageType.HELLO and self._generation != self.transport.generation:
                self._handshake()
            try:
                answer = self.transport.request(msg_type, body)
            except LinkReset:
                self._handshake()
                if msg_type == MessageType.PULSE:
                    # Its durations were computed from what the valves held before the reset,
                    # which the handshake's hook has had to forget: the caller computes anew.
                    raise HardwareError(f"{what or 'PULSE'}: not re-sent after a link reset") from None
                answer = self.transport.request(msg_type, body)
        return self._checked(answer, msg_type, what)

    @staticmethod
    def _checked(answer: Frame, msg_type: int, what: str = "") -> Frame:
        """``answer`` if it acknowledges ``msg_type``; CommandRefused for a NACK, else HardwareError."""
        name = what or MessageType(msg_type).name
        if answer.type == MessageType.NACK:
            reason = answer.body[0] if answer.body else 0
            detail = answer.body[1] if len(answer.body) > 1 else 0
            raise CommandRefused(name, reason, detail)
        if not answer.body or answer.body[0] != msg_type:
            raise HardwareError(f"{name}: answer acknowledges type {answer.body[:1].hex() or 'none'}, not {msg_type}")
        return answer

    @staticmethod
    def _parse_hello(answer: Frame) -> DeviceInfo:
        try:
            return parse_hello(answer.body[1:])
        except (FrameError, ValueError) as exc:
            raise HardwareError(f"HELLO: malformed answer ({exc})") from None

    # -------------------------------------------------------------- requests

    def hello(self) -> DeviceInfo:
        """One HELLO (no boot wait: :meth:`connect` has it)."""
        return self._parse_hello(self._request(MessageType.HELLO))

    def status(self) -> DeviceStatus:
        try:
            return parse_status(self._request(MessageType.STATUS).body[1:])
        except FrameError as exc:
            raise HardwareError(f"STATUS: malformed answer ({exc})") from None

    def set_limits(self, limits: Limits) -> Limits:
        answer = parse_limits(self._request(MessageType.SET_LIMITS, limits_body(limits)).body[1:])
        if answer != limits:
            raise HardwareError(f"SET_LIMITS: device reports {answer}, sent {limits}")
        return answer

    def pulse(self, chamber: int, kind: str, ms: int) -> None:
        """One timed pulse: ``kind`` "inflate" | "exhaust" | "hold", ``ms`` in ms."""
        self.command([PulseCommand(chamber, kind, ms)])

    def command(self, commands: Sequence[PulseCommand]) -> int:
        """Several chambers at once, accepted or refused as a whole by the device.

        Returns the protocol sequence number (0..255) of the acknowledged frame."""
        what = "PULSE " + ", ".join(f"c{c.chamber} {c.kind} {c.ms} ms" for c in commands)
        return self._request(MessageType.PULSE, pulse_body(commands), what).seq

    def vent_all(self) -> int:
        """Close every inflation valve and open every exhaust valve until the next command.

        Returns the protocol sequence number of the acknowledged VENT frame."""
        return self._request(MessageType.VENT).seq

    def heartbeat(self) -> None:
        self._request(MessageType.HEARTBEAT)

    def wait_vented(self, timeout_s: float, poll_s: float = 0.05,
                    chambers: Sequence[int] | None = None) -> DeviceStatus:
        """Poll STATUS until no chamber (of ``chambers``, default all) has inflated since its last
        full vent (its inflate budget unspent), so that each is empty; returns that STATUS.

        After a VENT this takes up to ``full_vent_ms``; after a reset the firmware counts the
        budget as spent until its boot vent has run that long. The polls feed the heartbeat
        watchdog meanwhile. Raises HardwareError after ``timeout_s`` s on the device's clock (its
        uptime: the vent runs on that clock, and a simulated board on a busy machine runs slower
        than the wall), or after ``WALL_PATIENCE`` times that on the wall clock (a device whose
        clock stands still).
        """
        wall_deadline = time.monotonic() + WALL_PATIENCE * timeout_s
        first_uptime: int | None = None
        while True:
            status = self.status()
            spent = [c.budget_used_ms for i, c in enumerate(status.chambers) if chambers is None or i in chambers]
            if not any(spent):
                return status
            if first_uptime is None:
                first_uptime = status.uptime_ms
            device_s = ((status.uptime_ms - first_uptime) % 2**32) / 1000.0  # uptime is a wrapping uint32
            if device_s > timeout_s or time.monotonic() > wall_deadline:
                raise HardwareError(f"vent: after {device_s:.1f} s on the device's clock the device still reports "
                                    f"inflate time since its last full vent ({spent} ms per chamber)")
            time.sleep(poll_s)

    # -------------------------------------------------------------- background heartbeat

    def start_heartbeat(self, interval_s: float) -> None:
        """Send HEARTBEAT every ``interval_s`` s from a thread (a ROS node uses a timer instead)."""
        self.stop_heartbeat()
        self._heartbeat_stop.clear()

        def run() -> None:
            while not self._heartbeat_stop.wait(interval_s):
                try:
                    self.heartbeat()
                except HardwareError:
                    # The device vents by itself when beats stop; the next foreground
                    # request reports the broken link to the caller.
                    continue

        self._heartbeat_thread = threading.Thread(target=run, name="pneu-heartbeat", daemon=True)
        self._heartbeat_thread.start()

    def stop_heartbeat(self) -> None:
        self._heartbeat_stop.set()
        if self._heartbeat_thread is not None:
            self._heartbeat_thread.join(timeout=2.0)
            self._heartbeat_thread = None
