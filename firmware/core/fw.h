/*
 * Firmware core: command handling, run state, link watchdog, status replies.
 *
 * No hardware access: the target's main loop passes in received bytes, the 24 Hz
 * tick and the time; encoder edges arrive from the input-capture interrupt; the loop
 * reads back the motor duties and the bytes to transmit.
 *
 * Safe mode (default): a motion frame (F/L/R/G) is only stored as pending and echoed;
 * wheels start when a COMMIT naming the same sequence number, type and CRC arrives.
 * Thesis mode: the thesis behaviour, a motion frame starts the wheels on receipt.
 */
#ifndef KINBOT_FW_H
#define KINBOT_FW_H

#include <stddef.h>
#include <stdint.h>

#include "encoder.h"
#include "motion.h"
#include "proto.h"
#include "watchdog.h"

typedef enum {
    FW_IDLE = 0, FW_MOVING = 1, FW_PAUSED = 2, FW_DONE = 3, FW_FAULT = 4, FW_STOPPED = 5
} fw_run_state;

typedef enum {
    FR_NONE = 0,
    FR_REACHED = 1,   /* target reached */
    FR_WATCHDOG = 2,  /* no valid frame for watchdog_ms while moving or paused */
    FR_STOP = 3,      /* stop frame */
    FR_STALL = 4,     /* driven but no encoder edge for stall_ms */
    FR_PAUSE = 5,     /* pause frame */
    FR_STARTED = 6,   /* motion committed */
    FR_RESUMED = 7    /* resume committed */
} fw_reason;

#define FW_TICK_HZ 24u
#define FW_TX_SIZE 64u

typedef struct {
    proto_mode mode;
    uint32_t watchdog_ms;    /* 500 in safe mode; 0 disables (thesis default) */
    uint32_t stall_ms;       /* 1000; 0 disables */
    uint32_t pending_ms;     /* an uncommitted motion frame expires after this */
    uint8_t frame_gap_ticks; /* a partial frame is dropped after this many silent ticks */
    motion_params motion;
} fw_config;

typedef struct {
    fw_config cfg;
    proto_parser parser;
    encoder_state enc;
    motion_state motion;
    watchdog_state wd;
    uint8_t state;
    uint8_t reason;
    uint8_t cmd_seq;          /* sequence number of the last committed motion */
    uint8_t has_pending;
    proto_frame pending;
    uint8_t pending_crc;
    uint32_t pending_since_ms;
    uint8_t has_commit;       /* the last commit, so a resent one is acknowledged again */
    uint8_t commit_seq;
    uint16_t commit_arg;
    uint32_t now_ms;
    uint32_t stall_edges;
    uint32_t stall_since_ms;
    uint8_t tx[FW_TX_SIZE];
    uint8_t tx_head;
    uint8_t tx_len;
    uint16_t tx_dropped;
    uint32_t frames_ok;
} fw_t;

void fw_config_default(fw_config *cfg, proto_mode mode);
void fw_init(fw_t *fw, const fw_config *cfg, uint32_t now_ms);
void fw_rx_byte(fw_t *fw, uint8_t byte, uint32_t now_ms);
void fw_tick(fw_t *fw, uint32_t now_ms);
/* From the input-capture interrupt: one edge of one wheel. Stops at the target. */
void fw_encoder_edge(fw_t *fw, uint8_t side);
int16_t fw_duty(const fw_t *fw, uint8_t side);
size_t fw_tx_pop(fw_t *fw, uint8_t *out, size_t max);
/* The status frame the firmware would send now (also used by tests and the sim). */
void fw_status(const fw_t *fw, uint8_t req_seq, proto_frame *out);
/* sizeof(fw_t), for bindings that allocate it themselves */
size_t fw_size(void);

#endif
