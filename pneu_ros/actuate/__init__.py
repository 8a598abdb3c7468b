"""The hardware bridge: valve-array protocol, transports, device emulator, inflation-time model.

Modules: :mod:`.protocol` (codec), :mod:`.transport` (serial and emulator links),
:mod:`.client` (:class:`~.client.ValveArrayClient`), :mod:`.emulator`, :mod:`.model`
(:class:`~.model.InflationModel`, :class:`~.model.PressureObserver`), :mod:`.driver`
(:class:`~.driver.PoseDriver`: a pose index to inflation-time commands), :mod:`.calibration`,
:mod:`.closed_loop`, :mod:`.sensing`, :mod:`.sequence` (pose sequences), :mod:`.hardware`
(config files), :mod:`.simulator` (the firmware in simavr). Nothing here imports rclpy; the
ROS wrapper is ``pneu_ros.nodes``.
"""

from .calibration import CalibrationFit, InflationCurve, fit_calibration, read_inflation_csv
from .client import CommandRefused, ValveArrayClient
from .closed_loop import HysteresisController, inflate_closed_loop
from .driver import PoseDriver, PressureTable, SentCommand, load_volume_curves, open_transport
from .emulator import DeviceEmulator
from .hardware import (HardwareConfig, SensorParams, SerialParams, load_calibration, load_hardware_config,
                       serial_settings, write_calibration)
from .model import (CalibrationParams, InflationModel, PressureObserver, VolumeCurve, integrate_pressure,
                    synthetic_volume_curve)
from .protocol import Limits, MessageType, PulseCommand
from .sequence import PoseSequence, SequencePlayer, load_sequence
from .simulator import FirmwareSimulator
from .transport import EmulatorTransport, SerialTransport, Transport

__all__ = [
    "CalibrationFit", "CalibrationParams", "CommandRefused", "DeviceEmulator", "EmulatorTransport",
    "FirmwareSimulator", "HardwareConfig", "HysteresisController", "InflationCurve", "InflationModel", "Limits",
    "MessageType", "PoseDriver", "PoseSequence", "PressureObserver", "PressureTable", "PulseCommand", "SensorParams",
    "SentCommand", "SequencePlayer", "SerialParams", "SerialTransport", "Transport", "ValveArrayClient",
    "VolumeCurve", "fit_calibration", "inflate_closed_loop", "integrate_pressure", "load_calibration",
    "load_hardware_config", "load_sequence", "load_volume_curves", "open_transport", "read_inflation_csv",
    "serial_settings", "synthetic_volume_curve", "write_calibration",
]
