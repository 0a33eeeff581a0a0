/*
 * Hardware abstraction: one implementation per target (hal/dspic33, hal/host).
 *
 * The core (core/) never calls these; the main loop in core/app.c does. Interrupt
 * handlers only move bytes into the receive ring, set the tick flag and report
 * encoder edges through app_on_edge().
 */
#ifndef KINBOT_HAL_H
#define KINBOT_HAL_H

#include <stdint.h>

void hal_init(void);
/* 1 and *out set if a received byte was waiting. */
int hal_uart_read(uint8_t *out);
/* Free room in the transmit ring, bytes. */
uint16_t hal_uart_tx_space(void);
void hal_uart_write(uint8_t byte);
/* Signed duty, permille of full scale: sign = direction pin, magnitude = PWM. */
void hal_motor(uint8_t side, int16_t duty_permille);
/* 1 once per 24 Hz timer period (the flag is cleared by the call). */
int hal_tick_due(void);
/* Milliseconds since reset (derived from the tick count on the dsPIC). */
uint32_t hal_now_ms(void);
/* Mask / unmask the encoder interrupts around calls into the core. */
void hal_edges_mask(void);
void hal_edges_unmask(void);

/* Provided by the application (core/app.c), called from the edge interrupts. */
void app_on_edge(uint8_t side);

#endif
