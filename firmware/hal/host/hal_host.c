#include "hal_host.h"

#include <string.h>

#include "../hal.h"

#define RING 256u

static struct {
    uint8_t rx[RING];
    uint16_t rx_head, rx_len;
    uint8_t tx[RING];
    uint16_t tx_head, tx_len;
    int16_t motor[2];
    int tick;
    uint32_t now_ms;
    int masked;
} h;

void host_hal_reset(void) { memset(&h, 0, sizeof h); }

void hal_init(void)
{
    h.rx_len = h.tx_len = 0;
    h.motor[0] = h.motor[1] = 0;
    h.tick = 0;
}

int hal_uart_read(uint8_t *out)
{
    if (h.rx_len == 0) {
        return 0;
    }
    *out = h.rx[h.rx_head];
    h.rx_head = (uint16_t)((h.rx_head + 1u) % RING);
    h.rx_len--;
    return 1;
}

uint16_t hal_uart_tx_space(void) { return (uint16_t)(RING - h.tx_len); }

void hal_uart_write(uint8_t byte)
{
    if (h.tx_len < RING) {
        h.tx[(h.tx_head + h.tx_len) % RING] = byte;
        h.tx_len++;
    }
}

void hal_motor(uint8_t side, int16_t duty_permille) { h.motor[side & 1u] = duty_permille; }

int hal_tick_due(void)
{
    int t = h.tick;
    h.tick = 0;
    return t;
}

uint32_t hal_now_ms(void) { return h.now_ms; }
void hal_edges_mask(void) { h.masked = 1; }
void hal_edges_unmask(void) { h.masked = 0; }

void host_hal_set_time(uint32_t now_ms) { h.now_ms = now_ms; }
void host_hal_tick(void) { h.tick = 1; }

int host_hal_push_rx(uint8_t byte)
{
    if (h.rx_len >= RING) {
        return 0;
    }
    h.rx[(h.rx_head + h.rx_len) % RING] = byte;
    h.rx_len++;
    return 1;
}

size_t host_hal_pop_tx(uint8_t *out, size_t max)
{
    size_t n = 0;
    while (n < max && h.tx_len > 0) {
        out[n++] = h.tx[h.tx_head];
        h.tx_head = (uint16_t)((h.tx_head + 1u) % RING);
        h.tx_len--;
    }
    return n;
}

int16_t host_hal_motor(uint8_t side) { return h.motor[side & 1u]; }

void host_hal_edge(uint8_t side)
{
    if (!h.masked) {
        app_on_edge(side);
    }
}
