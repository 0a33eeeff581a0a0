/*
 * Wheel edge counting. The IR reflectance encoders give one edge per stripe and no
 * direction, so each edge is signed by the direction the wheel is being driven
 * (the last non-zero duty).
 */
#ifndef KINBOT_ENCODER_H
#define KINBOT_ENCODER_H

#include <stdint.h>

enum { WHEEL_LEFT = 0, WHEEL_RIGHT = 1 };

typedef struct {
    int32_t count[2]; /* cumulative signed counts since boot */
    int8_t dir[2];    /* +1 forward, -1 backward */
    uint32_t edges;   /* all edges seen, for stall detection */
} encoder_state;

void encoder_init(encoder_state *e);
void encoder_set_drive(encoder_state *e, uint8_t side, int16_t duty_permille);
void encoder_edge(encoder_state *e, uint8_t side);

#endif
