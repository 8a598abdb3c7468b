# Pneumatic calibration of the valve array (pneu calibrate). SI units: conductances m^3/(s Pa),
# volumes m^3, pressures Pa gauge, times s, temperature K.
#
# supply_pressure is the rig's regulated supply, and the one number every stage shares: the
# design bounds every pressure by it (config/design.yaml optimize.max_pressure: supply), the
# valve driver and the simulated rig (pneu graph --sim, pneu demo) use it. Default 200 kPa
# gauge: what a small diaphragm pump gives an Arduino valve board, such as the Soft Robotics
# Toolkit's Control Board (pump "up to 30 psi", 207 kPa; softroboticstoolkit.com, Control Board
# v1). Set it to your regulator's setting.
calibration:
  sonic_conductance: 2.0e-09     # ISO 6358 C of the inflation path, m^3/(s Pa)
  exhaust_conductance: 2.0e-09   # C of the exhaust path
  critical_pressure_ratio: 0.4   # ISO 6358 b, in (0, 1)
  dead_volume: 2.0e-06           # tubes and fittings between valve and chamber, m^3
  supply_pressure: 200000.0      # the regulated supply, Pa gauge (see above)
  valve_dead_time: 0.005         # net delay from the command to the start of flow, s
  temperature: 293.15            # supply gas, K
  process: isothermal            # isothermal or adiabatic filling
