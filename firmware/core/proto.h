/*
 * Serial protocol: frame encoder and byte-at-a-time parser (see PROTOCOL.md).
 *
 * Portable C99, no I/O. The same parser decodes both directions: the frame type
 * (second byte) fixes the length, so host->firmware and firmware->host frames share
 * one state machine.
 */
#ifndef KINBOT_PROTO_H
#define KINBOT_PROTO_H

#include <stddef.h>
#include <stdint.h>

#define PROTO_START 0x20u /* the thesis' start byte, unsigned char 32 */
#define PROTO_MAX_FRAME 13u

typedef enum { PROTO_MODE_SAFE = 0, PROTO_MODE_THESIS = 1 } proto_mode;

/* Frame types: ASCII letters so that a hex dump reads like the command. */
enum {
    PT_FORWARD = 'F',   /* arg = cm */
    PT_LEFT = 'L',      /* arg = degrees, counter-clockwise in place */
    PT_RIGHT = 'R',     /* arg = degrees, clockwise in place */
    PT_RESUME = 'G',    /* continue a paused motion */
    PT_COMMIT = 'C',    /* safe mode: arg = pending type | pending crc << 8 */
    PT_PAUSE = 'P',
    PT_STOP = 'X',
    PT_STATUS_REQ = 'S',
    PT_HEARTBEAT = 'H',
    PT_NAK = 'N',       /* firmware -> host, arg = nak code */
    PT_STATUS = 'T'     /* firmware -> host */
};

enum { NAK_NO_PENDING = 1, NAK_MISMATCH = 2, NAK_NOT_PAUSED = 3 };

/* Lengths in bytes. */
#define PROTO_SAFE_LEN 6u
#define PROTO_SAFE_STATUS_LEN 13u
#define PROTO_THESIS_LEN 4u

typedef struct {
    uint8_t type;
    uint8_t seq;      /* safe mode only */
    uint16_t arg;     /* magnitude, commit binding, or nak code */
    /* status frames only */
    uint8_t req;      /* seq of the status request answered */
    uint8_t cmd;      /* seq of the last committed motion */
    uint8_t state;
    uint8_t reason;
    uint16_t travelled; /* cm or degrees of the current motion */
    uint16_t left;    /* cumulative wheel counts, signed, wrapping */
    uint16_t right;
} proto_frame;

typedef enum { PS_WAIT_START = 0, PS_IN_FRAME = 1 } proto_pstate;

typedef struct {
    proto_mode mode;
    proto_pstate state;
    uint8_t buf[PROTO_MAX_FRAME];
    uint8_t len;
    uint8_t idle_ticks;  /* ticks since the last byte, for the inter-byte timeout */
    uint16_t rejects;    /* frames dropped: bad crc or unknown type */
    uint16_t noise;      /* bytes skipped while waiting for a start byte */
} proto_parser;

uint8_t proto_crc8(const uint8_t *data, size_t len);

void proto_parser_init(proto_parser *p, proto_mode mode);

/* Feed one received byte. Returns 1 and fills *out when a valid frame completes. */
int proto_feed(proto_parser *p, uint8_t byte, proto_frame *out);

/* After a frame was returned, bytes left over from a resynchronisation may already
 * hold another complete frame: call until it returns 0. */
int proto_pending(proto_parser *p, proto_frame *out);

/* Called on every control tick; drops a partial frame after `limit` silent ticks. */
void proto_idle_tick(proto_parser *p, uint8_t limit);

/* Length of a frame of `type` in `mode`, 0 if the type is unknown. */
uint8_t proto_frame_len(proto_mode mode, uint8_t type);

/* Encode into out (at least PROTO_MAX_FRAME bytes). Returns the length written. */
size_t proto_encode(proto_mode mode, const proto_frame *f, uint8_t *out);

/* Is this a frame that starts wheels moving (needs a commit in safe mode)? */
int proto_is_motion(uint8_t type);

#endif
