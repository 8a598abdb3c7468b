/* Wire protocol of the valve array: framing, CRC and the fixed layout (docs/protocol.md).
 *
 * A frame on the wire is COBS(payload || crc16_be(payload)) followed by one 0x00 byte.
 * payload = version u8, seq u8, type u8, body. Multi-byte body fields are little-endian.
 * The numeric codes (types, actions, reasons, flags, states) come from protocol_codes.csv,
 * turned into build/include/protocol_codes.h by the Makefile; the Python codec reads the
 * same CSV, so the two sides cannot drift apart.
 */
#ifndef PNEU_PROTOCOL_H
#define PNEU_PROTOCOL_H

#include <stdint.h>
#include <stddef.h>
#include <util/crc16.h>
#include "protocol_codes.h"

#define PNEU_FW_MAJOR 1
#define PNEU_FW_MINOR 0
#define PNEU_FW_PATCH 2

#define PNEU_HEADER_LEN 3
#define PNEU_CRC_LEN 2
/* Largest decoded payload the firmware accepts (a PULSE of 8 items is 3 + 32 bytes). */
#define PNEU_MAX_PAYLOAD 48
/* Largest payload it sends (STATUS with 8 chambers is 3 + 1 + 23 + 8 * 8 = 91 bytes). */
#define PNEU_MAX_REPLY_PAYLOAD 96
#define PNEU_PULSE_ITEM_LEN 4

/* CRC-16/CCITT-FALSE: polynomial 0x1021, initial value 0xFFFF, no reflection, no xor-out.
 * avr-libc's _crc_xmodem_update is exactly this MSB-first 0x1021 step, in a few cycles and
 * without a table: a STATUS reply's CRC takes about 5x less time than the C form did. */
static inline uint16_t pneu_crc16(const uint8_t *data, size_t len) {
    uint16_t crc = 0xFFFF;
    for (size_t i = 0; i < len; ++i) crc = _crc_xmodem_update(crc, data[i]);
    return crc;
}

/* COBS-encode len bytes into out (room for len + len / 254 + 1). Returns the encoded length;
 * the encoding contains no 0x00, so 0x00 can delimit frames. */
static inline size_t pneu_cobs_encode(const uint8_t *in, size_t len, uint8_t *out) {
    size_t code_at = 0, o = 1;
    uint8_t code = 1;
    for (size_t i = 0; i < len; ++i) {
        if (in[i] == 0) {
            out[code_at] = code;
            code_at = o++;
            code = 1;
        } else {
            out[o++] = in[i];
            if (++code == 0xFF) {
                out[code_at] = code;
                code_at = o++;
                code = 1;
            }
        }
    }
    out[code_at] = code;
    return o;
}

/* COBS-decode len bytes (without the delimiter) into out. Returns the decoded length, or
 * -1 when the input is not valid COBS (a 0x00 inside, or a code running past the end). */
static inline int pneu_cobs_decode(const uint8_t *in, size_t len, uint8_t *out) {
    size_t i = 0, o = 0;
    while (i < len) {
        uint8_t code = in[i++];
        if (code == 0) return -1;
        for (uint8_t k = 1; k < code; ++k) {
            if (i >= len || in[i] == 0) return -1;
            out[o++] = in[i++];
        }
        if (code != 0xFF && i < len) out[o++] = 0;
    }
    return (int)o;
}

#endif
