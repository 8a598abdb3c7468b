# Parameters of the pneu_ros node graph (ROS 2 parameter-file format), read by `pneu graph`
# and by launch/pneu_graph.launch.py. Units: s, Pa (gauge), ms where the name says so.
# Sections are keyed /**/NODE so that they apply in any namespace (a launch or `pneu graph --namespace`).
/**/design_node:
  ros__parameters:
    bundle_path: ""
/**/simulation_node:
  ros__parameters:
    bundle_path: ""
/**/pose_sequencer_node:
  ros__parameters:
    sequence_file: ""
    autostart: false               # `pneu graph --sequence` starts it once the valve driver is ready
    tick_period: 0.05               # s, longest between polls; steps are polled for when due
/**/valve_driver_node:
  ros__parameters:
    port: ""                       # pyserial URL, a simulator pty, or emulator://
    baudrate: 0                    # 0 = hardware.yaml's serial.baudrate; likewise timeout_s, retries (-1), heartbeat_interval_s
    hardware_file: ""              # "" = config/hardware.yaml
    calibration_file: ""           # "" = the file hardware.yaml names
    timeout_s: 0.0                 # s per attempt
    retries: -1
    heartbeat_interval_s: 0.0      # s; <= heartbeat_ms / 3: one beat held back still arrives in time
    heartbeat_timeout_ms: 0        # 0 = hardware.yaml's heartbeat_ms; a value can only tighten it
    max_pulse_ms: 0                # 0 = hardware.yaml's cap; a value can only tighten it
    supply_pressure: 0.0           # Pa gauge; 0 keeps the calibration's
    volume_curves: ""              # "" = ask simulation_node
    volume_curves_service: simulation_node/get_volume_curves
    status_period: 0.2             # s; also the /diagnostics period, in every lifecycle state
    atmospheric_pressure: 101325.0 # Pa absolute: FluidPressure = sensed gauge + this
    autostart: false               # pneu graph sets it true
