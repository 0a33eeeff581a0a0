/*
 * Wheel controller of the thesis (4.7.6), run at the 24 Hz tick.
 *
 *   distance error  = target - travelled      (travelled = mean of both wheels, counts)
 *   alignment error = |left| - |right|         (counts since the motion started)
 *   u     = clamp(kp_dist * distance)
 *   left  = clamp(u - kp_align * alignment)
 *   right = clamp(u + kp_align * alignment)
 * clamp() limits to [duty_min, duty_max] (20 %..70 %). The thesis clamps only the sums;
 * clamping u as well keeps the alignment term working while the distance term
 * saturates. Outputs are signed by the motion (turns run the wheels
 * in opposite directions). The motion ends as soon as travelled >= target, checked
 * on every encoder edge as well as on every tick.
 */
#ifndef KINBOT_MOTION_H
#define KINBOT_MOTION_H

#include <stdint.h>

#include "encoder.h"

typedef struct {
    uint16_t counts_per_rev;     /* 40 */
    uint32_t wheel_circ_um;      /* 471230 */
    uint32_t track_um;           /* 360000 */
    int16_t kp_dist;             /* permille of full duty per count of distance error */
    int16_t kp_align;            /* permille of full duty per count of alignment error */
    int16_t duty_min;            /* permille, 200 */
    int16_t duty_max;            /* permille, 700 */
} motion_params;

typedef struct {
    uint8_t type;           /* PT_FORWARD / PT_LEFT / PT_RIGHT, 0 = none */
    uint16_t magnitude;     /* cm or degrees, as commanded */
    int32_t target;         /* counts (mean of both wheels) */
    int32_t start[2];       /* encoder counts when the motion began */
    int8_t sign[2];         /* drive direction of each wheel */
    int16_t duty[2];        /* current output, signed permille */
    uint8_t running;        /* 1 while wheels are driven towards the target */
} motion_state;

void motion_params_default(motion_params *p);
int32_t motion_target_counts(const motion_params *p, uint8_t type, uint16_t magnitude);
void motion_begin(motion_state *m, const motion_params *p, const encoder_state *e,
                  uint8_t type, uint16_t magnitude);
/* Wheel travel of the current motion, counts, along its own direction. */
int32_t motion_wheel(const motion_state *m, const encoder_state *e, uint8_t side);
int32_t motion_travelled(const motion_state *m, const encoder_state *e);
/* Travelled in the command's unit (cm or degrees), rounded, >= 0. */
uint16_t motion_travelled_units(const motion_state *m, const motion_params *p,
                                const encoder_state *e);
int motion_reached(const motion_state *m, const encoder_state *e);
/* Compute duties for one tick; returns 1 when the target has just been reached. */
int motion_update(motion_state *m, const motion_params *p, const encoder_state *e);
void motion_halt(motion_state *m);

#endif
