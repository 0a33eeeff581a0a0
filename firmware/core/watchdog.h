/* Link watchdog: expires when no valid frame has been fed for timeout_ms. */
#ifndef KINBOT_WATCHDOG_H
#define KINBOT_WATCHDOG_H

#include <stdint.h>

typedef struct {
    uint32_t timeout_ms; /* 0 disables */
    uint32_t last_feed_ms;
} watchdog_state;

void watchdog_init(watchdog_state *w, uint32_t timeout_ms, uint32_t now_ms);
void watchdog_feed(watchdog_state *w, uint32_t now_ms);
int watchdog_expired(const watchdog_state *w, uint32_t now_ms);

#endif
