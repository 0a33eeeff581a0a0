/* The firmware main loop, shared by every target: HAL <-> core. */
#ifndef KINBOT_APP_H
#define KINBOT_APP_H

#include "fw.h"

void app_init(const fw_config *cfg);
/* One pass of the main loop: received bytes, the tick, motor outputs, transmit. */
void app_poll(void);
fw_t *app_fw(void);

#endif
