#include "encoder.h"

void encoder_init(encoder_state *e)
{
    e->count[0] = e->count[1] = 0;
    e->dir[0] = e->dir[1] = 1;
    e->edges = 0;
}

void encoder_set_drive(encoder_state *e, uint8_t side, int16_t duty_permille)
{
    /* zero duty keeps the old sign: a coasting wheel still turns the same way */
    if (duty_permille > 0) {
        e->dir[side & 1u] = 1;
    } else if (duty_permille < 0) {
        e->dir[side & 1u] = -1;
    }
}

void encoder_edge(encoder_state *e, uint8_t side)
{
    e->count[side & 1u] += e->dir[side & 1u];
    e->edges++;
}
