#include "sim.h"

#include <math.h>

#define COUNT_M 0.0117808 /* 0.471230 m / 40 */
#define DT 0.0005

void wheel_sim_init(wheel_sim *s, double phase0, double phase1)
{
    int i;
    double ph[2];
    ph[0] = phase0;
    ph[1] = phase1;
    for (i = 0; i < 2; i++) {
        s->pos_m[i] = 0.0;
        s->vel[i] = 0.0;
        s->next_edge[i] = (1.0 - ph[i]) * COUNT_M;
        s->prev_edge[i] = -ph[i] * COUNT_M;
        s->gain[i] = 1.0;
    }
    s->tau_s = 0.08;
    s->vmax = 0.5;
    s->t_s = 0.0;
    s->ticks = 0;
}

void wheel_sim_run(wheel_sim *s, fw_t *fw, double duration_s)
{
    double end = s->t_s + duration_s;
    while (s->t_s < end) {
        uint8_t i;
        for (i = 0; i < 2; i++) {
            double duty = fw_duty(fw, i) / 1000.0;
            double target = s->vmax * duty * s->gain[i];
            double tau = duty == 0.0 ? 0.03 : s->tau_s; /* the driver brakes at zero duty */
            s->vel[i] += (target - s->vel[i]) * (DT / tau);
            s->pos_m[i] += s->vel[i] * DT;
            while (s->pos_m[i] >= s->next_edge[i]) {
                s->prev_edge[i] = s->next_edge[i];
                s->next_edge[i] += COUNT_M;
                fw_encoder_edge(fw, i);
            }
            while (s->pos_m[i] < s->prev_edge[i]) {
                s->next_edge[i] = s->prev_edge[i];
                s->prev_edge[i] -= COUNT_M;
                fw_encoder_edge(fw, i);
            }
        }
        s->t_s += DT;
        if (s->t_s * 24.0 >= (double)(s->ticks + 1)) {
            s->ticks++;
            fw_tick(fw, (uint32_t)(s->t_s * 1000.0));
        }
    }
}

void feed_bytes(fw_t *fw, const uint8_t *b, size_t n, uint32_t now_ms)
{
    size_t i;
    for (i = 0; i < n; i++) {
        fw_rx_byte(fw, b[i], now_ms);
    }
}
