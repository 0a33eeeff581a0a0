#include "watchdog.h"

void watchdog_init(watchdog_state *w, uint32_t timeout_ms, uint32_t now_ms)
{
    w->timeout_ms = timeout_ms;
    w->last_feed_ms = now_ms;
}

void watchdog_feed(watchdog_state *w, uint32_t now_ms) { w->last_feed_ms = now_ms; }

int watchdog_expired(const watchdog_state *w, uint32_t now_ms)
{
    /* unsigned difference survives the 49-day wrap of now_ms */
    return w->timeout_ms != 0 && (uint32_t)(now_ms - w->last_feed_ms) > w->timeout_ms;
}
