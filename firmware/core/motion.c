#include "motion.h"

#include "proto.h"

/* pi as 355/113 keeps the count conversion in integers (error 8e-8) */
#define PI_NUM 355
#define PI_DEN 113

void motion_params_default(motion_params *p)
{
    p->counts_per_rev = 40;
    p->wheel_circ_um = 471230;
    p->track_um = 360000;
    p->kp_dist = 40;
    p->kp_align = 60;
    p->duty_min = 200;
    p->duty_max = 700;
}

static int32_t div_round(int64_t num, int64_t den) { return (int32_t)((num + den / 2) / den); }

int32_t motion_target_counts(const motion_params *p, uint8_t type, uint16_t magnitude)
{
    if (type == PT_FORWARD) {
        /* cm -> um -> counts */
        return div_round((int64_t)magnitude * 10000 * p->counts_per_rev, p->wheel_circ_um);
    }
    /* a turn in place moves each wheel along an arc of radius track/2 */
    return div_round((int64_t)magnitude * p->track_um * PI_NUM * p->counts_per_rev,
                     (int64_t)360 * PI_DEN * p->wheel_circ_um);
}

void motion_begin(motion_state *m, const motion_params *p, const encoder_state *e,
                  uint8_t type, uint16_t magnitude)
{
    m->type = type;
    m->magnitude = magnitude;
    m->target = motion_target_counts(p, type, magnitude);
    m->start[0] = e->count[0];
    m->start[1] = e->count[1];
    m->sign[WHEEL_LEFT] = (int8_t)(type == PT_LEFT ? -1 : 1);
    m->sign[WHEEL_RIGHT] = (int8_t)(type == PT_RIGHT ? -1 : 1);
    m->duty[0] = m->duty[1] = 0;
    m->running = 1;
}

int32_t motion_wheel(const motion_state *m, const encoder_state *e, uint8_t side)
{
    return (e->count[side] - m->start[side]) * m->sign[side];
}

int32_t motion_travelled(const motion_state *m, const encoder_state *e)
{
    /* floor of the mean: the target counts only when the sum gets there */
    int32_t sum = motion_wheel(m, e, WHEEL_LEFT) + motion_wheel(m, e, WHEEL_RIGHT);
    return sum >= 0 ? sum / 2 : -((1 - sum) / 2);
}

int motion_reached(const motion_state *m, const encoder_state *e)
{
    return motion_wheel(m, e, WHEEL_LEFT) + motion_wheel(m, e, WHEEL_RIGHT) >= 2 * m->target;
}

uint16_t motion_travelled_units(const motion_state *m, const motion_params *p,
                                const encoder_state *e)
{
    int32_t sum = motion_wheel(m, e, WHEEL_LEFT) + motion_wheel(m, e, WHEEL_RIGHT);
    int32_t v;
    if (m->type == 0 || sum <= 0) {
        return 0;
    }
    if (m->type == PT_FORWARD) {
        v = div_round((int64_t)sum * p->wheel_circ_um, (int64_t)2 * 10000 * p->counts_per_rev);
    } else {
        v = div_round((int64_t)sum * 360 * PI_DEN * p->wheel_circ_um,
                      (int64_t)2 * p->track_um * PI_NUM * p->counts_per_rev);
    }
    return (uint16_t)(v > 65535 ? 65535 : v);
}

static int16_t clamp(int32_t v, int16_t lo, int16_t hi)
{
    if (v < lo) {
        return lo;
    }
    if (v > hi) {
        return hi;
    }
    return (int16_t)v;
}

int motion_update(motion_state *m, const motion_params *p, const encoder_state *e)
{
    int32_t dist, align, u, l, r;
    if (!m->running) {
        m->duty[0] = m->duty[1] = 0;
        return 0;
    }
    if (motion_reached(m, e)) {
        motion_halt(m);
        return 1;
    }
    dist = m->target - motion_travelled(m, e);
    align = motion_wheel(m, e, WHEEL_LEFT) - motion_wheel(m, e, WHEEL_RIGHT);
    /* clamp the distance term first: otherwise, while both sides saturate at duty_max,
     * the alignment term has no effect at all */
    u = clamp((int32_t)p->kp_dist * dist, p->duty_min, p->duty_max);
    l = u - (int32_t)p->kp_align * align;
    r = u + (int32_t)p->kp_align * align;
    m->duty[WHEEL_LEFT] = (int16_t)(clamp(l, p->duty_min, p->duty_max) * m->sign[WHEEL_LEFT]);
    m->duty[WHEEL_RIGHT] = (int16_t)(clamp(r, p->duty_min, p->duty_max) * m->sign[WHEEL_RIGHT]);
    return 0;
}

void motion_halt(motion_state *m)
{
    m->running = 0;
    m->duty[0] = m->duty[1] = 0;
}
