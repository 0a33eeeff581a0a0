#include "proto.h"

#include <string.h>

/* CRC-8/SMBUS: poly x^8+x^2+x+1, init 0, no reflection. Catches every single-byte
 * error and every burst up to 8 bits; check value of "123456789" is 0xF4. */
uint8_t proto_crc8(const uint8_t *data, size_t len)
{
    uint8_t crc = 0;
    size_t i;
    for (i = 0; i < len; i++) {
        uint8_t bit;
        crc ^= data[i];
        for (bit = 0; bit < 8; bit++) {
            crc = (uint8_t)((crc & 0x80u) ? (uint8_t)((crc << 1) ^ 0x07u) : (uint8_t)(crc << 1));
        }
    }
    return crc;
}

void proto_parser_init(proto_parser *p, proto_mode mode)
{
    memset(p, 0, sizeof *p);
    p->mode = mode;
    p->state = PS_WAIT_START;
}

int proto_is_motion(uint8_t type)
{
    return type == PT_FORWARD || type == PT_LEFT || type == PT_RIGHT || type == PT_RESUME;
}

uint8_t proto_frame_len(proto_mode mode, uint8_t type)
{
    if (mode == PROTO_MODE_THESIS) {
        switch (type) {
        case PT_FORWARD: case PT_LEFT: case PT_RIGHT: case PT_RESUME:
        case PT_PAUSE: case PT_STATUS_REQ: case PT_STATUS:
            return PROTO_THESIS_LEN;
        default:
            return 0;
        }
    }
    switch (type) {
    case PT_FORWARD: case PT_LEFT: case PT_RIGHT: case PT_RESUME: case PT_COMMIT:
    case PT_PAUSE: case PT_STOP: case PT_STATUS_REQ: case PT_HEARTBEAT: case PT_NAK:
        return PROTO_SAFE_LEN;
    case PT_STATUS:
        return PROTO_SAFE_STATUS_LEN;
    default:
        return 0;
    }
}

static uint16_t get16(const uint8_t *b) { return (uint16_t)(b[0] | (b[1] << 8)); }

static void put16(uint8_t *b, uint16_t v)
{
    b[0] = (uint8_t)(v & 0xFFu);
    b[1] = (uint8_t)(v >> 8);
}

size_t proto_encode(proto_mode mode, const proto_frame *f, uint8_t *out)
{
    out[0] = PROTO_START;
    out[1] = f->type;
    if (mode == PROTO_MODE_THESIS) {
        put16(&out[2], f->type == PT_STATUS ? f->travelled : f->arg);
        return PROTO_THESIS_LEN;
    }
    if (f->type == PT_STATUS) {
        out[2] = f->req;
        out[3] = f->cmd;
        out[4] = f->state;
        out[5] = f->reason;
        put16(&out[6], f->travelled);
        put16(&out[8], f->left);
        put16(&out[10], f->right);
        out[12] = proto_crc8(out, 12);
        return PROTO_SAFE_STATUS_LEN;
    }
    out[2] = f->seq;
    put16(&out[3], f->arg);
    out[5] = proto_crc8(out, 5);
    return PROTO_SAFE_LEN;
}

static void decode(proto_mode mode, const uint8_t *b, proto_frame *f)
{
    memset(f, 0, sizeof *f);
    f->type = b[1];
    if (mode == PROTO_MODE_THESIS) {
        if (f->type == PT_STATUS) {
            f->travelled = get16(&b[2]);
        } else {
            f->arg = get16(&b[2]);
        }
        return;
    }
    if (f->type == PT_STATUS) {
        f->req = b[2];
        f->cmd = b[3];
        f->state = b[4];
        f->reason = b[5];
        f->travelled = get16(&b[6]);
        f->left = get16(&b[8]);
        f->right = get16(&b[10]);
    } else {
        f->seq = b[2];
        f->arg = get16(&b[3]);
    }
}

/* Drop buf[0..n) and any following bytes up to the next start byte. */
static void shift(proto_parser *p, uint8_t n)
{
    uint8_t i = n;
    while (i < p->len && p->buf[i] != PROTO_START) {
        i++;
        p->noise++;
    }
    memmove(p->buf, p->buf + i, (size_t)(p->len - i));
    p->len = (uint8_t)(p->len - i);
    p->state = p->len ? PS_IN_FRAME : PS_WAIT_START;
}

int proto_pending(proto_parser *p, proto_frame *out)
{
    while (p->len >= 2) {
        uint8_t need = proto_frame_len(p->mode, p->buf[1]);
        if (need == 0) {
            p->rejects++;
            shift(p, 1);
            continue;
        }
        if (p->len < need) {
            return 0;
        }
        if (p->mode == PROTO_MODE_SAFE && proto_crc8(p->buf, (size_t)(need - 1)) != p->buf[need - 1]) {
            p->rejects++;
            shift(p, 1); /* the frame may have begun at a later start byte */
            continue;
        }
        decode(p->mode, p->buf, out);
        shift(p, need);
        return 1;
    }
    return 0;
}

int proto_feed(proto_parser *p, uint8_t byte, proto_frame *out)
{
    p->idle_ticks = 0;
    if (p->state == PS_WAIT_START) {
        if (byte != PROTO_START) {
            p->noise++;
            return 0;
        }
        p->state = PS_IN_FRAME;
    }
    p->buf[p->len++] = byte; /* len < PROTO_MAX_FRAME: a full buffer always resolves below */
    return proto_pending(p, out);
}

void proto_idle_tick(proto_parser *p, uint8_t limit)
{
    if (p->state != PS_IN_FRAME) {
        return;
    }
    if (++p->idle_ticks >= limit) {
        p->rejects++;
        p->len = 0;
        p->state = PS_WAIT_START;
        p->idle_ticks = 0;
    }
}
