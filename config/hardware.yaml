# Valve-array hardware: pneu valves, pneu calibrate and the valve_driver_node read this file.
# Times in ms (limits) or s (*_s); pressures Pa gauge; volumes m^3.

serial:
  baudrate: 115200         # must equal the firmware build (firmware/Makefile BAUD)
  timeout_s: 0.25          # one attempt's wait for its ACK/NACK
  retries: 3               # retransmissions, same seq (the device never executes a duplicate)
  reconnect_attempts: 5    # reopens of the port after a lost link before giving up
  backoff_s: 0.1           # first reopen delay, doubled up to backoff_max_s
  backoff_max_s: 2.0       # longest delay between two reopens
  open_settle_s: 2.0       # a real Uno resets when the port opens; its bootloader runs ~1.6 s
  heartbeat_interval_s: 0.08 # <= heartbeat_ms / 3: three beats per watchdog timeout, so one beat
                             # 170 ms late (a loaded scheduler) still does not vent

# Interlock limits sent with SET_LIMITS after HELLO. The firmware refuses values outside
# firmware/limits.h [floor, ceiling]; nothing can switch an interlock off. valve_driver_node's
# max_pulse_ms / heartbeat_timeout_ms parameters can only tighten max_pulse_ms / heartbeat_ms.
limits:
  max_pulse_ms: 2000       # longest single pulse
  inflate_budget_ms: 10000 # cumulative inflate time per chamber between full vents
  min_off_ms: 20           # a valve stays closed at least this long
  heartbeat_ms: 250        # no valid frame this long: close inflation, open exhaust valves (every
                           # exhaust is open <= heartbeat_ms + min_off_ms + ~1 ms = 271 ms after the
                           # host's last frame: firmware/limits.h)
  full_vent_ms: 1500       # exhaust open this long re-zeroes the budget (and the observer); shorter: partial
  switch_gap_ms: 5         # break-before-make between a chamber's two valves

# Valve pins (Arduino numbers; 14..19 = A0..A5). Must equal firmware/pinmap.h.
pins:
  c0_inflate: 2
  c0_exhaust: 3
  c1_inflate: 4
  c1_exhaust: 5
  c2_inflate: 6
  c2_exhaust: 7
  c3_inflate: 8
  c3_exhaust: 9
  c4_inflate: 10
  c4_exhaust: 11
  c5_inflate: 12
  c5_exhaust: 13
  c6_inflate: 14
  c6_exhaust: 15
  c7_inflate: 16
  c7_exhaust: 17

# Analog pressure sensors (chambers 0 and 1, on A4 and A5): p = (counts - offset) * pa_per_count.
sensor:
  offset_counts: 102.4     # ADC counts at 0 Pa gauge (0.5 V of a 0.5-4.5 V sensor)
  pa_per_count: 122.0703125 # 100 kPa over 819.2 counts

# Closed-loop inflation on a sensed chamber (pneu_ros.actuate.closed_loop).
closed_loop:
  hysteresis_pa: 500.0     # band around the target: no pulse while the pressure is within it
  step_ms: 15              # longest pulse of one control step
  timeout_s: 10.0          # give up when the target is not reached within this

# Stand-in chamber V(p) (V0 + (V1 - V0) p / (p + p_half)) until the FEM design gives its own.
chamber:
  rest_volume: 2.0e-05     # V0, m^3
  inflated_volume: 4.5e-05 # V1, m^3: the volume approached at high pressure
  half_pressure: 25000.0   # p_half: halfway from V0 to V1 at this gauge pressure
  max_pressure: 150000.0   # top of the stand-in curve (Pa gauge)

calibration_file: calibration.yaml
