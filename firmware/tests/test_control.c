#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "../core/fw.h"
#include "check.h"
#include "sim.h"

static void start(fw_t *fw, uint8_t type, uint16_t mag)
{
    /* safe mode: motion frame, then the commit that names it */
    proto_frame f, c;
    uint8_t b[PROTO_MAX_FRAME], out[64];
    memset(&f, 0, sizeof f);
    f.type = type;
    f.seq = (uint8_t)(fw->cmd_seq + 1u);
    f.arg = mag;
    (void)proto_encode(PROTO_MODE_SAFE, &f, b);
    feed_bytes(fw, b, PROTO_SAFE_LEN, fw->now_ms);
    memset(&c, 0, sizeof c);
    c.type = PT_COMMIT;
    c.seq = f.seq;
    c.arg = (uint16_t)(type | (b[5] << 8));
    (void)proto_encode(PROTO_MODE_SAFE, &c, b);
    feed_bytes(fw, b, PROTO_SAFE_LEN, fw->now_ms);
    (void)fw_tx_pop(fw, out, sizeof out);
}

static void safe_fw(fw_t *fw)
{
    fw_config cfg;
    fw_config_default(&cfg, PROTO_MODE_SAFE);
    cfg.watchdog_ms = 0; /* these tests do not exercise the link */
    fw_init(fw, &cfg, 0);
}

void test_forward_reaches_target_within_one_count(void)
{
    static const uint16_t dists[] = {5, 30, 100, 250};
    static const double phases[] = {0.0, 0.3, 0.7, 0.99};
    size_t i, j;
    for (i = 0; i < 4; i++) {
        for (j = 0; j < 4; j++) {
            fw_t fw;
            wheel_sim s;
            int32_t target, l, r;
            safe_fw(&fw);
            wheel_sim_init(&s, phases[j], phases[(j + 1) % 4]);
            start(&fw, PT_FORWARD, dists[i]);
            CHECK_EQ(fw.state, FW_MOVING);
            wheel_sim_run(&s, &fw, 2.0 + dists[i] / 100.0 * 4.0);
            target = motion_target_counts(&fw.cfg.motion, PT_FORWARD, dists[i]);
            l = fw.enc.count[0];
            r = fw.enc.count[1];
            CHECK_EQ(fw.state, FW_DONE);
            CHECK_EQ(fw.reason, FR_REACHED);
            CHECK((l + r) / 2 >= target && (l + r) / 2 <= target + 1);
            CHECK(fw_duty(&fw, 0) == 0 && fw_duty(&fw, 1) == 0);
            CHECK(fabs(s.vel[0]) < 1e-3 && fabs(s.vel[1]) < 1e-3);
        }
    }
}

void test_turns_run_wheels_opposite(void)
{
    fw_t fw;
    wheel_sim s;
    int32_t target;
    safe_fw(&fw);
    wheel_sim_init(&s, 0.5, 0.5);
    start(&fw, PT_LEFT, 90);
    CHECK(fw_duty(&fw, 0) < 0 && fw_duty(&fw, 1) > 0);
    wheel_sim_run(&s, &fw, 3.0);
    target = motion_target_counts(&fw.cfg.motion, PT_LEFT, 90);
    CHECK_EQ(target, 24); /* 90 deg * 0.18 m / 1.178 cm */
    CHECK_EQ(fw.state, FW_DONE);
    CHECK(fw.enc.count[0] <= -target + 1 && fw.enc.count[0] >= -target - 1);
    CHECK(fw.enc.count[1] >= target - 1 && fw.enc.count[1] <= target + 1);
    CHECK(s.pos_m[0] < 0 && s.pos_m[1] > 0);
    start(&fw, PT_RIGHT, 90);
    CHECK(fw_duty(&fw, 0) > 0 && fw_duty(&fw, 1) < 0);
    wheel_sim_run(&s, &fw, 3.0);
    CHECK_EQ(fw.state, FW_DONE);
    CHECK(fw.enc.count[0] >= -1 && fw.enc.count[0] <= 1);
    CHECK(fw.enc.count[1] >= -1 && fw.enc.count[1] <= 1);
}

void test_duty_respects_clamps(void)
{
    fw_t fw;
    wheel_sim s;
    int k;
    safe_fw(&fw);
    wheel_sim_init(&s, 0.2, 0.6);
    s.gain[1] = 0.7; /* a weak right motor drives the alignment term hard */
    start(&fw, PT_FORWARD, 200);
    for (k = 0; k < 24 * 10 && fw.state == FW_MOVING; k++) {
        int side;
        for (side = 0; side < 2; side++) {
            int16_t d = fw_duty(&fw, (uint8_t)side);
            CHECK(d == 0 || (d >= 200 && d <= 700));
        }
        wheel_sim_run(&s, &fw, 1.0 / 24.0);
    }
    CHECK_EQ(fw.state, FW_DONE);
}

void test_alignment_corrects_weak_motor(void)
{
    fw_t fw;
    wheel_sim s;
    safe_fw(&fw);
    wheel_sim_init(&s, 0.0, 0.0);
    s.gain[1] = 0.8;
    start(&fw, PT_FORWARD, 200);
    wheel_sim_run(&s, &fw, 2.0);
    /* mid-motion: the alignment term has raised the weak right wheel */
    CHECK(fw_duty(&fw, 1) > fw_duty(&fw, 0));
    CHECK(fabs(s.pos_m[0] - s.pos_m[1]) < 3 * 0.0117808);
    wheel_sim_run(&s, &fw, 6.0);
    CHECK_EQ(fw.state, FW_DONE);
    CHECK(labs((long)(fw.enc.count[0] - fw.enc.count[1])) <= 2);
    /* the same motor without alignment correction drifts by many counts */
    safe_fw(&fw);
    fw.cfg.motion.kp_align = 0;
    wheel_sim_init(&s, 0.0, 0.0);
    s.gain[1] = 0.8;
    start(&fw, PT_FORWARD, 200);
    wheel_sim_run(&s, &fw, 2.0);
    CHECK(labs((long)(fw.enc.count[0] - fw.enc.count[1])) > 5);
}

void test_stall_fault(void)
{
    fw_t fw;
    wheel_sim s;
    safe_fw(&fw);
    wheel_sim_init(&s, 0.5, 0.5);
    s.gain[0] = s.gain[1] = 0.0; /* wheels blocked */
    start(&fw, PT_FORWARD, 100);
    wheel_sim_run(&s, &fw, 1.5);
    CHECK_EQ(fw.state, FW_FAULT);
    CHECK_EQ(fw.reason, FR_STALL);
    CHECK(fw_duty(&fw, 0) == 0 && fw_duty(&fw, 1) == 0);
}
