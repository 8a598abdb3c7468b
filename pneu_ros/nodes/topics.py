"""Names of the pneu topics."""

DESIGN = "/pneu/design"
POSE_TARGET = "/pneu/pose_target"
CHAMBER_PRESSURES = "/pneu/chamber_pressures"
VALVE_COMMANDS = "/pneu/valve_commands"
VALVE_STATE = "/pneu/valve_state"
ESTIMATED_PRESSURES = "/pneu/estimated_pressures"
PREDICTED_SURFACE = "/pneu/predicted_surface"
DIAGNOSTICS = "/diagnostics"

# frame_id of every stamped message that carries the object's geometry (REP 103 body frame; the
# design's rest shape, metres). Both geometry nodes take it as their ``frame_id`` parameter.
OBJECT_FRAME = "pneu_object"
