"""Names of the pneu topics.

The graph's own topics are relative: they resolve in the node's namespace, so that
``ros2 launch pneu_ros pneu_graph.launch.py namespace:=rig_a`` (or ``pneu graph --namespace
rig_a``) holds one rig under ``/rig_a/pneu/...`` and a second rig can run beside it. With no
namespace they are ``/pneu/...``. ``/diagnostics`` and ``/clock`` stay absolute, as ROS 2's
diagnostic aggregator and ``use_sim_time`` expect; diagnostics name their node instead.
"""

DESIGN = "pneu/design"
POSE_TARGET = "pneu/pose_target"
CHAMBER_PRESSURES = "pneu/chamber_pressures"
VALVE_COMMANDS = "pneu/valve_commands"
VALVE_STATE = "pneu/valve_state"
PREDICTED_SURFACE = "pneu/predicted_surface"
PREDICTED_SURFACE_MARKER = "pneu/predicted_surface_marker"
# sensor_msgs/FluidPressure of each chamber that has a pressure sensor, one topic per chamber:
# SENSED_PRESSURE + "/" + the chamber's name (valve_driver_node.sensed_pressure_topics).
SENSED_PRESSURE = "pneu/sensed_pressure"
DIAGNOSTICS = "/diagnostics"
CLOCK = "/clock"

# What each topic carries, for the generated tables (pneu_ros.nodes.reference); keyed by the
# name without a namespace. Private topics are keyed NODE/NAME.
DESCRIPTIONS = {
    DESIGN: "the current design: chamber and target names, pressure per target and chamber (Pa gauge, "
            "row-major), per-target Hausdorff, bundle path; late joiners get it",
    POSE_TARGET: "the pose to take: target index (-1 = rest), name, sequence id, step, hold (s)",
    CHAMBER_PRESSURES: "the gauge pressures (Pa) commanded for a pose, which simulation_node predicts",
    VALVE_COMMANDS: "every frame sent to the valve array: chamber, INFLATE/EXHAUST/HOLD, duration (s), "
                    "protocol sequence number, target index",
    VALVE_STATE: "valve states, estimated pressures, link state, round-trip time, CRC/NACK counters, "
                 "heartbeat age, firmware version",
    PREDICTED_SURFACE: "the simulated outer surface (m), chamber volumes (m³), nearest target and its "
                       "Hausdorff distance over the bounding-box diagonal",
    PREDICTED_SURFACE_MARKER: "the predicted surface for RViz or Foxglove: a TRIANGLE_LIST coloured blue "
                              "(on the commanded target) to red (marker_full_scale away), grey at rest",
    DIAGNOSTICS: "the valve driver's health, as diagnostic_updater publishes it",
    "pose_sequencer_node/script": "a YAML or JSON sequence to play; `mode: append` appends, otherwise it replaces",
    "pose_sequencer_node/script_status": "the answer to each script: `accepted: ...` or `refused: ...` with the "
                                         "reason",
}

# Services other nodes call, relative to the namespace like the topics.
VOLUME_CURVES_SERVICE = "simulation_node/get_volume_curves"
SEQUENCER_START_SERVICE = "pose_sequencer_node/start"

# frame_id of every stamped message that carries the object's geometry (REP 103 body frame; the
# design's rest shape, metres). Both geometry nodes take it as their ``frame_id`` parameter.
OBJECT_FRAME = "pneu_object"
