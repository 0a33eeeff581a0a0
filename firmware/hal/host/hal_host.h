/* Host HAL: in-memory UART, motors and clock, for host tests of the main loop. */
#ifndef KINBOT_HAL_HOST_H
#define KINBOT_HAL_HOST_H

#include <stddef.h>
#include <stdint.h>

void host_hal_reset(void);
void host_hal_set_time(uint32_t now_ms);
void host_hal_tick(void);                     /* raise the 24 Hz timer flag */
int host_hal_push_rx(uint8_t byte);           /* 0 when the ring is full */
size_t host_hal_pop_tx(uint8_t *out, size_t max);
int16_t host_hal_motor(uint8_t side);
void host_hal_edge(uint8_t side);             /* what the input-capture ISR does */

#endif
