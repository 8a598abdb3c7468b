"""valve_driver_node: a lifecycle node that turns pose targets into timed valve commands.

Lifecycle: configure opens the port, says HELLO (which also sends the interlock limits) and
vents every chamber, so that the board and the new 0 Pa estimate agree; activate enables
commands and the host heartbeat; deactivate and shutdown vent every chamber. The
``max_pulse_ms`` and ``heartbeat_timeout_ms`` parameters (0 = the hardware file's) can only
tighten the hardware file's limits. ``~/estop`` succeeds only if the device acknowledged the vent.
With ``autostart`` the node configures and activates itself (``pneu graph`` uses this, as
there is no lifecycle manager without ros2launch).

Subscribes ``/pneu/design`` and ``/pneu/pose_target``. Publishes ``/pneu/valve_commands``
(what was sent), ``/pneu/chamber_pressures`` (the pressures aimed at), ``/pneu/valve_state``
(device and link state with the estimated pressures) and ``/diagnostics``. Services
``~/vent_all`` and ``~/estop`` (std_srvs/Trigger; estop vents and deactivates).

Errors: a problem found before the board answers HELLO (a parameter, a file, a port that does
not open) fails configure and leaves nothing open. An exception in a transition callback once
the board is there (configure's vent not acknowledged, or any unexpected exception in
configure, activate, deactivate, cleanup or shutdown) takes rclpy's path: the callback returns
ERROR and the node enters ErrorProcessing, where ``on_error`` vents every chamber if a link is
open, closes the port and reports in the log and on ``/diagnostics``. It then ends in
unconfigured (configure may be tried again), or in finalized if even closing the port failed.

Diagnostics: one diagnostic_updater-style status, ``"<node name>: valve array"`` with the port
as ``hardware_id`` (``none`` without one), every ``status_period`` in every lifecycle state.
ERROR while there is no link (unconfigured, after on_error, finalized), after a vent the device
did not acknowledge, on a lost link or a device fault; WARN after an e-stop or for a pressure
sensor reading that cannot come from a connected sensor; OK otherwise. STALE is left to the
diagnostic aggregator, which uses it for a status that stops arriving.

Sensed pressures: for each design chamber whose pressure sensor gives a plausible reading,
``pneu/sensed_pressure/<chamber name>`` (sensor_msgs/FluidPressure, each STATUS poll).
FluidPressure is absolute: ``fluid_pressure = gauge + atmospheric_pressure`` (Pa; the sensors
measure gauge pressure against the room, and the parameter, default 101325 Pa, is the room's
absolute pressure), ``variance`` 0 (unknown). Chambers without a sensor publish nothing.
"""

from __future__ import annotations

import dataclasses
import functools
import re
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from pneu_msgs.msg import (
    ChamberPressures,
    Design,
    LinkStatus,
    PoseTarget,
    ValveCommand,
    ValveState,
)
from pneu_msgs.srv import GetVolumeCurves
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.client import Client
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.publisher import Publisher
from rclpy.task import Future
from rclpy.time import Time
from rclpy.timer import Timer
from sensor_msgs.msg import FluidPressure
from std_srvs.srv import Trigger

from ..actuate.client import ValveArrayClient
from ..actuate.driver import (
    PoseDriver,
    PressureTable,
    load_volume_curves,
    open_transport,
)
from ..actuate.hardware import (
    SensorParams,
    SerialParams,
    calibration_file_of,
    load_calibration,
    load_hardware_config,
    serial_settings,
)
from ..actuate.model import CalibrationParams, InflationModel, VolumeCurve
from ..actuate.protocol import DeviceStatus, Limits
from ..actuate.sensing import (
    STANDARD_ATMOSPHERE_PA,
    absolute_pressure,
    sensed_pressures,
)
from ..errors import HardwareError, InputError, PneuError
from . import qos, topics
from .parameters import read_only, refuse_changes_while
from .runner import run_node

if TYPE_CHECKING:
    from builtin_interfaces.msg import Time as TimeMsg

_ACTIONS = {"hold": ValveCommand.HOLD, "inflate": ValveCommand.INFLATE, "exhaust": ValveCommand.EXHAUST}


def _float_range(lo: float, hi: float) -> list[FloatingPointRange]:
    return [FloatingPointRange(from_value=lo, to_value=hi)]


def _int_range(lo: int, hi: int) -> list[IntegerRange]:
    return [IntegerRange(from_value=lo, to_value=hi)]


#: Parameters read at configure (the rest: volume_curves_service and autostart are read once, at
#: start; max_target_age and atmospheric_pressure at each use).
CONFIGURE_PARAMETERS = ("port", "baudrate", "hardware_file", "calibration_file", "timeout_s", "retries",
                        "heartbeat_interval_s", "heartbeat_timeout_ms", "max_pulse_ms", "supply_pressure",
                        "volume_curves", "status_period")

#: The component part of the diagnostic status name, "<node name>: valve array".
DIAGNOSTIC_COMPONENT = "valve array"

_Transition = Callable[["ValveDriverNode", LifecycleState], TransitionCallbackReturn]


def _reported(transition: str) -> Callable[[_Transition], _Transition]:
    """An exception in a transition callback takes rclpy's own path: rclpy turns it into
    TransitionCallbackReturn.ERROR and runs on_error (ErrorProcessing). rclpy logs nothing about
    it, so this logs it first and keeps it for on_error's report, then lets it propagate."""

    def wrap(callback: _Transition) -> _Transition:
        @functools.wraps(callback)
        def run(node: ValveDriverNode, state: LifecycleState) -> TransitionCallbackReturn:
            try:
                return callback(node, state)
            except Exception as exc:
                node._transition_raised(transition, exc)
                raise

        return run

    return wrap


class ValveDriverNode(LifecycleNode):
    def __init__(self) -> None:
        super().__init__("valve_driver_node")
        d = self.declare_parameter
        d("port", "", ParameterDescriptor(description="pyserial URL of the valve array, or emulator://"))
        # The serial settings are hardware.yaml's (section serial:, the same names) unless set here.
        d("baudrate", 0, ParameterDescriptor(description="serial baud rate; 0 uses the hardware file's",
                                             integer_range=_int_range(0, 2000000)))
        d("hardware_file", "", ParameterDescriptor(description="hardware YAML; '' for config/hardware.yaml"))
        d("calibration_file", "", ParameterDescriptor(
            description="calibration YAML; '' for the one hardware_file names"))
        d("timeout_s", 0.0, ParameterDescriptor(
            description="s an attempt waits for its ACK; 0 uses the hardware file's",
            floating_point_range=_float_range(0.0, 5.0)))
        d("retries", -1, ParameterDescriptor(description="retransmissions per request; -1 uses the hardware file's",
                                             integer_range=_int_range(-1, 10)))
        d("heartbeat_interval_s", 0.0, ParameterDescriptor(
            description="s between host heartbeats; 0 uses the hardware file's",
            floating_point_range=_float_range(0.0, 5.0)))
        d("heartbeat_timeout_ms", 0, ParameterDescriptor(
            description="firmware watchdog, ms: no valid frame this long vents everything; 0 uses the hardware "
                        "file's, otherwise the smaller of the two", integer_range=_int_range(0, 10000)))
        d("max_pulse_ms", 0, ParameterDescriptor(
            description="longest single pulse, ms; 0 uses the hardware file's cap, otherwise the smaller of the two",
            integer_range=_int_range(0, 10000)))
        d("supply_pressure", 0.0, ParameterDescriptor(
            description="tank gauge pressure, Pa; 0 keeps the calibration's",
            floating_point_range=_float_range(0.0, 1.0e6)))
        d("volume_curves", "", ParameterDescriptor(
            description="V(p) curve JSON; '' asks simulation_node's get_volume_curves service"))
        d("volume_curves_service", topics.VOLUME_CURVES_SERVICE, read_only(
            "simulation_node's V(p) service; relative names resolve in the node's namespace"))
        d("status_period", 0.2, ParameterDescriptor(description="s between STATUS polls",
                                                    floating_point_range=_float_range(0.01, 10.0)))
        d("autostart", False, read_only("configure and activate at start"))
        d("max_target_age", 0.0, ParameterDescriptor(
            description="s: a pose target whose header stamp is older than this is dropped with a warning "
                        "instead of run late; 0 (default) keeps every target, because stamps from a simulated "
                        "clock or a replayed bag are on another clock than this node's",
            floating_point_range=_float_range(0.0, 60.0)))
        d("atmospheric_pressure", STANDARD_ATMOSPHERE_PA, ParameterDescriptor(
            description="Pa absolute: the room's pressure, added to the sensors' gauge readings for "
                        "sensor_msgs/FluidPressure, which is absolute",
            floating_point_range=_float_range(1.0e4, 1.2e5)))
        # The link and its limits are read at configure: a change takes effect at the next one,
        # and is refused while configured rather than accepted and silently not applied.
        refuse_changes_while(self, CONFIGURE_PARAMETERS, self._configured,
                             "read at configure; deactivate and clean up the driver first, then configure again")
        self._lock = threading.RLock()
        self._client: ValveArrayClient | None = None
        self._heartbeat_interval_s = SerialParams().heartbeat_interval_s  # set again by on_configure
        # A client configure has said HELLO on but not yet handed over: on_error vents and closes it.
        self._opening: ValveArrayClient | None = None
        self._sensor: SensorParams | None = None
        self._sensed_publishers: dict[str, Publisher] = {}
        self._sensor_topics_checked: tuple[str, ...] | None = None
        self._implausible_sensors: list[str] = []
        self._estopped = False
        # What raised in the last transition callback, and what on_error reported about it.
        self._transition_error: str | None = None
        self._error_report: str | None = None
        self._limits: Limits | None = None
        self._calibration: CalibrationParams | None = None
        self._table: PressureTable | None = None
        self._curves: list[VolumeCurve] | None = None
        self._curve_names: list[str] | None = None
        self._curves_from_file = False
        self._bundle_path: str | None = None
        self._driver: PoseDriver | None = None
        # The driver a new design replaced, until its successor takes over its pressure estimate.
        self._superseded: PoseDriver | None = None
        self._active = False
        self._vent_error: str | None = None
        self._configure_error = ""
        self._last_rtt = 0.0
        self._last_ack = 0.0
        self._group = MutuallyExclusiveCallbackGroup()
        self._command_pub = self.create_publisher(ValveCommand, topics.VALVE_COMMANDS, qos.COMMANDS)
        self._pressure_pub = self.create_publisher(ChamberPressures, topics.CHAMBER_PRESSURES, qos.COMMANDS)
        self._state_pub = self.create_publisher(ValveState, topics.VALVE_STATE, qos.STATE)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, qos.STATE)
        self.create_subscription(Design, topics.DESIGN, self._on_design, qos.LATCHED, callback_group=self._group)
        self.create_subscription(PoseTarget, topics.POSE_TARGET, self._on_pose_target, qos.COMMANDS,
                                 callback_group=self._group)
        self.create_service(Trigger, "~/vent_all", self._srv_vent_all, callback_group=self._group)
        self.create_service(Trigger, "~/estop", self._srv_estop, callback_group=self._group)
        self._curves_client: Client[GetVolumeCurves.Request, GetVolumeCurves.Response] = self.create_client(
            GetVolumeCurves, self.get_parameter("volume_curves_service").value)
        self._status_timer: Timer | None = None
        self._start_status_timer()
        self._heartbeat_timer: Timer | None = None
        self._curves_timer: Timer | None = None
        self._curves_pending = False
        self._curves_service_seen: float | None = None  # time.monotonic() it was first seen
        if self.get_parameter("autostart").value:
            if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                raise PneuError(f"valve_driver_node: configure failed on port {self.get_parameter('port').value!r}: "
                                f"{self._configure_error or 'see the log'}")
            self.trigger_activate()

    # ---------------------------------------------------------------- lifecycle

    def _configured(self) -> bool:
        """Whether the link parameters are in use: any state but unconfigured and finalized."""
        return self._state_machine.current_state[1] not in ("unconfigured", "finalized")

    @_reported("configure")
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Open the port, say HELLO, vent every chamber and wait until the device counts it as a
        full vent. A problem found before the board has answered HELLO is a FAILURE that leaves
        nothing open (the node stays unconfigured). Once the board is there it may hold pressure,
        so a vent it does not acknowledge raises: rclpy then runs on_error, which vents if it can
        and closes the port."""
        try:
            hardware_file = self.get_parameter("hardware_file").value or None
            hardware = load_hardware_config(hardware_file)
            limits = effective_limits(hardware.limits, self.get_parameter("max_pulse_ms").value,
                                      self.get_parameter("heartbeat_timeout_ms").value)
            calibration = load_calibration(
                calibration_file_of(hardware_file, self.get_parameter("calibration_file").value))
            supply_override = self.get_parameter("supply_pressure").value
            if supply_override > 0:
                calibration = dataclasses.replace(calibration, supply_pressure=supply_override)
            serial = serial_settings(hardware.serial, self.get_parameter("baudrate").value,
                                     self.get_parameter("timeout_s").value, self.get_parameter("retries").value,
                                     self.get_parameter("heartbeat_interval_s").value)
            if serial.heartbeat_interval_s * 1000.0 > limits.heartbeat_ms / 3.0:
                raise InputError(f"heartbeat_interval_s: {serial.heartbeat_interval_s} s is more than a third of the "
                                 f"device's heartbeat_ms {limits.heartbeat_ms}: one late beat would vent every chamber")
            self._heartbeat_interval_s = serial.heartbeat_interval_s
            curves_file = self.get_parameter("volume_curves").value
            # Read before the port opens: a bad file is then a plain FAILURE with nothing left open.
            curves = load_volume_curves(curves_file, with_names=True) if curves_file else None
            transport = open_transport(self.get_parameter("port").value, serial.baudrate, serial.timeout_s,
                                       serial.retries, serial)
            client = ValveArrayClient(transport, limits=limits)
            client.on_handshake = lambda _info: self._on_rehandshake(client)
            started = time.monotonic()
            info = client.connect()  # closes the transport again if HELLO fails
            self._last_rtt = time.monotonic() - started
        except PneuError as exc:
            self._configure_error = str(exc)
            self.get_logger().error(f"configure: {exc}")
            return TransitionCallbackReturn.FAILURE
        with self._lock:
            self._opening = client
        try:
            # The board may still hold pressure from an earlier session (a real Uno resets
            # and vents when the port opens, a simulator or a USB bridge may not), while a
            # new driver's estimate starts at 0 Pa: vent until the device counts it as a full
            # vent, so that both agree. Not published as a ValveCommand, since no pose
            # target caused it.
            client.vent_all()
            patience_s = 3.0 * limits.full_vent_ms / 1000.0 + 2.0
            client.wait_vented(patience_s, poll_s=min(0.05, limits.heartbeat_ms / 4000.0))
        except PneuError as exc:
            self._configure_error = f"the board answered HELLO but did not confirm the vent ({exc})"
            raise HardwareError(self._configure_error) from exc
        self._last_ack = time.monotonic()
        with self._lock:
            self._limits, self._calibration, self._client, self._opening = limits, calibration, client, None
            self._sensor = hardware.sensor
            if curves is not None:
                self._curves, self._curve_names = curves
                self._curves_from_file = True
            # A fresh, vented session: earlier errors and the e-stop are history.
            self._vent_error = self._transition_error = self._error_report = None
            self._configure_error = ""
            self._estopped = False
            self._rebuild_driver()
        self.get_logger().info(f"connected: firmware {'.'.join(map(str, info.firmware_version))}, "
                               f"protocol {info.protocol_version}, "
                               f"{info.n_chambers} chamber(s); vented all chambers")
        self.get_logger().info(f"limits: max_pulse_ms {limits.max_pulse_ms}, heartbeat_ms {limits.heartbeat_ms}, "
                               f"inflate_budget_ms {limits.inflate_budget_ms}, full_vent_ms {limits.full_vent_ms}")
        # Valve state is polled while configured, active or not: after an e-stop it shows the vent.
        self._start_status_timer()  # at the status_period set now
        return TransitionCallbackReturn.SUCCESS

    def _on_rehandshake(self, client: ValveArrayClient) -> None:
        """The link was reset and the board said HELLO again: vent, and refuse pose targets until
        the vent has run (see PoseDriver.link_reset)."""
        with self._lock:
            driver = self._driver or self._superseded
            if driver is not None:
                driver.link_reset()
            else:
                client.vent_all()
        self.get_logger().warning("link reset: new HELLO; vented all chambers, pose targets are refused until "
                                  "the vent has run full_vent_ms")

    @_reported("activate")
    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        with self._lock:
            self._active = True
            self._estopped = False
        self._heartbeat_timer = self.create_timer(self._heartbeat_interval_s, self._heartbeat,
                                                  callback_group=self._group)
        return super().on_activate(state)

    @_reported("deactivate")
    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._make_safe("deactivate")
        return super().on_deactivate(state)

    @_reported("cleanup")
    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._close()
        return TransitionCallbackReturn.SUCCESS

    @_reported("shutdown")
    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._make_safe("shutdown")
        self._close()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """ErrorProcessing: a transition callback raised (see :func:`_reported`). Vent every
        chamber if a link is open (the deactivate path), close the port, and report in the log
        and on /diagnostics. SUCCESS takes the node to unconfigured, from where configure may be
        tried again; FAILURE, when even the cleanup raised, to finalized, as the ROS 2 lifecycle
        design asks when a full cleanup is not possible. ``state`` is the state the failed
        transition started from."""
        why = self._transition_error or f"a transition from {state.label} failed"
        self._transition_error = None
        with self._lock:
            try:
                if self._client is None and self._opening is not None:
                    self._client = self._opening  # configure got as far as HELLO
                self._opening = None
                linked = self._client is not None
                vent_error = self._make_safe("error")  # also stops the heartbeat and disables commands
                self._close()
            except Exception as exc:  # noqa: BLE001  (whatever failed, the node must end in finalized)
                self._client = self._driver = self._superseded = None
                self._error_report = f"{why}; cleanup failed ({type(exc).__name__}: {exc}); finalized"
                self.get_logger().error(f"on_error: {self._error_report}")
                return TransitionCallbackReturn.FAILURE
            if not linked:
                vented = "no link was open, nothing to vent"
            elif vent_error is None:
                vented = "vented all chambers"
            else:
                vented = f"{vent_error}; the device's heartbeat watchdog vents once the host is quiet"
            self._error_report = f"{why}; {vented}; port closed"
        self.get_logger().error(f"on_error: {self._error_report}; unconfigured")
        return TransitionCallbackReturn.SUCCESS

    def _transition_raised(self, transition: str, exc: Exception) -> None:
        """Log what a transition callback raised and keep it for on_error (see :func:`_reported`)."""
        if isinstance(exc, PneuError):
            detail = str(exc)
            self.get_logger().error(f"{transition}: {detail}")
        else:  # not raised on purpose: a bug, whose traceback is worth having
            detail = f"{type(exc).__name__}: {exc}"
            self.get_logger().error(f"{transition}: {detail}\n{traceback.format_exc()}")
        self._transition_error = f"{transition} raised: {detail}"
        if transition == "configure":
            self._configure_error = detail

    def _start_status_timer(self) -> None:
        """(Re)start the timer of STATUS polls and /diagnostics at ``status_period``. It runs in every
        lifecycle state from the start, so that diagnostics never go silent."""
        if self._status_timer is not None:
            self.destroy_timer(self._status_timer)
        self._status_timer = self.create_timer(self.get_parameter("status_period").value, self._publish_status,
                                               callback_group=self._group)

    def on_process_exit(self) -> None:
        """Called by the runner on SIGINT: never leave a chamber inflating."""
        self._make_safe("exit")
        self._close()

    def _make_safe(self, why: str) -> str | None:
        """Disable commands and vent; returns None if the device acknowledged the VENT, else why not."""
        with self._lock:
            self._active = False
            if self._heartbeat_timer is not None:
                self.destroy_timer(self._heartbeat_timer)
            self._heartbeat_timer = None
            if self._client is None:
                # Not kept in _vent_error: with no link, no vent of this node has failed.
                return "not configured: no link to the valve array, nothing vented"
            try:
                (self._driver or self._client).vent_all()
                self.get_logger().info(f"{why}: vented all chambers")
                self._vent_error = None
            except PneuError as exc:
                # The firmware's heartbeat watchdog vents on its own once the host goes quiet.
                self.get_logger().error(f"{why}: vent failed ({exc}); the device watchdog will vent")
                self._vent_error = f"vent failed: {exc}"
            return self._vent_error

    def _close(self) -> None:
        with self._lock:
            # The status timer keeps running: with no link it publishes the diagnostics alone.
            if self._client is not None:
                self._client.close()
            self._client = self._driver = self._superseded = None

    # ---------------------------------------------------------------- design and curves

    def _on_design(self, msg: Design) -> None:
        try:
            table = PressureTable.from_flat(msg.chamber_names, msg.target_names, list(msg.pressures))
        except PneuError as exc:
            self.get_logger().error(f"design: {exc}")
            return
        with self._lock:
            current = self._table
            if (current is not None and msg.bundle_path == self._bundle_path
                    and (current.chamber_names, current.target_names) == (table.chamber_names, table.target_names)
                    and np.array_equal(current.pressures, table.pressures)):
                return  # the same design again (a restarted design_node publishes it anew)
            if self._bundle_path is not None and msg.bundle_path != self._bundle_path and not self._curves_from_file:
                # Another design: the V(p) curves of the old one no longer apply; ask again.
                self.get_logger().info(f"new design {msg.bundle_path!r}: dropping the V(p) curves of "
                                       f"{self._bundle_path!r}")
                self._curves = self._curve_names = None
                self._set_driver_aside()  # pose targets wait for the new curves
            self._bundle_path = msg.bundle_path
            self._table = table
            self._rebuild_driver()
        if self._curves is None and not self.get_parameter("volume_curves").value and self._curves_timer is None:
            self._curves_timer = self.create_timer(0.2, self._poll_curves, callback_group=self._group)

    def _poll_curves(self) -> None:
        """Ask simulation_node for the V(p) curves until they arrive (it may start after us)."""
        if self._curves is not None:
            if self._curves_timer is not None:
                self.destroy_timer(self._curves_timer)
            self._curves_timer = None
        elif not self._curves_client.service_is_ready():
            self._curves_service_seen = None
        elif self._curves_service_seen is None:
            self._curves_service_seen = time.monotonic()
        elif not self._curves_pending and time.monotonic() - self._curves_service_seen >= qos.SERVICE_SETTLE_S:
            # Asked only once the response path has had time to match: a dropped response
            # would leave the request pending for ever.
            self._curves_pending = True
            future = self._curves_client.call_async(GetVolumeCurves.Request(samples=0))
            future.add_done_callback(self._on_curves)

    def _on_curves(self, future: Future[GetVolumeCurves.Response]) -> None:
        # Pending until the curves are stored: the poll timer, which runs meanwhile, would
        # otherwise ask again while this answer is being turned into a driver.
        try:
            response = future.result()
            if response is None or not response.success:
                self.get_logger().error(f"V(p) curves: {getattr(response, 'message', 'no answer')}")
                return
            try:
                curves = [VolumeCurve(np.array(c.pressures, dtype=np.float64), np.array(c.volumes, dtype=np.float64))
                          for c in response.curves]
            except PneuError as exc:
                self.get_logger().error(f"V(p) curves: {exc}")
                return
            with self._lock:
                self._curves = curves
                self._curve_names = [c.chamber_name for c in response.curves]
                self._rebuild_driver()
        finally:
            self._curves_pending = False

    def _set_driver_aside(self) -> None:
        """No driver until the next rebuild, which takes over the valves' history from this one."""
        self._superseded, self._driver = self._driver or self._superseded, None

    def _rebuild_driver(self) -> None:
        if (self._client is None or self._table is None or self._curves is None or self._limits is None
                or self._calibration is None):
            return
        names = list(self._table.chamber_names)
        if self._curve_names is not None and any(self._curve_names) and self._curve_names != names:
            self._set_driver_aside()
            self.get_logger().error(f"driver: V(p) curves are for chambers {self._curve_names}, the design has "
                                    f"{names}; pose targets are ignored until they match")
            return
        try:
            model = InflationModel(self._curves, self._calibration, len(self._table.chamber_names),
                                   max_pulse_ms=self._limits.max_pulse_ms, full_vent_ms=self._limits.full_vent_ms)
            old, previous = self._driver, self._driver or self._superseded
            driver = PoseDriver(self._client, model, self._table)
            self._driver, self._superseded = driver, None  # the node's hook handles link resets
            if previous is not None and previous.model.n_chambers == model.n_chambers:
                # The valves are still doing what the old driver sent: keep that history.
                driver.take_over(previous)
            elif previous is not None:
                # A design with other chambers on the same valves: what each holds is not known.
                driver.vent_unknown("a design on other chambers")
            # With no driver before it, the chambers are at 0 Pa: configure vented them for
            # full_vent_ms, and only VENTs have been sent since.
            # "ready" once per driver; a rebuild (new limits, the same design again) only updates it.
            self.get_logger().info(f"{'ready' if old is None else 'updated'}: {len(self._table.chamber_names)} "
                                   f"chamber(s), {len(self._table.target_names)} target(s)")
            supply = self._calibration.supply_pressure
            beyond = [name for name, row in zip(self._table.target_names, self._table.pressures, strict=True)
                      if row.max() > supply]
            if beyond:
                self.get_logger().warning(
                    f"target(s) {', '.join(beyond)} ask up to {self._table.pressures.max() / 1e3:.1f} kPa gauge, above "
                    f"the supply pressure {supply / 1e3:.1f} kPa: they will be refused (raise the regulator and "
                    f"supply_pressure, or design with --set optimize.max_pressure=...)")
        except PneuError as exc:
            self.get_logger().error(f"driver: {exc}")

    # ---------------------------------------------------------------- commands

    def _on_pose_target(self, msg: PoseTarget) -> None:
        with self._lock:
            if not self._active or self._driver is None:
                why = "inactive" if not self._active else "no design / V(p) curves yet"
                self.get_logger().warning(f"pose target {msg.index} (step {msg.step}) ignored: {why}")
                return
            max_age = float(self.get_parameter("max_target_age").value)
            stamp = msg.header.stamp
            if max_age > 0 and (stamp.sec or stamp.nanosec):
                age = (self.get_clock().now() - Time.from_msg(stamp)).nanoseconds * 1e-9
                if age > max_age:
                    self.get_logger().warning(f"pose target {msg.index} (step {msg.step}) dropped: {age:.2f} s old "
                                              f"(max_target_age {max_age:g} s)")
                    return
            try:
                started = time.monotonic()
                sent = self._driver.go_to(msg.index)
                self._last_rtt = time.monotonic() - started
                self._last_ack = time.monotonic()
            except PneuError as exc:
                self.get_logger().error(f"pose target {msg.index} (step {msg.step}): {exc}")
                return
            command = ValveCommand()
            command.header.stamp = self.get_clock().now().to_msg()
            # The frame's protocol sequence number (0..255, wraps), as the message documents.
            command.seq = sent.frame_seq if sent.frame_seq is not None else 0
            command.target_index = msg.index
            command.chambers = [p.chamber for p in sent.pulses]
            command.actions = [_ACTIONS[p.kind] for p in sent.pulses]
            command.durations = [p.ms / 1000.0 for p in sent.pulses]
            self._command_pub.publish(command)
            pressures = ChamberPressures()
            pressures.header.stamp = command.header.stamp
            pressures.chamber_names = list(self._driver.table.chamber_names)
            pressures.pressures = [float(p) for p in sent.target_pressures]
            pressures.target_index = msg.index
            self._pressure_pub.publish(pressures)

    def _heartbeat(self) -> None:
        with self._lock:
            if self._client is None:
                return
            try:
                self._client.heartbeat()
                self._last_ack = time.monotonic()
            except PneuError as exc:
                self.get_logger().error(f"heartbeat: {exc}")

    def _publish_status(self) -> None:
        """Every ``status_period``, in every lifecycle state: poll STATUS while a link is open and
        publish the valve state and the sensed pressures; publish /diagnostics always."""
        with self._lock:
            stamp = self.get_clock().now().to_msg()
            if self._client is None:
                self._diagnostics_pub.publish(self._diagnostics(stamp))
                return
            if not self._active and self._vent_error is not None:
                # Our VENT failed: stay quiet on the link so the firmware's heartbeat watchdog vents
                # instead (a STATUS poll is a valid frame and would feed it); diagnostics say why.
                self._diagnostics_pub.publish(self._diagnostics(stamp))
                return
            link = LinkStatus()
            state = ValveState()
            status: DeviceStatus | None = None
            link_error: str | None = None
            try:
                started = time.monotonic()
                status = self._client.status()
                self._last_rtt = time.monotonic() - started
                self._last_ack = time.monotonic()
                link.state = LinkStatus.CONNECTED if status.fault_flags == 0 else LinkStatus.FAULT
                state.inflate_open = [c.inflate_open for c in status.chambers]
                state.exhaust_open = [c.exhaust_open for c in status.chambers]
                state.remaining = [(c.remaining_ms or 0) / 1000.0 for c in status.chambers]
                state.fault_flags = status.fault_flags
                link.crc_errors, link.nacks = status.crc_errors, status.nacks
            except PneuError as exc:
                link.state = LinkStatus.DISCONNECTED
                link_error = str(exc)
                self.get_logger().error(f"status: {exc}", throttle_duration_sec=2.0)
            if self._driver is not None:
                state.estimated_pressure = [float(p) for p in self._driver.estimate()]  # running pulses included
            info = self._client.info
            link.rtt = self._last_rtt
            link.heartbeat_age = time.monotonic() - self._last_ack
            link.firmware_version = ".".join(map(str, info.firmware_version)) if info else ""
            link.protocol_version = info.protocol_version if info else 0
            state.link = link
            state.header.stamp = stamp
            self._state_pub.publish(state)
            if status is not None:
                self._publish_sensed(status, stamp)
            self._diagnostics_pub.publish(self._diagnostics(stamp, link, state, link_error))

    def _publish_sensed(self, status: DeviceStatus, stamp: TimeMsg) -> None:
        """sensor_msgs/FluidPressure for each design chamber whose sensor gave a plausible reading.

        With no design yet nothing is published: the topics are named after the design's chambers.
        One topic per chamber rather than one topic with the chamber in ``header.frame_id``: RViz's
        FluidPressure display and Foxglove's Plot panel take a topic (a plot series is
        ``/pneu/sensed_pressure/chamber_0.fluid_pressure``), one topic per sensor is how sensor_msgs
        drivers publish, and ``frame_id`` is a TF frame (REP 103), which a chamber name is not.
        """
        self._implausible_sensors = []
        if self._table is None or self._sensor is None:
            return
        names = tuple(self._table.chamber_names)
        sensed = sensed_pressures(status, self._sensor, len(names))
        topic_names = sensed_pressure_topics(names)
        if self._sensor_topics_checked != names:
            self._sensor_topics_checked = names
            renamed = [f"{n!r} -> {t}" for n, t in zip(names, topic_names, strict=True)
                       if t != f"{topics.SENSED_PRESSURE}/{n}"]
            if renamed:
                self.get_logger().warning(f"sensed pressures: chamber names that are no ROS name are published by "
                                          f"index: {', '.join(renamed)}")
        atmospheric = float(self.get_parameter("atmospheric_pressure").value)
        for index, gauge in sensed.gauge.items():
            message = FluidPressure()
            message.header.stamp = stamp
            # The sensors sit in the object's chambers, which have no TF frames of their own.
            message.header.frame_id = topics.OBJECT_FRAME
            message.fluid_pressure = absolute_pressure(gauge, atmospheric)
            message.variance = 0.0  # unknown, as sensor_msgs/FluidPressure defines 0
            publisher = self._sensed_publishers.get(topic_names[index])
            if publisher is None:
                # Reliable, as RViz and Foxglove subscribe by default (a best-effort publisher
                # would not match them); volatile, depth 10 like the valve state.
                publisher = self.create_publisher(FluidPressure, topic_names[index], qos.STATE)
                self._sensed_publishers[topic_names[index]] = publisher
            publisher.publish(message)
        self._implausible_sensors = [f"{names[i]} ({raw} counts)" for i, raw in sensed.implausible.items()]

    def _diagnostics(self, stamp: TimeMsg, link: LinkStatus | None = None, state: ValveState | None = None,
                     link_error: str | None = None) -> DiagnosticArray:
        """The valve array's diagnostic status; ``link`` and ``state`` None when no STATUS was polled."""
        names = {LinkStatus.DISCONNECTED: "disconnected", LinkStatus.CONNECTING: "connecting",
                 LinkStatus.CONNECTED: "connected", LinkStatus.FAULT: "fault"}
        lifecycle_state = self._state_machine.current_state[1]
        level, message = diagnostic_summary(
            lifecycle_state, linked=self._client is not None, link_state=None if link is None else link.state,
            vent_error=self._vent_error, link_error=link_error,
            fault_flags=0 if state is None else state.fault_flags, estopped=self._estopped,
            last_error=self._error_report or self._configure_error or None,
            implausible_sensors=self._implausible_sensors if link is not None else ())
        # diagnostic_updater's conventions: "<node name>: <component>", and "none" for no hardware id.
        status = DiagnosticStatus(name=f"{self.get_name()}: {DIAGNOSTIC_COMPONENT}",
                                  hardware_id=self.get_parameter("port").value or "none", level=level, message=message)
        values: list[tuple[str, object]] = [("lifecycle_state", lifecycle_state)]
        if link is not None and state is not None:
            values += [
                ("link_state", names.get(link.state, "?")), ("rtt_s", f"{link.rtt:.4f}"),
                ("crc_errors", link.crc_errors), ("nacks", link.nacks),
                ("heartbeat_age_s", f"{link.heartbeat_age:.3f}"),
                ("firmware_version", link.firmware_version), ("fault_flags", state.fault_flags)]
        values += [("vent", self._vent_error or "ok"), ("estopped", self._estopped),
                   ("implausible_sensors", ", ".join(self._implausible_sensors) or "none"),
                   ("last_error", self._error_report or self._configure_error or "none")]
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values]
        array = DiagnosticArray(status=[status])
        array.header.stamp = stamp
        return array

    # ---------------------------------------------------------------- services

    def _srv_vent_all(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self._lock:
            try:
                if self._client is None:
                    raise PneuError("not configured: no link to the valve array")
                (self._driver or self._client).vent_all()
                self._vent_error = None
                response.success, response.message = True, "vented"
            except PneuError as exc:
                if self._client is not None:  # a vent that failed, not a missing link
                    self._vent_error = f"vent failed: {exc}"
                response.success, response.message = False, str(exc)
        return response

    def _srv_estop(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self._lock:
            if self._active:
                self.trigger_deactivate()  # on_deactivate vents (via _make_safe)
                error = self._vent_error
            else:
                error = self._make_safe("estop")
            self._estopped = True  # shown on /diagnostics until activated again
            if error is None:
                response.success, response.message = True, "vented; commands disabled until activated again"
            else:
                response.success, response.message = False, f"{error}; commands disabled until activated again"
        return response


def effective_limits(hardware: Limits, max_pulse_ms: int, heartbeat_timeout_ms: int) -> Limits:
    """The hardware file's limits, tightened (never loosened) by the node's parameters (0 = not set)."""
    return dataclasses.replace(
        hardware,
        max_pulse_ms=min(max_pulse_ms, hardware.max_pulse_ms) if max_pulse_ms > 0 else hardware.max_pulse_ms,
        heartbeat_ms=min(heartbeat_timeout_ms, hardware.heartbeat_ms) if heartbeat_timeout_ms > 0
        else hardware.heartbeat_ms)


def diagnostic_summary(lifecycle_state: str, *, linked: bool, link_state: int | None = None,
                       vent_error: str | None = None, link_error: str | None = None, fault_flags: int = 0,
                       estopped: bool = False, last_error: str | None = None,
                       implausible_sensors: Sequence[str] = ()) -> tuple[bytes, str]:
    """Level and message of the valve array's diagnostic status, the most severe condition first.

    ``lifecycle_state`` is the node's state label; ``linked`` whether a link to the board is open;
    ``link_state`` the LinkStatus of this period's STATUS poll (None: no poll, because polls stop
    after a vent that failed while inactive). ERROR: no link, a vent the device did not
    acknowledge, a lost link, a device fault. WARN: an e-stop, a sensor reading that cannot come
    from a connected sensor. OK otherwise.
    """
    if not linked:
        details = [last_error] if last_error else []
        if vent_error and not any(vent_error in d for d in details):
            details.append(vent_error)
        return DiagnosticStatus.ERROR, "; ".join([f"{lifecycle_state}: no link to the valve array", *details])
    if vent_error:
        stopped = "; STATUS polls stopped so that the device's heartbeat watchdog vents" if link_state is None else ""
        return DiagnosticStatus.ERROR, f"{vent_error}{stopped}"
    if link_state == LinkStatus.DISCONNECTED:
        return DiagnosticStatus.ERROR, f"link lost: {link_error or 'no answer to STATUS'}"
    if link_state == LinkStatus.FAULT:
        return DiagnosticStatus.ERROR, f"device fault: flags {fault_flags:#04x}"
    if estopped:
        return DiagnosticStatus.WARN, "e-stopped: vented; commands disabled until activated again"
    if implausible_sensors:
        return DiagnosticStatus.WARN, (f"pressure sensor of {', '.join(implausible_sensors)} cannot come from a "
                                       f"connected sensor (a broken wire or a short?); not published")
    return DiagnosticStatus.OK, f"connected, {lifecycle_state}"


# A ROS 2 name token: letters, digits and underscores, not starting with a digit, no "__".
_NAME_TOKEN = re.compile(r"(?!.*__)[A-Za-z_][A-Za-z0-9_]*")


def sensed_pressure_topics(chamber_names: Sequence[str]) -> list[str]:
    """The FluidPressure topic of each chamber: ``topics.SENSED_PRESSURE/<chamber name>``.

    A chamber name that is not a ROS 2 name token is published as ``chamber_<index>``; should
    that make two topics equal, every chamber is published by index.
    """
    tokens = [name if _NAME_TOKEN.fullmatch(name) else f"chamber_{i}" for i, name in enumerate(chamber_names)]
    if len(set(tokens)) != len(tokens):
        tokens = [f"chamber_{i}" for i in range(len(chamber_names))]
    return [f"{topics.SENSED_PRESSURE}/{token}" for token in tokens]


def main(args: list[str] | None = None) -> int:
    return run_node(ValveDriverNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
