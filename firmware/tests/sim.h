/* A small wheel model for controller tests: first-order wheel speed, edges every
 * 1/40 turn. Deliberately simpler than the Python plant. */
#ifndef KINBOT_TEST_SIM_H
#define KINBOT_TEST_SIM_H

#include "../core/fw.h"

typedef struct {
    double pos_m[2];      /* true wheel travel */
    double vel[2];        /* m/s */
    double next_edge[2];  /* position of the next edge forward */
    double prev_edge[2];  /* position of the next edge backward */
    double tau_s;
    double vmax;
    double gain[2];       /* per-wheel motor strength, 1.0 nominal */
    double t_s;
    uint32_t ticks;
} wheel_sim;

void wheel_sim_init(wheel_sim *s, double phase0, double phase1);
/* Advance by dt; calls fw_encoder_edge and fw_tick at 24 Hz. */
void wheel_sim_run(wheel_sim *s, fw_t *fw, double duration_s);
void feed_bytes(fw_t *fw, const uint8_t *b, size_t n, uint32_t now_ms);

#endif
