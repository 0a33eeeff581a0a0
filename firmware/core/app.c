#include "app.h"

#include "../hal/hal.h"

static fw_t g_fw;

fw_t *app_fw(void) { return &g_fw; }

static void apply_motors(void)
{
    hal_motor(WHEEL_LEFT, fw_duty(&g_fw, WHEEL_LEFT));
    hal_motor(WHEEL_RIGHT, fw_duty(&g_fw, WHEEL_RIGHT));
}

void app_init(const fw_config *cfg)
{
    hal_init();
    fw_init(&g_fw, cfg, hal_now_ms());
    apply_motors();
}

void app_on_edge(uint8_t side)
{
    /* interrupt context; the main loop masks this around its own calls into g_fw */
    fw_encoder_edge(&g_fw, side);
    apply_motors();
}

void app_poll(void)
{
    uint8_t b;
    while (hal_uart_read(&b)) {
        hal_edges_mask();
        fw_rx_byte(&g_fw, b, hal_now_ms());
        apply_motors();
        hal_edges_unmask();
    }
    if (hal_tick_due()) {
        hal_edges_mask();
        fw_tick(&g_fw, hal_now_ms());
        apply_motors();
        hal_edges_unmask();
    }
    while (hal_uart_tx_space() > 0) {
        hal_edges_mask();
        {
            size_t n = fw_tx_pop(&g_fw, &b, 1);
            hal_edges_unmask();
            if (n == 0) {
                break;
            }
        }
        hal_uart_write(b);
    }
}
