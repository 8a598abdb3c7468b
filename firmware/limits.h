/* Interlock limits of the valve-array firmware, in ms.
 *
 * Each limit has a boot default, a floor and a ceiling. SET_LIMITS may move a limit only
 * inside [floor, ceiling]; no frame can disable an interlock. config/hardware.yaml holds the
 * values the host sends after HELLO, and tests/firmware checks they are inside these bounds.
 * The order of the fields is the wire order of HELLO and SET_LIMITS (docs/protocol.md).
 */
#ifndef PNEU_LIMITS_H
#define PNEU_LIMITS_H

/* 0: longest single pulse (inflate or exhaust). */
#define LIMIT_MAX_PULSE_MS_DEFAULT 2000
#define LIMIT_MAX_PULSE_MS_FLOOR 1
#define LIMIT_MAX_PULSE_MS_CEILING 5000
/* 1: cumulative inflate time per chamber between two full vents. */
#define LIMIT_INFLATE_BUDGET_MS_DEFAULT 10000
#define LIMIT_INFLATE_BUDGET_MS_FLOOR 1
#define LIMIT_INFLATE_BUDGET_MS_CEILING 30000
/* 2: shortest time a valve stays closed before it may open again. */
#define LIMIT_MIN_OFF_MS_DEFAULT 20
#define LIMIT_MIN_OFF_MS_FLOOR 5
#define LIMIT_MIN_OFF_MS_CEILING 1000
/* 3: no valid frame for this long vents every chamber. 250 ms: a soft chamber at several hundred
 * kPa must not stay inflated long after the host has gone, and the vent must be complete within
 * 300 ms of the host's last frame: 250 + min_off_ms 20 (an exhaust valve that closed just before
 * the trip waits its off-time; an inflation valve closing costs only switch_gap_ms 5) + about
 * 1 ms of loop pass and frame time = 271 ms worst case (tests/firmware/test_link_loss.py). The
 * host beats every 80 ms (config/hardware.yaml heartbeat_interval_s), three beats per timeout:
 * a healthy link trips only if the host's scheduler holds a beat back by more than 170 ms, far
 * above the tens of ms seen under CPU load (benchmarks/bench_link_soak.py measures the gaps). */
#define LIMIT_HEARTBEAT_MS_DEFAULT 250
#define LIMIT_HEARTBEAT_MS_FLOOR 50
#define LIMIT_HEARTBEAT_MS_CEILING 5000
/* 4: an exhaust valve open this long without a break is a full vent (resets the budget). */
#define LIMIT_FULL_VENT_MS_DEFAULT 1500
#define LIMIT_FULL_VENT_MS_FLOOR 100
#define LIMIT_FULL_VENT_MS_CEILING 10000
/* 5: break-before-make gap between closing one valve of a chamber and opening the other. */
#define LIMIT_SWITCH_GAP_MS_DEFAULT 5
#define LIMIT_SWITCH_GAP_MS_FLOOR 2
#define LIMIT_SWITCH_GAP_MS_CEILING 100

#define LIMIT_COUNT 6

#endif
