#include "fw.h"

#include <string.h>

size_t fw_size(void) { return sizeof(fw_t); }

void fw_config_default(fw_config *cfg, proto_mode mode)
{
    memset(cfg, 0, sizeof *cfg);
    cfg->mode = mode;
    cfg->watchdog_ms = mode == PROTO_MODE_SAFE ? 500u : 0u;
    cfg->stall_ms = 1000u;
    cfg->pending_ms = 1000u;
    cfg->frame_gap_ticks = 2u;
    motion_params_default(&cfg->motion);
}

void fw_init(fw_t *fw, const fw_config *cfg, uint32_t now_ms)
{
    memset(fw, 0, sizeof *fw);
    fw->cfg = *cfg;
    proto_parser_init(&fw->parser, cfg->mode);
    encoder_init(&fw->enc);
    watchdog_init(&fw->wd, cfg->watchdog_ms, now_ms);
    fw->state = FW_IDLE;
    fw->reason = FR_NONE;
    fw->now_ms = now_ms;
}

static void tx_put(fw_t *fw, const uint8_t *b, size_t n)
{
    size_t i;
    if (fw->tx_len + n > FW_TX_SIZE) {
        fw->tx_dropped++; /* whole frames only: a half frame would only confuse the host */
        return;
    }
    for (i = 0; i < n; i++) {
        fw->tx[(fw->tx_head + fw->tx_len) % FW_TX_SIZE] = b[i];
        fw->tx_len++;
    }
}

static void send(fw_t *fw, const proto_frame *f)
{
    uint8_t out[PROTO_MAX_FRAME];
    size_t n = proto_encode(fw->cfg.mode, f, out);
    tx_put(fw, out, n);
}

static void send_nak(fw_t *fw, uint8_t seq, uint16_t code)
{
    proto_frame f;
    memset(&f, 0, sizeof f);
    f.type = PT_NAK;
    f.seq = seq;
    f.arg = code;
    send(fw, &f);
}

size_t fw_tx_pop(fw_t *fw, uint8_t *out, size_t max)
{
    size_t n = 0;
    while (n < max && fw->tx_len > 0) {
        out[n++] = fw->tx[fw->tx_head];
        fw->tx_head = (uint8_t)((fw->tx_head + 1u) % FW_TX_SIZE);
        fw->tx_len--;
    }
    return n;
}

int16_t fw_duty(const fw_t *fw, uint8_t side) { return fw->motion.duty[side & 1u]; }

static void sync_drive(fw_t *fw)
{
    encoder_set_drive(&fw->enc, WHEEL_LEFT, fw->motion.duty[WHEEL_LEFT]);
    encoder_set_drive(&fw->enc, WHEEL_RIGHT, fw->motion.duty[WHEEL_RIGHT]);
}

static void set_state(fw_t *fw, uint8_t state, uint8_t reason)
{
    fw->state = state;
    fw->reason = reason;
}

static void halt(fw_t *fw, uint8_t state, uint8_t reason)
{
    motion_halt(&fw->motion);
    set_state(fw, state, reason);
}

static void arm_stall(fw_t *fw)
{
    fw->stall_edges = fw->enc.edges;
    fw->stall_since_ms = fw->now_ms;
}

static void start_motion(fw_t *fw, uint8_t type, uint16_t magnitude)
{
    motion_begin(&fw->motion, &fw->cfg.motion, &fw->enc, type, magnitude);
    set_state(fw, FW_MOVING, FR_STARTED);
    arm_stall(fw);
    if (motion_update(&fw->motion, &fw->cfg.motion, &fw->enc)) {
        set_state(fw, FW_DONE, FR_REACHED); /* zero magnitude */
    }
    sync_drive(fw);
}

static int resume_motion(fw_t *fw)
{
    if (fw->state != FW_PAUSED) {
        return 0;
    }
    fw->motion.running = 1;
    set_state(fw, FW_MOVING, FR_RESUMED);
    arm_stall(fw);
    if (motion_update(&fw->motion, &fw->cfg.motion, &fw->enc)) {
        set_state(fw, FW_DONE, FR_REACHED);
    }
    sync_drive(fw);
    return 1;
}

static void pause_motion(fw_t *fw)
{
    if (fw->state == FW_MOVING) {
        halt(fw, FW_PAUSED, FR_PAUSE);
    }
}

void fw_status(const fw_t *fw, uint8_t req_seq, proto_frame *out)
{
    memset(out, 0, sizeof *out);
    out->type = PT_STATUS;
    out->req = req_seq;
    out->cmd = fw->cmd_seq;
    out->state = fw->state;
    out->reason = fw->reason;
    out->travelled = motion_travelled_units(&fw->motion, &fw->cfg.motion, &fw->enc);
    out->left = (uint16_t)(fw->enc.count[WHEEL_LEFT] & 0xFFFF);
    out->right = (uint16_t)(fw->enc.count[WHEEL_RIGHT] & 0xFFFF);
}

static void handle_thesis(fw_t *fw, const proto_frame *f)
{
    proto_frame st;
    switch (f->type) {
    case PT_FORWARD: case PT_LEFT: case PT_RIGHT:
        send(fw, f); /* the thesis echoes and starts at once, right or wrong */
        start_motion(fw, f->type, f->arg);
        break;
    case PT_PAUSE:
        pause_motion(fw);
        break;
    case PT_RESUME:
        (void)resume_motion(fw);
        break;
    case PT_STATUS_REQ:
        fw_status(fw, 0, &st);
        send(fw, &st);
        break;
    default:
        break;
    }
}

static void handle_commit(fw_t *fw, const proto_frame *f)
{
    uint8_t type = (uint8_t)(f->arg & 0xFFu);
    uint8_t crc = (uint8_t)(f->arg >> 8);
    if (fw->has_commit && f->seq == fw->commit_seq && f->arg == fw->commit_arg) {
        send(fw, f); /* resent commit whose ack was lost: acknowledge, do not restart */
        return;
    }
    if (!fw->has_pending || f->seq != fw->pending.seq) {
        send_nak(fw, f->seq, NAK_NO_PENDING);
        return;
    }
    if (type != fw->pending.type || crc != fw->pending_crc) {
        fw->has_pending = 0;
        send_nak(fw, f->seq, NAK_MISMATCH);
        return;
    }
    fw->has_pending = 0;
    if (fw->pending.type == PT_RESUME) {
        if (!resume_motion(fw)) {
            send_nak(fw, f->seq, NAK_NOT_PAUSED);
            return;
        }
    } else {
        start_motion(fw, fw->pending.type, fw->pending.arg);
    }
    fw->cmd_seq = f->seq;
    fw->has_commit = 1;
    fw->commit_seq = f->seq;
    fw->commit_arg = f->arg;
    send(fw, f);
}

static void handle_safe(fw_t *fw, const proto_frame *f)
{
    proto_frame st;
    uint8_t enc[PROTO_MAX_FRAME];
    switch (f->type) {
    case PT_FORWARD: case PT_LEFT: case PT_RIGHT: case PT_RESUME:
        if (f->type == PT_RESUME && fw->state != FW_PAUSED) {
            send_nak(fw, f->seq, NAK_NOT_PAUSED);
            return;
        }
        fw->pending = *f;
        (void)proto_encode(PROTO_MODE_SAFE, f, enc);
        fw->pending_crc = enc[PROTO_SAFE_LEN - 1];
        fw->pending_since_ms = fw->now_ms;
        fw->has_pending = 1;
        send(fw, f); /* echo; nothing moves until the host commits */
        break;
    case PT_COMMIT:
        handle_commit(fw, f);
        break;
    case PT_PAUSE:
        pause_motion(fw);
        send(fw, f);
        break;
    case PT_STOP:
        fw->has_pending = 0;
        halt(fw, FW_STOPPED, FR_STOP);
        send(fw, f);
        break;
    case PT_STATUS_REQ:
        fw_status(fw, f->seq, &st);
        send(fw, &st);
        break;
    case PT_HEARTBEAT:
        send(fw, f);
        break;
    default:
        break; /* firmware->host types arriving here are ignored */
    }
}

void fw_rx_byte(fw_t *fw, uint8_t byte, uint32_t now_ms)
{
    proto_frame f;
    int got;
    fw->now_ms = now_ms;
    got = proto_feed(&fw->parser, byte, &f);
    while (got) {
        fw->frames_ok++;
        watchdog_feed(&fw->wd, now_ms);
        if (fw->cfg.mode == PROTO_MODE_THESIS) {
            handle_thesis(fw, &f);
        } else {
            handle_safe(fw, &f);
        }
        got = proto_pending(&fw->parser, &f);
    }
}

void fw_tick(fw_t *fw, uint32_t now_ms)
{
    fw->now_ms = now_ms;
    proto_idle_tick(&fw->parser, fw->cfg.frame_gap_ticks);
    if (fw->has_pending && (uint32_t)(now_ms - fw->pending_since_ms) > fw->cfg.pending_ms) {
        fw->has_pending = 0;
    }
    if ((fw->state == FW_MOVING || fw->state == FW_PAUSED) && watchdog_expired(&fw->wd, now_ms)) {
        fw->has_pending = 0;
        halt(fw, FW_FAULT, FR_WATCHDOG);
        return;
    }
    if (fw->state != FW_MOVING) {
        return;
    }
    if (fw->enc.edges != fw->stall_edges) {
        arm_stall(fw);
    } else if (fw->cfg.stall_ms && (uint32_t)(now_ms - fw->stall_since_ms) > fw->cfg.stall_ms) {
        halt(fw, FW_FAULT, FR_STALL);
        return;
    }
    if (motion_update(&fw->motion, &fw->cfg.motion, &fw->enc)) {
        set_state(fw, FW_DONE, FR_REACHED);
    }
    sync_drive(fw);
}

void fw_encoder_edge(fw_t *fw, uint8_t side)
{
    encoder_edge(&fw->enc, side);
    if (fw->state == FW_MOVING && fw->motion.running && motion_reached(&fw->motion, &fw->enc)) {
        halt(fw, FW_DONE, FR_REACHED); /* do not wait for the tick: 42 ms is ~1 count */
    }
}
