#include <string.h>

#include "../core/proto.h"
#include "check.h"

static size_t feed_all(proto_parser *p, const uint8_t *b, size_t n, proto_frame *out, size_t max)
{
    size_t i, got = 0;
    proto_frame f;
    for (i = 0; i < n; i++) {
        int r = proto_feed(p, b[i], &f);
        while (r) {
            if (got < max) {
                out[got] = f;
            }
            got++;
            r = proto_pending(p, &f);
        }
    }
    return got;
}

void test_crc_check_value(void)
{
    CHECK_EQ(proto_crc8((const uint8_t *)"123456789", 9), 0xF4);
}

void test_every_safe_type_roundtrips(void)
{
    static const uint8_t types[] = {PT_FORWARD, PT_LEFT, PT_RIGHT, PT_RESUME, PT_COMMIT, PT_PAUSE,
                                    PT_STOP, PT_STATUS_REQ, PT_HEARTBEAT, PT_NAK};
    size_t i;
    for (i = 0; i < sizeof types; i++) {
        proto_parser p;
        proto_frame in, out[2];
        uint8_t buf[PROTO_MAX_FRAME];
        size_t n;
        memset(&in, 0, sizeof in);
        in.type = types[i];
        in.seq = (uint8_t)(i * 37u);
        in.arg = (uint16_t)(0x2020u + i * 1001u);
        n = proto_encode(PROTO_MODE_SAFE, &in, buf);
        CHECK_EQ(n, PROTO_SAFE_LEN);
        proto_parser_init(&p, PROTO_MODE_SAFE);
        CHECK_EQ(feed_all(&p, buf, n, out, 2), 1);
        CHECK_EQ(out[0].type, in.type);
        CHECK_EQ(out[0].seq, in.seq);
        CHECK_EQ(out[0].arg, in.arg);
    }
}

void test_status_roundtrip(void)
{
    proto_parser p;
    proto_frame in, out[2];
    uint8_t buf[PROTO_MAX_FRAME];
    memset(&in, 0, sizeof in);
    in.type = PT_STATUS;
    in.req = 200;
    in.cmd = 3;
    in.state = 2;
    in.reason = 5;
    in.travelled = 1234;
    in.left = 0xFFFE;
    in.right = 2;
    CHECK_EQ(proto_encode(PROTO_MODE_SAFE, &in, buf), PROTO_SAFE_STATUS_LEN);
    proto_parser_init(&p, PROTO_MODE_SAFE);
    CHECK_EQ(feed_all(&p, buf, PROTO_SAFE_STATUS_LEN, out, 2), 1);
    CHECK(memcmp(&in, &out[0], sizeof in) == 0);
}

void test_every_single_byte_error_is_rejected(void)
{
    /* every value of every byte after the start byte: no corrupted frame is accepted
     * (drops and inserts are covered by the vectors and the Python property test) */
    proto_frame in, out[4];
    uint8_t good[PROTO_MAX_FRAME], bad[PROTO_MAX_FRAME];
    size_t pos;
    unsigned v;
    memset(&in, 0, sizeof in);
    in.type = PT_FORWARD;
    in.seq = 9;
    in.arg = 250;
    (void)proto_encode(PROTO_MODE_SAFE, &in, good);
    for (pos = 1; pos < PROTO_SAFE_LEN; pos++) {
        for (v = 0; v < 256; v++) {
            proto_parser p;
            if (v == good[pos]) {
                continue;
            }
            memcpy(bad, good, PROTO_SAFE_LEN);
            bad[pos] = (uint8_t)v;
            proto_parser_init(&p, PROTO_MODE_SAFE);
            CHECK_EQ(feed_all(&p, bad, PROTO_SAFE_LEN, out, 4), 0);
        }
    }
}

void test_garbage_never_crashes_and_resyncs(void)
{
    proto_parser p;
    proto_frame in, out[64];
    uint8_t frame[PROTO_MAX_FRAME];
    uint32_t x = 12345u;
    size_t i, got;
    memset(&in, 0, sizeof in);
    in.type = PT_HEARTBEAT;
    in.seq = 1;
    (void)proto_encode(PROTO_MODE_SAFE, &in, frame);
    proto_parser_init(&p, PROTO_MODE_SAFE);
    for (i = 0; i < 100000u; i++) {
        uint8_t b;
        proto_frame f;
        x = x * 1103515245u + 12345u;
        b = (uint8_t)(x >> 16);
        if (proto_feed(&p, b, &f)) {
            while (proto_pending(&p, &f)) {
            }
        }
        CHECK(p.len < PROTO_MAX_FRAME);
    }
    /* a silence longer than the frame gap, then a clean frame, always gets through */
    proto_idle_tick(&p, 2);
    proto_idle_tick(&p, 2);
    got = feed_all(&p, frame, PROTO_SAFE_LEN, out, 64);
    CHECK_EQ(got, 1);
    CHECK_EQ(out[0].type, PT_HEARTBEAT);
}

void test_truncated_frame_dropped_after_gap(void)
{
    proto_parser p;
    proto_frame in, out[2];
    uint8_t frame[PROTO_MAX_FRAME];
    memset(&in, 0, sizeof in);
    in.type = PT_PAUSE;
    in.seq = 4;
    (void)proto_encode(PROTO_MODE_SAFE, &in, frame);
    proto_parser_init(&p, PROTO_MODE_SAFE);
    CHECK_EQ(feed_all(&p, frame, 3, out, 2), 0);
    proto_idle_tick(&p, 2);
    CHECK_EQ(p.state, PS_IN_FRAME);
    proto_idle_tick(&p, 2);
    CHECK_EQ(p.state, PS_WAIT_START);
    CHECK_EQ(p.rejects, 1);
    /* the tail of the old frame is noise now, the next frame parses */
    CHECK_EQ(feed_all(&p, frame + 3, 3, out, 2), 0);
    CHECK_EQ(feed_all(&p, frame, PROTO_SAFE_LEN, out, 2), 1);
    CHECK_EQ(out[0].type, PT_PAUSE);
}

void test_thesis_frames(void)
{
    proto_parser p;
    proto_frame in, out[2];
    uint8_t buf[PROTO_MAX_FRAME];
    memset(&in, 0, sizeof in);
    in.type = PT_LEFT;
    in.arg = 0x1234;
    CHECK_EQ(proto_encode(PROTO_MODE_THESIS, &in, buf), 4);
    CHECK_EQ(buf[0], 32);
    CHECK_EQ(buf[2], 0x34); /* low byte first, as in table 4-4 */
    CHECK_EQ(buf[3], 0x12);
    proto_parser_init(&p, PROTO_MODE_THESIS);
    CHECK_EQ(feed_all(&p, buf, 4, out, 2), 1);
    CHECK_EQ(out[0].arg, 0x1234);
    CHECK_EQ(proto_frame_len(PROTO_MODE_THESIS, PT_COMMIT), 0);
}
