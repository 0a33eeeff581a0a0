/* Flat entry points for bindings (the simulator's ctypes wrapper): no struct layouts
 * cross the boundary, instances are heap-allocated so several robots can coexist. */
#include <stdlib.h>

#include "../../core/fw.h"

fw_t *kfw_create(int mode, uint32_t watchdog_ms, uint32_t stall_ms, uint32_t now_ms);
void kfw_destroy(fw_t *fw);
uint8_t kfw_state(const fw_t *fw);
uint8_t kfw_reason(const fw_t *fw);
int32_t kfw_count(const fw_t *fw, uint8_t side);
uint16_t kfw_travelled(const fw_t *fw);
uint32_t kfw_rejects(const fw_t *fw);
uint32_t kfw_frames(const fw_t *fw);

fw_t *kfw_create(int mode, uint32_t watchdog_ms, uint32_t stall_ms, uint32_t now_ms)
{
    fw_config cfg;
    fw_t *fw = (fw_t *)malloc(sizeof *fw);
    if (!fw) {
        return NULL;
    }
    fw_config_default(&cfg, mode ? PROTO_MODE_THESIS : PROTO_MODE_SAFE);
    cfg.watchdog_ms = watchdog_ms;
    cfg.stall_ms = stall_ms;
    fw_init(fw, &cfg, now_ms);
    return fw;
}

void kfw_destroy(fw_t *fw) { free(fw); }
uint8_t kfw_state(const fw_t *fw) { return fw->state; }
uint8_t kfw_reason(const fw_t *fw) { return fw->reason; }
int32_t kfw_count(const fw_t *fw, uint8_t side) { return fw->enc.count[side & 1u]; }

uint16_t kfw_travelled(const fw_t *fw)
{
    return motion_travelled_units(&fw->motion, &fw->cfg.motion, &fw->enc);
}

uint32_t kfw_rejects(const fw_t *fw) { return fw->parser.rejects; }
uint32_t kfw_frames(const fw_t *fw) { return fw->frames_ok; }
