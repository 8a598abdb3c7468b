/* Valve-array firmware for pneu_ros (paper Sec. 6, Fig. 3): one inflation valve (to the
 * regulated tank) and one exhaust valve (to the atmosphere) per chamber, up to 8 chambers.
 *
 * Everything is non-blocking: loop() reads serial bytes, answers complete frames, hands
 * replies to the UART a few bytes per pass and steps each chamber's state machine on
 * micros(), so several chambers run timed pulses at once with well under 1 ms of jitter.
 * The safety rules are enforced here and nowhere else:
 *   - a chamber never has both valves open (break-before-make gap between them);
 *   - a single pulse is capped; the inflate time between two full vents is budgeted;
 *   - a valve stays closed for a minimum off-time before it reopens;
 *   - no valid frame for heartbeat_ms: every inflation valve closes, every exhaust opens;
 *   - boot vents every chamber, and the AVR hardware watchdog resets a hung loop.
 * Limits can be tightened by SET_LIMITS inside [floor, ceiling] (limits.h), never removed.
 * The wire format is in protocol.h and docs/protocol.md.
 */
#include <Arduino.h>
#include <avr/wdt.h>
#include <string.h>

#include "limits.h"
#include "pinmap.h"
#include "protocol.h"

/* MCUSR survives into .init3 only; read it before anything clears it, and stop a watchdog
 * that is still running after a watchdog reset (it would keep resetting during setup). */
uint8_t reset_cause __attribute__((section(".noinit")));
extern "C" void pneu_save_reset_cause(void) __attribute__((naked, used, section(".init3")));
extern "C" void pneu_save_reset_cause(void) {
    reset_cause = MCUSR;
    MCUSR = 0;
    wdt_disable();
}

struct Valve {
    uint8_t pin;
    bool open;
    bool min_off_elapsed;  // closed for at least min_off_ms
    bool gap_elapsed;      // closed for at least switch_gap_ms
    uint32_t changed_us;   // micros() of the last open/close
};

enum Want : uint8_t { WANT_NONE = 0, WANT_INFLATE = 1, WANT_EXHAUST = 2 };

struct Chamber {
    Valve inflate;
    Valve exhaust;
    int8_t sensor_channel;
    uint8_t want;          // which valve should be open
    bool latched;          // exhaust stays open until the next command (vent)
    bool running;          // the wanted valve is open and its timer started
    bool vent_credited;    // this exhaust opening already counted as a full vent
    uint32_t duration_us;
    uint32_t started_us;
    uint32_t budget_used_ms;
};

static const uint8_t kInflatePins[PNEU_N_CHAMBERS] = PNEU_INFLATE_PINS;
static const uint8_t kExhaustPins[PNEU_N_CHAMBERS] = PNEU_EXHAUST_PINS;
static const int8_t kSensorChannels[PNEU_N_CHAMBERS] = PNEU_SENSOR_CHANNELS;
static const uint16_t kLimitFloor[LIMIT_COUNT] = {
    LIMIT_MAX_PULSE_MS_FLOOR, LIMIT_INFLATE_BUDGET_MS_FLOOR, LIMIT_MIN_OFF_MS_FLOOR,
    LIMIT_HEARTBEAT_MS_FLOOR, LIMIT_FULL_VENT_MS_FLOOR, LIMIT_SWITCH_GAP_MS_FLOOR};
static const uint16_t kLimitCeiling[LIMIT_COUNT] = {
    LIMIT_MAX_PULSE_MS_CEILING, LIMIT_INFLATE_BUDGET_MS_CEILING, LIMIT_MIN_OFF_MS_CEILING,
    LIMIT_HEARTBEAT_MS_CEILING, LIMIT_FULL_VENT_MS_CEILING, LIMIT_SWITCH_GAP_MS_CEILING};
static const uint16_t kLimitDefault[LIMIT_COUNT] = {
    LIMIT_MAX_PULSE_MS_DEFAULT, LIMIT_INFLATE_BUDGET_MS_DEFAULT, LIMIT_MIN_OFF_MS_DEFAULT,
    LIMIT_HEARTBEAT_MS_DEFAULT, LIMIT_FULL_VENT_MS_DEFAULT, LIMIT_SWITCH_GAP_MS_DEFAULT};
enum { L_MAX_PULSE = 0, L_BUDGET, L_MIN_OFF, L_HEARTBEAT, L_FULL_VENT, L_GAP };

static Chamber chambers[PNEU_N_CHAMBERS];
static uint16_t limits[LIMIT_COUNT];
static uint32_t limits_us[LIMIT_COUNT];  // the same in µs: no 32-bit multiply in the loop

static void set_limit(uint8_t k, uint16_t ms) {
    limits[k] = ms;
    limits_us[k] = (uint32_t)ms * 1000UL;
}

static uint8_t fault_flags;
static uint16_t count_frames_ok, count_crc_errors, count_frame_errors, count_nacks,
    count_duplicates, count_heartbeat_trips;

static uint32_t last_valid_us;
static bool heartbeat_armed;

static uint8_t rx_buf[PNEU_MAX_PAYLOAD + 8];
static uint8_t rx_len;
static bool rx_overflow;

static bool have_last;
static uint8_t last_seq;
static uint16_t last_crc;
static uint8_t reply[PNEU_MAX_REPLY_PAYLOAD];
static uint8_t reply_len;

/* The encoded reply (delimiter included) not yet handed to the UART. Writing a whole STATUS
 * reply at once held the loop for about 0.7 ms (with its CRC and encoding, 1.6 ms, and a
 * pulse ran up to 1.9 ms long); a few bytes per pass keep a pulse's end on time. No frame is
 * handled while a reply is pending, so one buffer is enough. */
#define TX_BYTES_PER_PASS 16
static uint8_t tx_frame[PNEU_MAX_REPLY_PAYLOAD + PNEU_CRC_LEN + 4];
static uint8_t tx_len, tx_sent;

/* ---------------------------------------------------------------- valves */

/* µs from t to now; 0 if t is (a few µs) after now, which happens when t was stamped after
 * the caller sampled now. Never a huge wrapped value that would end a pulse at once. */
static uint32_t since(uint32_t now, uint32_t t) {
    int32_t d = (int32_t)(now - t);
    return d > 0 ? (uint32_t)d : 0;
}

/* The switching time is read after the pin changed, never before: off-times and gaps are
 * measured from it, and a time stamp earlier than the pin change would let them run short. */
static void valve_write(Valve &v, bool open) {
    if (v.open == open) return;
    v.open = open;
    v.min_off_elapsed = false;
    v.gap_elapsed = false;
    digitalWrite(v.pin, open ? PNEU_VALVE_OPEN_LEVEL : !PNEU_VALVE_OPEN_LEVEL);
    v.changed_us = micros();
}

/* Off-time flags are latched while the loop runs, which makes them immune to micros()
 * wrapping every 71 minutes. */
static void valve_age(Valve &v, uint32_t now) {
    if (v.open) return;
    uint32_t off_us = since(now, v.changed_us);
    if (!v.min_off_elapsed && off_us >= limits_us[L_MIN_OFF]) v.min_off_elapsed = true;
    if (!v.gap_elapsed && off_us >= limits_us[L_GAP]) v.gap_elapsed = true;
}

static uint32_t remaining_inflate_ms(const Chamber &c, uint32_t now) {
    if (c.want != WANT_INFLATE) return 0;
    if (!c.running) return c.duration_us / 1000UL;
    uint32_t elapsed = since(now, c.started_us);
    return elapsed >= c.duration_us ? 0 : (c.duration_us - elapsed) / 1000UL;
}

/* A new command replaces the chamber's current one; inflate time not yet spent goes back
 * to the budget, so a preempted pulse is charged only for what it used. */
static void chamber_release(Chamber &c, uint32_t now) {
    uint32_t refund = remaining_inflate_ms(c, now);
    c.budget_used_ms = refund >= c.budget_used_ms ? 0 : c.budget_used_ms - refund;
    c.want = WANT_NONE;
    c.running = false;
    c.latched = false;
}

static void chamber_step(Chamber &c, uint32_t now) {
    valve_age(c.inflate, now);
    valve_age(c.exhaust, now);
    if (c.want == WANT_NONE) {
        valve_write(c.inflate, false);
        valve_write(c.exhaust, false);
        return;
    }
    Valve &mine = c.want == WANT_INFLATE ? c.inflate : c.exhaust;
    Valve &other = c.want == WANT_INFLATE ? c.exhaust : c.inflate;
    valve_write(other, false);
    if (!c.running) {
        if (mine.open || (mine.min_off_elapsed && other.gap_elapsed)) {
            bool was_open = mine.open;
            if (!was_open) c.vent_credited = false;
            valve_write(mine, true);
            c.running = true;
            /* a fresh opening is timed from its pin change; a continued one from now */
            c.started_us = was_open ? now : mine.changed_us;
        }
        return;
    }
    uint32_t elapsed = since(now, c.started_us);
    if (c.want == WANT_EXHAUST && !c.vent_credited && since(now, mine.changed_us) >= limits_us[L_FULL_VENT]) {
        c.vent_credited = true;
        c.budget_used_ms = 0;
    }
    if (!c.latched && elapsed >= c.duration_us) {
        valve_write(mine, false);
        c.want = WANT_NONE;
        c.running = false;
    }
}

/* Also called between the slow parts of a frame (ADC reads, decoding, encoding), so that no
 * part of the loop delays a pulse's end by more than a fraction of a millisecond. */
static void step_chambers(void) {
    uint32_t now = micros();
    for (uint8_t i = 0; i < PNEU_N_CHAMBERS; ++i) chamber_step(chambers[i], now);
}

static void vent_all(void) {
    for (uint8_t i = 0; i < PNEU_N_CHAMBERS; ++i) {
        uint32_t now = micros();
        Chamber &c = chambers[i];
        chamber_release(c, now);
        c.want = WANT_EXHAUST;
        c.latched = true;
        chamber_step(c, now);
    }
}

static uint8_t chamber_state(const Chamber &c) {
    if (c.want == WANT_INFLATE) return c.running ? PNEU_STATE_INFLATING : PNEU_STATE_PENDING_INFLATE;
    if (c.want == WANT_EXHAUST) {
        if (c.latched) return PNEU_STATE_VENTING;
        return c.running ? PNEU_STATE_EXHAUSTING : PNEU_STATE_PENDING_EXHAUST;
    }
    return PNEU_STATE_IDLE;
}

static uint16_t chamber_remaining_ms(const Chamber &c, uint32_t now) {
    if (c.want == WANT_NONE) return 0;
    if (c.latched) return 0xFFFF;
    if (!c.running) return (uint16_t)(c.duration_us / 1000UL);
    uint32_t elapsed = since(now, c.started_us);
    return elapsed >= c.duration_us ? 0 : (uint16_t)((c.duration_us - elapsed) / 1000UL);
}

/* ---------------------------------------------------------------- replies */

static void put_u16(uint8_t *p, uint16_t v) { p[0] = v & 0xFF; p[1] = v >> 8; }
static void put_u32(uint8_t *p, uint32_t v) {
    for (uint8_t k = 0; k < 4; ++k) p[k] = (v >> (8 * k)) & 0xFF;
}
static uint16_t get_u16(const uint8_t *p) { return (uint16_t)p[0] | ((uint16_t)p[1] << 8); }

/* Queues the frame; loop() writes it out. */
static void send_payload(const uint8_t *payload, uint8_t len) {
    uint8_t framed[PNEU_MAX_REPLY_PAYLOAD + PNEU_CRC_LEN];
    memcpy(framed, payload, len);
    uint16_t crc = pneu_crc16(payload, len);
    framed[len] = crc >> 8;
    framed[len + 1] = crc & 0xFF;
    step_chambers();
    tx_len = (uint8_t)pneu_cobs_encode(framed, len + PNEU_CRC_LEN, tx_frame);
    tx_frame[tx_len++] = 0;
    tx_sent = 0;
}

static void begin_reply(uint8_t seq, uint8_t type) {
    reply[0] = PNEU_PROTOCOL_VERSION;
    reply[1] = seq;
    reply[2] = type;
    reply_len = PNEU_HEADER_LEN;
}

static void nack(uint8_t seq, uint8_t reason, uint8_t detail) {
    begin_reply(seq, PNEU_TYPE_NACK);
    reply[reply_len++] = reason;
    reply[reply_len++] = detail;
    ++count_nacks;
}

/* A NACK for a frame whose header cannot be trusted: sent, never cached for dedup. */
static void nack_unframed(uint8_t seq, uint8_t reason) {
    uint8_t p[PNEU_HEADER_LEN + 2] = {PNEU_PROTOCOL_VERSION, seq, PNEU_TYPE_NACK, reason, 0};
    ++count_nacks;
    send_payload(p, sizeof p);
}

static void put_limits(void) {
    for (uint8_t k = 0; k < LIMIT_COUNT; ++k) {
        put_u16(reply + reply_len, limits[k]);
        reply_len += 2;
    }
}

/* ---------------------------------------------------------------- commands */

static void do_hello(uint8_t seq) {
    fault_flags = (reset_cause & _BV(WDRF)) ? PNEU_FLAG_FAULT_WATCHDOG_RESET : 0;
    begin_reply(seq, PNEU_TYPE_ACK);
    reply[reply_len++] = PNEU_TYPE_HELLO;
    reply[reply_len++] = PNEU_PROTOCOL_VERSION;
    reply[reply_len++] = PNEU_FW_MAJOR;
    reply[reply_len++] = PNEU_FW_MINOR;
    reply[reply_len++] = PNEU_FW_PATCH;
    reply[reply_len++] = PNEU_N_CHAMBERS;
    reply[reply_len++] = reset_cause;
    uint8_t sensor_mask = 0;
    for (uint8_t i = 0; i < PNEU_N_CHAMBERS; ++i)
        if (kSensorChannels[i] >= 0) sensor_mask |= (uint8_t)(1 << i);
    reply[reply_len++] = sensor_mask;
    put_limits();
}

static void do_status(uint8_t seq, uint32_t now) {
    begin_reply(seq, PNEU_TYPE_ACK);
    reply[reply_len++] = PNEU_TYPE_STATUS;
    put_u32(reply + reply_len, millis());
    reply_len += 4;
    reply[reply_len++] = fault_flags;
    reply[reply_len++] = reset_cause;
    reply[reply_len++] = PNEU_PROTOCOL_VERSION;
    reply[reply_len++] = PNEU_FW_MAJOR;
    reply[reply_len++] = PNEU_FW_MINOR;
    reply[reply_len++] = PNEU_FW_PATCH;
    reply[reply_len++] = PNEU_N_CHAMBERS;
    const uint16_t counters[6] = {count_frames_ok, count_crc_errors, count_frame_errors,
                                  count_nacks, count_duplicates, count_heartbeat_trips};
    for (uint8_t k = 0; k < 6; ++k) {
        put_u16(reply + reply_len, counters[k]);
        reply_len += 2;
    }
    for (uint8_t i = 0; i < PNEU_N_CHAMBERS; ++i) {
        const Chamber &c = chambers[i];
        reply[reply_len++] = chamber_state(c);
        reply[reply_len++] = (c.inflate.open ? 1 : 0) | (c.exhaust.open ? 2 : 0);
        put_u16(reply + reply_len, chamber_remaining_ms(c, now));
        put_u16(reply + reply_len + 2, c.budget_used_ms > 0xFFFF ? 0xFFFF : (uint16_t)c.budget_used_ms);
        uint16_t raw = 0xFFFF;
        if (c.sensor_channel >= 0) {
            raw = (uint16_t)analogRead(A0 + c.sensor_channel);
            step_chambers();
        }
        put_u16(reply + reply_len + 4, raw);
        reply_len += 6;
    }
}

/* All items are checked before any is applied: a PULSE is accepted or refused as a whole. */
static void do_pulse(uint8_t seq, const uint8_t *body, uint8_t body_len, uint32_t now) {
    if (body_len == 0 || body_len % PNEU_PULSE_ITEM_LEN != 0 ||
        body_len / PNEU_PULSE_ITEM_LEN > PNEU_N_CHAMBERS) {
        nack(seq, PNEU_REASON_BAD_LENGTH, 0);
        return;
    }
    uint8_t n = body_len / PNEU_PULSE_ITEM_LEN;
    uint8_t seen = 0;
    for (uint8_t k = 0; k < n; ++k) {
        const uint8_t *item = body + k * PNEU_PULSE_ITEM_LEN;
        uint8_t ch = item[0], action = item[1];
        uint16_t ms = get_u16(item + 2);
        if (ch >= PNEU_N_CHAMBERS || (seen & (1 << ch))) { nack(seq, PNEU_REASON_BAD_CHAMBER, k); return; }
        seen |= (uint8_t)(1 << ch);
        if (action > PNEU_ACTION_EXHAUST) { nack(seq, PNEU_REASON_BAD_ACTION, k); return; }
        if (action == PNEU_ACTION_HOLD) continue;
        if (ms == 0) { nack(seq, PNEU_REASON_BAD_DURATION, k); return; }
        if (ms > limits[L_MAX_PULSE]) {
            fault_flags |= PNEU_FLAG_FAULT_CAP;
            nack(seq, PNEU_REASON_PULSE_CAP, k);
            return;
        }
        if (action == PNEU_ACTION_INFLATE) {
            const Chamber &c = chambers[ch];
            uint32_t used = c.budget_used_ms - min(c.budget_used_ms, remaining_inflate_ms(c, now));
            if (used + ms > limits[L_BUDGET]) {
                fault_flags |= PNEU_FLAG_FAULT_BUDGET;
                nack(seq, PNEU_REASON_BUDGET, k);
                return;
            }
        }
    }
    for (uint8_t k = 0; k < n; ++k) {
        const uint8_t *item = body + k * PNEU_PULSE_ITEM_LEN;
        Chamber &c = chambers[item[0]];
        uint16_t ms = get_u16(item + 2);
        /* A fresh time stamp per chamber: a valve's recorded switching time must never be
         * earlier than its pin change, or the off-time and gap checks would run short. */
        now = micros();
        chamber_release(c, now);
        if (item[1] == PNEU_ACTION_INFLATE) {
            c.want = WANT_INFLATE;
            c.budget_used_ms += ms;
        } else if (item[1] == PNEU_ACTION_EXHAUST) {
            c.want = WANT_EXHAUST;
        }
        c.duration_us = (uint32_t)ms * 1000UL;
        chamber_step(c, now);
    }
    begin_reply(seq, PNEU_TYPE_ACK);
    reply[reply_len++] = PNEU_TYPE_PULSE;
}

static void do_set_limits(uint8_t seq, const uint8_t *body, uint8_t body_len) {
    if (body_len != 2 * LIMIT_COUNT) { nack(seq, PNEU_REASON_BAD_LENGTH, 0); return; }
    for (uint8_t k = 0; k < LIMIT_COUNT; ++k) {
        uint16_t v = get_u16(body + 2 * k);
        if (v < kLimitFloor[k] || v > kLimitCeiling[k]) { nack(seq, PNEU_REASON_BAD_LIMITS, k); return; }
    }
    for (uint8_t k = 0; k < LIMIT_COUNT; ++k) set_limit(k, get_u16(body + 2 * k));
    begin_reply(seq, PNEU_TYPE_ACK);
    reply[reply_len++] = PNEU_TYPE_SET_LIMITS;
    put_limits();
}

static void handle_frame(const uint8_t *encoded, uint8_t len, uint32_t now) {
    uint8_t payload[PNEU_MAX_PAYLOAD + 8];
    int n = pneu_cobs_decode(encoded, len, payload);
    if (n < PNEU_HEADER_LEN + PNEU_CRC_LEN) {
        ++count_frame_errors;
        nack_unframed(n >= 2 ? payload[1] : 0, PNEU_REASON_BAD_FRAME);
        return;
    }
    uint8_t plen = (uint8_t)(n - PNEU_CRC_LEN);
    uint16_t crc = ((uint16_t)payload[plen] << 8) | payload[plen + 1];
    if (pneu_crc16(payload, plen) != crc) {
        ++count_crc_errors;
        nack_unframed(payload[1], PNEU_REASON_BAD_CRC);
        return;
    }
    uint8_t seq = payload[1], type = payload[2];
    step_chambers();
    now = micros();  /* decoding took a while; time the command from here */
    if (payload[0] != PNEU_PROTOCOL_VERSION) {
        nack_unframed(seq, PNEU_REASON_BAD_VERSION);
        return;
    }
    /* A valid frame, whatever it asks for, proves the host is alive. */
    ++count_frames_ok;
    last_valid_us = now;
    heartbeat_armed = true;
    if (type != PNEU_TYPE_HELLO && have_last && seq == last_seq && crc == last_crc) {
        ++count_duplicates;
        send_payload(reply, reply_len);
        return;
    }
    const uint8_t *body = payload + PNEU_HEADER_LEN;
    uint8_t body_len = plen - PNEU_HEADER_LEN;
    switch (type) {
        case PNEU_TYPE_HELLO:
            if (body_len) nack(seq, PNEU_REASON_BAD_LENGTH, 0); else do_hello(seq);
            break;
        case PNEU_TYPE_STATUS:
            if (body_len) nack(seq, PNEU_REASON_BAD_LENGTH, 0); else do_status(seq, now);
            break;
        case PNEU_TYPE_PULSE:
            do_pulse(seq, body, body_len, now);
            break;
        case PNEU_TYPE_VENT:
            if (body_len) { nack(seq, PNEU_REASON_BAD_LENGTH, 0); break; }
            vent_all();
            begin_reply(seq, PNEU_TYPE_ACK);
            reply[reply_len++] = PNEU_TYPE_VENT;
            break;
        case PNEU_TYPE_HEARTBEAT:
            if (body_len) { nack(seq, PNEU_REASON_BAD_LENGTH, 0); break; }
            begin_reply(seq, PNEU_TYPE_ACK);
            reply[reply_len++] = PNEU_TYPE_HEARTBEAT;
            break;
        case PNEU_TYPE_SET_LIMITS:
            do_set_limits(seq, body, body_len);
            break;
        default:
            nack(seq, PNEU_REASON_UNKNOWN_TYPE, type);
            break;
    }
    have_last = true;
    last_seq = seq;
    last_crc = crc;
    send_payload(reply, reply_len);
}

/* ---------------------------------------------------------------- main */

void setup() {
    uint32_t now = micros();
    for (uint8_t k = 0; k < LIMIT_COUNT; ++k) set_limit(k, kLimitDefault[k]);
    for (uint8_t i = 0; i < PNEU_N_CHAMBERS; ++i) {
        Chamber &c = chambers[i];
        memset(&c, 0, sizeof c);
        /* What the chambers hold is unknown after a reset (a brown-out, the watchdog, a port
         * open): the boot vent counts as a full vent only once it has run full_vent_ms, and
         * until then the inflate budget is spent, so no reset can refill it early. */
        c.budget_used_ms = LIMIT_INFLATE_BUDGET_MS_CEILING;
        c.inflate.pin = kInflatePins[i];
        c.exhaust.pin = kExhaustPins[i];
        c.sensor_channel = kSensorChannels[i];
        Valve *valves[2] = {&c.inflate, &c.exhaust};
        for (uint8_t k = 0; k < 2; ++k) {
            digitalWrite(valves[k]->pin, !PNEU_VALVE_OPEN_LEVEL);
            pinMode(valves[k]->pin, OUTPUT);
            valves[k]->changed_us = now;
            /* At power-up no valve has just closed: the first vent must not wait. */
            valves[k]->min_off_elapsed = true;
            valves[k]->gap_elapsed = true;
        }
    }
    vent_all();
    wdt_enable(WDTO_250MS);
    Serial.begin(PNEU_BAUD);
}

void loop() {
    wdt_reset();
    step_chambers();
    uint32_t now = micros();
    if (heartbeat_armed && since(now, last_valid_us) >= limits_us[L_HEARTBEAT]) {
        heartbeat_armed = false;
        ++count_heartbeat_trips;
        fault_flags |= PNEU_FLAG_FAULT_HEARTBEAT;
        vent_all();
    }
    if (tx_sent < tx_len) {
        /* Serial.write must never block the valve timing: write only what fits. */
        uint8_t n = min((uint8_t)(tx_len - tx_sent), (uint8_t)TX_BYTES_PER_PASS);
        if (Serial.availableForWrite() >= n) {
            Serial.write(tx_frame + tx_sent, n);
            tx_sent += n;
        }
        return;  // the next frame waits until this reply is out
    }
    while (Serial.available()) {
        uint8_t b = (uint8_t)Serial.read();
        if (b != 0) {
            if (rx_len < sizeof rx_buf) rx_buf[rx_len++] = b; else rx_overflow = true;
            continue;
        }
        now = micros();
        if (rx_overflow) {
            ++count_frame_errors;
            fault_flags |= PNEU_FLAG_FAULT_RX_OVERFLOW;
            nack_unframed(0, PNEU_REASON_FRAME_TOO_LONG);
        } else if (rx_len > 0) {
            handle_frame(rx_buf, rx_len, now);
        }
        rx_len = 0;
        rx_overflow = false;
        break;  // one frame per loop pass, then step the valves again
    }
}
