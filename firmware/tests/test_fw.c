#include <string.h>

#include "../core/app.h"
#include "../core/fw.h"
#include "../hal/host/hal_host.h"
#include "check.h"
#include "sim.h"

static size_t send_frame(fw_t *fw, uint8_t type, uint8_t seq, uint16_t arg, uint8_t *enc)
{
    proto_frame f;
    memset(&f, 0, sizeof f);
    f.type = type;
    f.seq = seq;
    f.arg = arg;
    (void)proto_encode(fw->cfg.mode, &f, enc);
    feed_bytes(fw, enc, proto_frame_len(fw->cfg.mode, type), fw->now_ms);
    return proto_frame_len(fw->cfg.mode, type);
}

/* Collect replies, decoded. */
static size_t replies(fw_t *fw, proto_frame *out, size_t max)
{
    uint8_t b[FW_TX_SIZE];
    size_t n = fw_tx_pop(fw, b, sizeof b), i, got = 0;
    proto_parser p;
    proto_parser_init(&p, fw->cfg.mode);
    for (i = 0; i < n; i++) {
        proto_frame f;
        int r = proto_feed(&p, b[i], &f);
        while (r) {
            if (got < max) {
                out[got] = f;
            }
            got++;
            r = proto_pending(&p, &f);
        }
    }
    return got;
}

static void init(fw_t *fw, proto_mode mode)
{
    fw_config cfg;
    fw_config_default(&cfg, mode);
    fw_init(fw, &cfg, 0);
}

static void init_no_watchdog(fw_t *fw)
{
    fw_config cfg;
    fw_config_default(&cfg, PROTO_MODE_SAFE);
    cfg.watchdog_ms = 0; /* these tests do not exercise the link */
    fw_init(fw, &cfg, 0);
}

void test_motion_waits_for_commit(void)
{
    fw_t fw;
    proto_frame r[4];
    uint8_t m[PROTO_MAX_FRAME], c[PROTO_MAX_FRAME];
    init(&fw, PROTO_MODE_SAFE);
    send_frame(&fw, PT_FORWARD, 7, 100, m);
    CHECK_EQ(replies(&fw, r, 4), 1);
    CHECK_EQ(r[0].type, PT_FORWARD); /* echo */
    CHECK_EQ(r[0].seq, 7);
    CHECK_EQ(r[0].arg, 100);
    CHECK_EQ(fw.state, FW_IDLE);
    CHECK(fw_duty(&fw, 0) == 0 && fw_duty(&fw, 1) == 0);
    fw_tick(&fw, 42);
    CHECK(fw_duty(&fw, 0) == 0);
    /* a commit naming the wrong crc is refused and clears the pending motion */
    send_frame(&fw, PT_COMMIT, 7, (uint16_t)(PT_FORWARD | ((m[5] ^ 1u) << 8)), c);
    CHECK_EQ(replies(&fw, r, 4), 1);
    CHECK_EQ(r[0].type, PT_NAK);
    CHECK_EQ(r[0].arg, NAK_MISMATCH);
    CHECK_EQ(fw.state, FW_IDLE);
    /* so a good commit afterwards has nothing to start */
    send_frame(&fw, PT_COMMIT, 7, (uint16_t)(PT_FORWARD | (m[5] << 8)), c);
    CHECK_EQ(replies(&fw, r, 4), 1);
    CHECK_EQ(r[0].arg, NAK_NO_PENDING);
    CHECK_EQ(fw.state, FW_IDLE);
    /* motion again, right commit: wheels start */
    send_frame(&fw, PT_FORWARD, 8, 100, m);
    (void)replies(&fw, r, 4);
    send_frame(&fw, PT_COMMIT, 8, (uint16_t)(PT_FORWARD | (m[5] << 8)), c);
    CHECK_EQ(replies(&fw, r, 4), 1);
    CHECK_EQ(r[0].type, PT_COMMIT);
    CHECK_EQ(fw.state, FW_MOVING);
    CHECK_EQ(fw.cmd_seq, 8);
    CHECK(fw_duty(&fw, 0) > 0 && fw_duty(&fw, 1) > 0);
}

void test_resent_commit_does_not_restart(void)
{
    fw_t fw;
    wheel_sim s;
    proto_frame r[4];
    uint8_t m[PROTO_MAX_FRAME], c[PROTO_MAX_FRAME];
    init_no_watchdog(&fw);
    wheel_sim_init(&s, 0.5, 0.5);
    send_frame(&fw, PT_FORWARD, 3, 20, m);
    send_frame(&fw, PT_COMMIT, 3, (uint16_t)(PT_FORWARD | (m[5] << 8)), c);
    (void)replies(&fw, r, 4);
    wheel_sim_run(&s, &fw, 3.0);
    CHECK_EQ(fw.state, FW_DONE);
    /* the ack was lost, the host resends the same commit: ack again, no new motion */
    fw.now_ms = 3000;
    send_frame(&fw, PT_COMMIT, 3, (uint16_t)(PT_FORWARD | (m[5] << 8)), c);
    CHECK_EQ(replies(&fw, r, 4), 1);
    CHECK_EQ(r[0].type, PT_COMMIT);
    CHECK_EQ(fw.state, FW_DONE);
    CHECK(fw_duty(&fw, 0) == 0 && fw_duty(&fw, 1) == 0);
}

void test_pending_expires(void)
{
    fw_t fw;
    proto_frame r[4];
    uint8_t m[PROTO_MAX_FRAME], c[PROTO_MAX_FRAME];
    uint32_t t;
    init(&fw, PROTO_MODE_SAFE);
    send_frame(&fw, PT_LEFT, 1, 90, m);
    (void)replies(&fw, r, 4);
    for (t = 42; t < 1200; t += 42) {
        send_frame(&fw, PT_HEARTBEAT, 2, 0, c); /* keep the link alive */
        fw_tick(&fw, t);
    }
    (void)replies(&fw, r, 4);
    send_frame(&fw, PT_COMMIT, 1, (uint16_t)(PT_LEFT | (m[5] << 8)), c);
    CHECK_EQ(replies(&fw, r, 4), 1);
    CHECK_EQ(r[0].type, PT_NAK);
    CHECK_EQ(fw.state, FW_IDLE);
}

void test_pause_resume_finishes_distance(void)
{
    fw_t fw;
    wheel_sim s;
    proto_frame r[4], st;
    uint8_t m[PROTO_MAX_FRAME], c[PROTO_MAX_FRAME];
    int32_t target;
    double at_pause;
    init_no_watchdog(&fw);
    wheel_sim_init(&s, 0.1, 0.4);
    send_frame(&fw, PT_FORWARD, 1, 100, m);
    send_frame(&fw, PT_COMMIT, 1, (uint16_t)(PT_FORWARD | (m[5] << 8)), c);
    (void)replies(&fw, r, 4);
    wheel_sim_run(&s, &fw, 1.0);
    fw.now_ms = 1000;
    send_frame(&fw, PT_PAUSE, 2, 0, c);
    CHECK_EQ(replies(&fw, r, 4), 1);
    CHECK_EQ(r[0].type, PT_PAUSE);
    CHECK_EQ(fw.state, FW_PAUSED);
    CHECK(fw_duty(&fw, 0) == 0 && fw_duty(&fw, 1) == 0); /* at once, not on the next tick */
    wheel_sim_run(&s, &fw, 2.0);
    at_pause = (s.pos_m[0] + s.pos_m[1]) / 2;
    CHECK(at_pause > 0.1 && at_pause < 0.9);
    wheel_sim_run(&s, &fw, 0.5);
    CHECK((s.pos_m[0] + s.pos_m[1]) / 2 - at_pause < 1e-9);
    /* resume without a commit does nothing */
    send_frame(&fw, PT_RESUME, 3, 0, m);
    (void)replies(&fw, r, 4);
    wheel_sim_run(&s, &fw, 0.5);
    CHECK_EQ(fw.state, FW_PAUSED);
    send_frame(&fw, PT_COMMIT, 3, (uint16_t)(PT_RESUME | (m[5] << 8)), c);
    CHECK_EQ(replies(&fw, r, 4), 1);
    CHECK_EQ(r[0].type, PT_COMMIT);
    CHECK_EQ(fw.state, FW_MOVING);
    wheel_sim_run(&s, &fw, 4.0);
    CHECK_EQ(fw.state, FW_DONE);
    target = motion_target_counts(&fw.cfg.motion, PT_FORWARD, 100);
    CHECK((fw.enc.count[0] + fw.enc.count[1]) / 2 >= target);
    CHECK((fw.enc.count[0] + fw.enc.count[1]) / 2 <= target + 1);
    fw_status(&fw, 0, &st);
    CHECK(st.travelled >= 100 && st.travelled <= 102);
    /* resume when nothing is paused: refused */
    send_frame(&fw, PT_RESUME, 4, 0, m);
    CHECK_EQ(replies(&fw, r, 4), 1);
    CHECK_EQ(r[0].type, PT_NAK);
    CHECK_EQ(r[0].arg, NAK_NOT_PAUSED);
}

void test_stop_and_status(void)
{
    fw_t fw;
    wheel_sim s;
    proto_frame r[4];
    uint8_t m[PROTO_MAX_FRAME], c[PROTO_MAX_FRAME];
    init_no_watchdog(&fw);
    wheel_sim_init(&s, 0.5, 0.5);
    send_frame(&fw, PT_RIGHT, 9, 180, m);
    send_frame(&fw, PT_COMMIT, 9, (uint16_t)(PT_RIGHT | (m[5] << 8)), c);
    (void)replies(&fw, r, 4);
    wheel_sim_run(&s, &fw, 0.6);
    send_frame(&fw, PT_STATUS_REQ, 77, 0, c);
    CHECK_EQ(replies(&fw, r, 4), 1);
    CHECK_EQ(r[0].type, PT_STATUS);
    CHECK_EQ(r[0].req, 77);
    CHECK_EQ(r[0].cmd, 9);
    CHECK_EQ(r[0].state, FW_MOVING);
    CHECK(r[0].travelled > 0 && r[0].travelled < 180);
    CHECK((int16_t)r[0].right < 0 && (int16_t)r[0].left > 0);
    send_frame(&fw, PT_STOP, 78, 0, c);
    CHECK_EQ(replies(&fw, r, 4), 1);
    CHECK_EQ(r[0].type, PT_STOP);
    CHECK_EQ(fw.state, FW_STOPPED);
    CHECK_EQ(fw.reason, FR_STOP);
    CHECK(fw_duty(&fw, 0) == 0 && fw_duty(&fw, 1) == 0);
}

void test_watchdog_fires(void)
{
    fw_t fw;
    wheel_sim s;
    proto_frame r[4], st;
    uint8_t m[PROTO_MAX_FRAME], c[PROTO_MAX_FRAME];
    init(&fw, PROTO_MODE_SAFE);
    CHECK_EQ(fw.cfg.watchdog_ms, 500);
    wheel_sim_init(&s, 0.5, 0.5);
    send_frame(&fw, PT_FORWARD, 1, 500, m);
    send_frame(&fw, PT_COMMIT, 1, (uint16_t)(PT_FORWARD | (m[5] << 8)), c);
    (void)replies(&fw, r, 4);
    /* heartbeats keep it going */
    while (s.t_s < 1.5) {
        wheel_sim_run(&s, &fw, 0.1);
        send_frame(&fw, PT_HEARTBEAT, 2, 0, c);
    }
    CHECK_EQ(fw.state, FW_MOVING);
    /* silence: stopped within timeout + one tick */
    wheel_sim_run(&s, &fw, 0.5);
    CHECK_EQ(fw.state, FW_MOVING);
    wheel_sim_run(&s, &fw, 0.042 + 0.001);
    CHECK_EQ(fw.state, FW_FAULT);
    CHECK_EQ(fw.reason, FR_WATCHDOG);
    CHECK(fw_duty(&fw, 0) == 0 && fw_duty(&fw, 1) == 0);
    fw_status(&fw, 0, &st);
    CHECK_EQ(st.state, FW_FAULT);
    CHECK_EQ(st.reason, FR_WATCHDOG);
    /* corrupted bytes do not feed it */
    (void)replies(&fw, r, 4);
}

void test_watchdog_ignores_garbage(void)
{
    fw_t fw;
    wheel_sim s;
    proto_frame r[8];
    uint8_t m[PROTO_MAX_FRAME], c[PROTO_MAX_FRAME];
    int k;
    init(&fw, PROTO_MODE_SAFE);
    wheel_sim_init(&s, 0.5, 0.5);
    send_frame(&fw, PT_FORWARD, 1, 500, m);
    send_frame(&fw, PT_COMMIT, 1, (uint16_t)(PT_FORWARD | (m[5] << 8)), c);
    (void)replies(&fw, r, 8);
    for (k = 0; k < 8; k++) {
        uint8_t junk[6] = {0x20, 0x48, 0x02, 0x00, 0x00, 0x00}; /* heartbeat, bad crc */
        wheel_sim_run(&s, &fw, 0.1);
        feed_bytes(&fw, junk, sizeof junk, fw.now_ms);
    }
    CHECK_EQ(fw.state, FW_FAULT);
    CHECK_EQ(fw.reason, FR_WATCHDOG);
}

void test_thesis_mode_starts_at_once(void)
{
    fw_t fw;
    wheel_sim s;
    proto_frame r[4];
    uint8_t m[PROTO_MAX_FRAME];
    init(&fw, PROTO_MODE_THESIS);
    CHECK_EQ(fw.cfg.watchdog_ms, 0);
    wheel_sim_init(&s, 0.5, 0.5);
    send_frame(&fw, PT_FORWARD, 0, 30, m);
    CHECK_EQ(replies(&fw, r, 4), 1);
    CHECK_EQ(r[0].type, PT_FORWARD);
    CHECK_EQ(r[0].arg, 30);
    CHECK_EQ(fw.state, FW_MOVING); /* no commit in the thesis protocol */
    wheel_sim_run(&s, &fw, 0.5);
    send_frame(&fw, PT_PAUSE, 0, 0, m);
    CHECK_EQ(replies(&fw, r, 4), 0); /* function data has no acknowledgement */
    CHECK_EQ(fw.state, FW_PAUSED);
    send_frame(&fw, PT_RESUME, 0, 0, m);
    CHECK_EQ(fw.state, FW_MOVING);
    wheel_sim_run(&s, &fw, 3.0);
    CHECK_EQ(fw.state, FW_DONE);
    send_frame(&fw, PT_STATUS_REQ, 0, 0, m);
    CHECK_EQ(replies(&fw, r, 4), 1);
    CHECK_EQ(r[0].type, PT_STATUS);
    CHECK(r[0].travelled >= 29 && r[0].travelled <= 31); /* 30 cm = 25.46 counts */
}

void test_app_loop_on_host_hal(void)
{
    fw_config cfg;
    proto_frame f;
    uint8_t b[PROTO_MAX_FRAME], out[64];
    size_t n, i;
    proto_parser p;
    int got = 0;
    host_hal_reset();
    fw_config_default(&cfg, PROTO_MODE_SAFE);
    app_init(&cfg);
    memset(&f, 0, sizeof f);
    f.type = PT_FORWARD;
    f.seq = 1;
    f.arg = 50;
    n = proto_encode(PROTO_MODE_SAFE, &f, b);
    for (i = 0; i < n; i++) {
        CHECK(host_hal_push_rx(b[i]));
    }
    app_poll();
    CHECK_EQ(host_hal_motor(0), 0);
    f.type = PT_COMMIT;
    f.arg = (uint16_t)(PT_FORWARD | (b[5] << 8));
    n = proto_encode(PROTO_MODE_SAFE, &f, b);
    for (i = 0; i < n; i++) {
        (void)host_hal_push_rx(b[i]);
    }
    app_poll();
    CHECK(host_hal_motor(0) >= 200 && host_hal_motor(1) >= 200);
    n = host_hal_pop_tx(out, sizeof out);
    CHECK_EQ(n, 12); /* echo + commit ack */
    proto_parser_init(&p, PROTO_MODE_SAFE);
    for (i = 0; i < n; i++) {
        proto_frame r;
        got += proto_feed(&p, out[i], &r);
    }
    CHECK_EQ(got, 2);
    /* edges through the "interrupt" reach the core; watchdog via ticks */
    for (i = 0; i < 10; i++) {
        host_hal_edge(0);
        host_hal_edge(1);
    }
    CHECK_EQ(app_fw()->enc.count[0], 10);
    for (i = 1; i <= 14; i++) {
        host_hal_set_time((uint32_t)(i * 1000u / 24u));
        host_hal_tick();
        app_poll();
    }
    CHECK_EQ(app_fw()->state, FW_FAULT);
    CHECK_EQ(host_hal_motor(0), 0);
}
