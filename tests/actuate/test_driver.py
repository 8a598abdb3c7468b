"""PoseDriver against the device emulator, on a fake clock: pulses cut short by the next
target are credited only for the part that ran, and a short vent does not re-zero."""

from __future__ import annotations

import numpy as np
import pytest

from pneu_ros.actuate.client import CommandRefused, ValveArrayClient
from pneu_ros.actuate.driver import PoseDriver, PressureTable
from pneu_ros.actuate.model import CalibrationParams, InflationModel, synthetic_volume_curve
from pneu_ros.actuate.protocol import Limits, MessageType
from pneu_ros.actuate.sequence import REST_INDEX
from pneu_ros.actuate.transport import EmulatorTransport, ManualClock

# The fake clock jumps seconds between frames: a watchdog longer than any jump keeps the
# heartbeat from venting in between (these tests are about partial vents, not link loss).
LIMITS = Limits(max_pulse_ms=2000, inflate_budget_ms=10000, full_vent_ms=1500, heartbeat_ms=5000)


def make_driver(pressures):
    clock = ManualClock()
    transport = EmulatorTransport(clock=clock)
    client = ValveArrayClient(transport, limits=LIMITS)
    client.connect()
    model = InflationModel(synthetic_volume_curve(), CalibrationParams(), 2, max_pulse_ms=LIMITS.max_pulse_ms,
                           full_vent_ms=LIMITS.full_vent_ms)
    table = PressureTable(("chamber_0", "chamber_1"), ("a", "b"), np.asarray(pressures, float))
    driver = PoseDriver(client, model, table, clock=clock)
    # The firmware refuses inflates after a reset until its boot vent has run full_vent_ms.
    step(clock, transport, LIMITS.full_vent_ms / 1000.0 + 0.01)
    return driver, model, clock, transport


def step(clock, transport, seconds):
    clock.advance(seconds)
    transport.advance()


def test_short_rest_leaves_pressure_for_the_next_inflate():
    driver, model, clock, transport = make_driver([[20e3, 0.0], [20e3, 0.0]])
    first = driver.go_to(0)
    inflate_ms = first.pulses[0].ms
    assert first.pulses[0].kind == "inflate" and inflate_ms > 5
    step(clock, transport, inflate_ms / 1000.0 + 0.5)  # the inflate ran in full
    driver.go_to(REST_INDEX)
    step(clock, transport, 0.1)  # the next target cuts the vent short: 100 ms < full_vent_ms
    p_full = model.pressure_after(0, 0.0, "inflate", inflate_ms)
    p_partial = model.pressure_after(0, p_full, "exhaust", 100)
    assert 200.0 < p_partial < p_full
    again = driver.go_to(0)
    assert again.pulses[0].kind == "inflate"
    assert again.pulses[0].ms == model.command_ms(0, p_partial, 20e3)[0]
    assert again.pulses[0].ms < inflate_ms  # not computed from 0 Pa
    # The device agrees that its exhaust was open only ~100 ms before the second inflate.
    opened = [t for t, name, v in transport.emulator.pin_log if name == "c0_exhaust" and v == 1][-1]
    closed = [t for t, name, v in transport.emulator.pin_log if name == "c0_exhaust" and v == 0][-1]
    assert closed - opened == pytest.approx(100.0, abs=1.1)


def test_full_vent_re_zeroes():
    driver, model, clock, transport = make_driver([[20e3, 0.0], [20e3, 0.0]])
    first = driver.go_to(0)
    step(clock, transport, 0.5)
    driver.go_to(REST_INDEX)
    step(clock, transport, LIMITS.full_vent_ms / 1000.0 + 0.01)
    assert driver.estimate()[0] == 0.0
    assert driver.go_to(0).pulses[0].ms == first.pulses[0].ms


def test_inflate_cut_short_is_credited_for_the_elapsed_part():
    driver, model, clock, transport = make_driver([[20e3, 0.0], [30e3, 0.0]])
    first = driver.go_to(0)
    ms = first.pulses[0].ms
    cut = ms // 3
    step(clock, transport, cut / 1000.0)
    second = driver.go_to(1)
    p_cut = model.pressure_after(0, 0.0, "inflate", cut)
    assert second.pulses[0].ms == model.command_ms(0, p_cut, 30e3)[0]
    # Before any replacement, the reported estimate is where the pulse ends in full.
    full_pulse_end = model.pressure_after(0, p_cut, "inflate", second.pulses[0].ms)
    assert second.estimated_pressures[0] == pytest.approx(full_pulse_end)


def test_refused_frame_leaves_the_previous_pulse_running():
    driver, model, clock, transport = make_driver([[20e3, 0.0], [20e3, 0.0]])
    first = driver.go_to(0)
    driver.client.limits = None
    transport.emulator.limits = Limits(max_pulse_ms=1, inflate_budget_ms=10000, full_vent_ms=1500)
    driver.observer.assume(0, 0.0)
    step(clock, transport, 0.001)
    with pytest.raises(CommandRefused, match="PULSE_CAP"):
        driver.go_to(1)  # the device refuses a pulse above its (now 1 ms) cap
    # The first pulse keeps running: the estimate reaches its full end pressure.
    step(clock, transport, 1.0)
    assert driver.estimate()[0] == pytest.approx(model.pressure_after(0, 0.0, "inflate", first.pulses[0].ms))


def test_frame_seq_is_the_protocol_sequence_number():
    driver, _model, clock, transport = make_driver([[20e3, 0.0], [20e3, 0.0]])
    sent: list[tuple[int, int]] = []
    request = transport.request

    def recording(msg_type, body=b"", timeout=None):
        answer = request(msg_type, body, timeout)
        sent.append((msg_type, answer.seq))
        return answer

    transport.request = recording
    a = driver.go_to(0)
    driver.client.heartbeat()
    step(clock, transport, 0.5)
    b = driver.go_to(REST_INDEX)
    assert [(t.name, seq) for t, seq in [(MessageType(t), s) for t, s in sent]] == [
        ("PULSE", a.frame_seq), ("HEARTBEAT", a.frame_seq + 1), ("VENT", b.frame_seq)]


def exhaust_opened_ms(transport):
    return [t for t, name, v in transport.emulator.pin_log if name == "c0_exhaust" and v == 1]


@pytest.mark.parametrize("board_resets", [True, False])
def test_link_reset_vents_and_refuses_targets_until_vented(board_resets):
    """A reconnect may or may not have rebooted the board (a real Uno reboots and vents, a
    simulator pty, a socket or a USB bridge without auto-reset keeps its valves and pressure).
    Restarting the estimate from 0 Pa took a board that kept 20 kPa to about the supply
    pressure on a 30 kPa target."""
    from pneu_ros.errors import RefusedError

    driver, model, clock, transport = make_driver([[20e3, 0.0], [30e3, 0.0]])
    first = driver.go_to(0)
    step(clock, transport, 0.5)
    if board_resets:
        transport.open()
    else:
        transport.generation += 1  # the port was reopened, the board kept running
    with pytest.raises(RefusedError, match=r"pose target 1: venting after a link reset \(1\.50 s left\)"):
        driver.go_to(1)  # the re-handshake comes first, and its hook vents
    assert transport.emulator.chambers[0].latched and transport.emulator.chambers[1].latched
    supply = model.params[0].supply_pressure
    np.testing.assert_allclose(driver.estimate(), [supply, supply])
    step(clock, transport, 1.0)
    with pytest.raises(RefusedError, match=r"0\.50 s left"):
        driver.go_to(1)
    step(clock, transport, 0.51)
    assert driver.estimate()[0] == 0.0
    assert driver.go_to(0).pulses[0].ms == first.pulses[0].ms


def test_a_pulse_without_an_answer_counts_as_possibly_run():
    from pneu_ros.errors import HardwareError, RefusedError

    driver, model, clock, transport = make_driver([[20e3, 0.0], [30e3, 0.0]])
    first = driver.go_to(0)
    step(clock, transport, 0.5)
    request = transport.request

    def answer_lost(msg_type, body=b"", timeout=None):
        answer = request(msg_type, body, timeout)  # the device runs it; its answer is lost
        if msg_type == MessageType.PULSE:
            raise HardwareError("no answer to PULSE")
        return answer

    transport.request = answer_lost
    with pytest.raises(HardwareError, match="no answer"):
        driver.go_to(1)
    transport.request = request
    # The device did run it, then got a VENT from the driver, which waits for it to empty.
    assert transport.emulator.chambers[0].latched
    with pytest.raises(RefusedError, match="venting after a PULSE that got no answer"):
        driver.go_to(1)
    step(clock, transport, LIMITS.full_vent_ms / 1000.0 + 0.01)
    assert driver.estimate()[0] == 0.0
    assert driver.go_to(0).pulses[0].ms == first.pulses[0].ms


def test_a_vent_after_a_failed_one_ends_the_refusal_once_it_has_run():
    """The VENT of an unknown state got no answer either: targets stay refused, until the next
    acknowledged VENT (here the rest pose) has run full_vent_ms."""
    from pneu_ros.errors import HardwareError, RefusedError

    driver, _model, clock, transport = make_driver([[20e3, 0.0], [30e3, 0.0]])
    first = driver.go_to(0)
    step(clock, transport, 0.5)
    request = transport.request

    def link_down(msg_type, body=b"", timeout=None):
        raise HardwareError("no answer")

    transport.request = link_down
    with pytest.raises(HardwareError):
        driver.go_to(1)
    transport.request = request
    with pytest.raises(RefusedError, match="until a VENT is acknowledged"):
        driver.go_to(1)
    driver.go_to(REST_INDEX)
    with pytest.raises(RefusedError, match=r"1\.50 s left"):
        driver.go_to(1)
    step(clock, transport, LIMITS.full_vent_ms / 1000.0 + 0.01)
    assert driver.estimate()[0] == 0.0
    assert driver.go_to(0).pulses[0].ms == first.pulses[0].ms


def test_a_pulse_interrupted_by_a_link_reset_is_not_sent_again():
    from pneu_ros.actuate.transport import LinkReset
    from pneu_ros.errors import HardwareError

    driver, _model, clock, transport = make_driver([[20e3, 0.0], [30e3, 0.0]])
    request = transport.request
    sent = []

    def reset_during_pulse(msg_type, body=b"", timeout=None):
        sent.append(MessageType(msg_type).name)
        if msg_type == MessageType.PULSE and sent.count("PULSE") == 1:
            transport.generation += 1
            raise LinkReset("link was lost and reopened")
        return request(msg_type, body, timeout)

    transport.request = reset_during_pulse
    with pytest.raises(HardwareError, match="not re-sent after a link reset"):
        driver.go_to(0)
    # The reset's hook vents right after HELLO; the PULSE is never sent again.
    assert sent[:3] == ["PULSE", "HELLO", "VENT"] and sent.count("PULSE") == 1 and set(sent[3:]) <= {"VENT"}


def test_a_new_driver_takes_over_the_running_pulses():
    # A new design or new V(p) curves rebuild the driver; the valves keep doing what the old one sent.
    old, model, clock, transport = make_driver([[20e3, 0.0], [30e3, 0.0]])
    ms = old.go_to(0).pulses[0].ms
    step(clock, transport, (ms // 3) / 1000.0)
    new = PoseDriver(old.client, model, old.table, clock=clock)
    new.take_over(old)
    np.testing.assert_array_equal(new.estimate(), old.estimate())
    assert new.estimate()[0] > 0.0
    assert new.go_to(1).pulses[0].ms == model.command_ms(0, model.pressure_after(0, 0.0, "inflate", ms // 3), 30e3)[0]


def test_take_over_needs_the_same_chambers():
    from pneu_ros.errors import InputError

    old, _model, clock, _transport = make_driver([[20e3, 0.0], [30e3, 0.0]])
    model = InflationModel(synthetic_volume_curve(), CalibrationParams(), 1, max_pulse_ms=LIMITS.max_pulse_ms,
                           full_vent_ms=LIMITS.full_vent_ms)
    new = PoseDriver(old.client, model, PressureTable(("chamber_0",), ("a",), np.array([[20e3]])), clock=clock)
    with pytest.raises(InputError, match="2 chamber"):
        new.take_over(old)


def test_settle_time_is_zero_for_links_that_never_reset_a_board(tmp_path):
    import os
    import pty

    from pneu_ros.actuate.driver import settle_time

    assert settle_time("/dev/ttyACM0", 2.0) == 2.0  # a real Uno resets when its port opens
    assert settle_time("socket://localhost:5000", 2.0) == 0.0
    master, slave = pty.openpty()
    try:
        link = tmp_path / "uart"
        link.symlink_to(os.ttyname(slave))  # as `pneu firmware sim` links its pty
        assert settle_time(str(link), 2.0) == 0.0
    finally:
        os.close(master)
        os.close(slave)
