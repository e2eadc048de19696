/* libFuzzer target: the generated CAN receiver (busr_rx_*) under ASan + UBSan.
 *
 * Input: byte 0 picks the node's robot id, max_delta (bits 4..6) and the authenticated mode (bit
 * 7, with a fixed key); then records
 *   [dt_lo, dt_hi, sel, len, data[len]]
 * dt: time step in units of 16 us; sel: bits 0..2 choose the CAN id (own thrust, servo, e-stop,
 * broadcast e-stop, another robot's frame, status, two raw ids), bit 6 instead the AUTH_CMD (bit
 * 7: AUTH_SYNC), bit 3 asks for a valid CRC (so the counter, range and pairing logic is reached)
 * and, in authenticated mode, a valid MAC for an AUTH_CMD, a RESET or a SYNC (freshness: the
 * receiver's tick at the frame's time less dt_lo % 4 periods, and above fv_last), bit 4 polls the watchdog, bit 5 makes the status frames.  A node
 * without a session gets a nonce from the record.  Each frame is copied into a buffer of exactly
 * len bytes, so any read past the frame is an ASan finding.  Invariants are checked after every
 * call; a violation aborts.  E-stop rule: an accepted STOP always latches and records its
 * counter; the latch is released only by an accepted RESET whose counter is 1..max_delta after
 * the recorded STOP counter (authenticated: whose freshness counter is new).  Authenticated: a
 * pair is applied only by an accepted AUTH_CMD, and the freshness counter never goes back within
 * a session.
 */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "busr_protocol.h"

static const uint8_t fuzz_key[BUSR_KEY_BYTES] = {0x2Bu, 0x7Eu, 0x15u, 0x16u, 0x28u, 0xAEu, 0xD2u, 0xA6u,
                                                  0xABu, 0xF7u, 0x15u, 0x88u, 0x09u, 0xCFu, 0x4Fu, 0x3Cu};

static uint32_t pick_id(uint8_t sel, uint8_t robot, const uint8_t *rec)
{
    uint8_t other = (uint8_t)(robot % BUSR_MAX_ROBOT + 1u);
    if (sel & 0x40u) {
        return (sel & 0x80u) ? busr_auth_sync_can_id(robot) : busr_auth_cmd_can_id(robot);
    }
    switch (sel & 7u) {
    case 0: return busr_thrust_cmd_can_id(robot);
    case 1: return busr_servo_cmd_can_id(robot);
    case 2: return busr_estop_can_id(robot);
    case 3: return busr_estop_can_id(BUSR_BROADCAST);
    case 4: return (sel & 0x80u) ? busr_thrust_cmd_can_id(other) : busr_servo_cmd_can_id(other);
    case 5: return busr_status_can_id(robot);
    case 6: return (uint32_t)rec[0] | ((uint32_t)rec[1] << 8);
    default: return (uint32_t)rec[0] << 3;
    }
}

static void check(int ok)
{
    if (!ok) {
        abort();
    }
}

static void check_state(const busr_rx_state_t *st)
{
    int32_t thrust[4];
    int32_t servo[4];
    unsigned i;
    check(st->wd_state <= BUSR_WD_EXPIRED);
    check(st->last_counter < BUSR_COUNTER_MODULO && st->pend_counter < BUSR_COUNTER_MODULO);
    check(st->stop_counter < BUSR_COUNTER_MODULO);
    busr_rx_output(st, thrust, servo);
    for (i = 0u; i < 4u; i++) {
        check(thrust[i] >= (int32_t)BUSR_THRUST_CMD_THRUST_1_RAW_MIN
              && thrust[i] <= (int32_t)BUSR_THRUST_CMD_THRUST_1_RAW_MAX);
        check(servo[i] >= BUSR_SERVO_CMD_SERVO_1_RAW_MIN && servo[i] <= BUSR_SERVO_CMD_SERVO_1_RAW_MAX);
        if (st->estop != 0u || st->wd_state != BUSR_WD_ACTIVE) {
            check(thrust[i] == 0 && servo[i] == 0);
        }
    }
}

/* A valid MAC (and CRC) for an authenticated frame, as the host would send it. */
static void sign(const busr_rx_state_t *st, const busr_rx_config_t *cfg, uint32_t now, uint32_t id,
                 uint8_t *frame, uint32_t late)
{
    uint32_t tick = st->tick + (uint32_t)(now - st->tick_us) / BUSR_CONTROL_PERIOD_US;
    uint32_t fv = tick - late; /* sent `late` periods ago (beyond the window: DELAYED) */
    if ((int32_t)(fv - st->fv_last) <= 0) {
        fv = st->fv_last + 1u; /* the host's rule: above the last one */
    }
    if (id == busr_auth_cmd_can_id(cfg->robot)) {
        /* the first thrust and servo candidates of a waiting step (slot 0 if used, else slot 1) */
        const uint8_t *slot = &st->slot_data[(st->slot_valid[0] != 0u ? 0u : 1u) * BUSR_RX_SLOT_BYTES];
        busr_auth_cmd_sign(cfg->key, cfg->robot, st->nonce, fv, slot, &slot[BUSR_RX_CANDIDATES * BUSR_DLC], frame);
    } else if (id == busr_auth_sync_can_id(cfg->robot)) {
        busr_auth_sync_t m = {0u};
        (void)busr_auth_sync_encode(&m, cfg->robot, 0u, frame);
        busr_secoc_mac(cfg->key, id, st->nonce, 0u, NULL, 0u, &frame[2]);
        frame[0] = busr_e2e_crc(id, frame);
    } else if (id == busr_estop_can_id(cfg->robot) && (frame[1] >> 4) == BUSR_ESTOP_RESET) {
        frame[1] = (uint8_t)((frame[1] & 0xF0u) | (fv & 0xFu));
        busr_secoc_mac(cfg->key, id, st->nonce, fv, &frame[1], 1u, &frame[2]);
        frame[0] = busr_e2e_crc(id, frame);
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *in, size_t n)
{
    busr_rx_state_t st;
    busr_rx_config_t cfg;
    busr_cmac_key_t key;
    uint32_t now = 0u;
    size_t i = 1u;
    if (n == 0u) {
        return 0;
    }
    busr_cmac_init(&key, fuzz_key);
    cfg.robot = (uint8_t)(1u + in[0] % BUSR_MAX_ROBOT);
    cfg.max_delta = (uint8_t)(1u + ((in[0] >> 4) & 7u));
    cfg.timeout_us = BUSR_DEFAULT_TIMEOUT_US;
    cfg.key = (in[0] & 0x80u) ? &key : NULL;
    cfg.window = BUSR_DEFAULT_WINDOW;
    busr_rx_init(&st);
    while (i + 4u <= n) {
        const uint8_t *rec = in + i;
        uint8_t sel = rec[2];
        size_t len = rec[3] % 10u;
        uint32_t id = pick_id(sel, cfg.robot, rec);
        uint8_t *frame;
        busr_rx_result_t r;
        uint8_t was_latched = st.estop;
        uint8_t old_stop_counter = st.stop_counter;
        int is_estop = id == busr_estop_can_id(cfg.robot) || id == busr_estop_can_id(BUSR_BROADCAST);
        uint32_t counter = 0u;
        uint32_t action = 0u;
        uint32_t applied = st.applied;
        uint32_t fv_last = st.fv_last;
        uint32_t nonce = st.nonce;
        i += 4u;
        if (cfg.key != NULL && st.session == 0u) {
            busr_rx_session(&st, (uint32_t)rec[0] | ((uint32_t)rec[2] << 8) | ((uint32_t)n << 16));
            nonce = st.nonce;
            fv_last = st.fv_last;
        }
        if (len > n - i) {
            len = n - i;
        }
        now += ((uint32_t)rec[0] | ((uint32_t)rec[1] << 8)) * 16u;
        frame = (uint8_t *)malloc(len ? len : 1u);
        check(frame != NULL);
        if (len) {
            memcpy(frame, in + i, len);
        }
        if ((sel & 0x08u) && len == BUSR_DLC) {
            frame[0] = busr_e2e_crc(id, frame);
            if (cfg.key != NULL && st.session != 0u) {
                sign(&st, &cfg, now, id, frame, rec[0] % 4u);
            }
        }
        if (len == BUSR_DLC) {
            counter = frame[1] & 0x0Fu;
            action = (uint32_t)frame[1] >> 4;
        }
        r = busr_rx_frame(&st, &cfg, now, id, frame, len);
        free(frame);
        check((unsigned)r < BUSR_RX_N_RESULTS);
        check_state(&st);
        if (is_estop && r == BUSR_RX_ACCEPTED && action == BUSR_ESTOP_STOP) {
            check(st.estop == 1u && st.stop_counter == counter);
        }
        if (was_latched != 0u && st.estop == 0u) {
            uint32_t d = (counter - old_stop_counter) & (BUSR_COUNTER_MODULO - 1u);
            check(is_estop && r == BUSR_RX_ACCEPTED && action == BUSR_ESTOP_RESET);
            check(cfg.key != NULL ? (int32_t)(st.fv_last - fv_last) > 0 : (d >= 1u && d <= cfg.max_delta));
        }
        if (cfg.key != NULL) {
            if (st.applied != applied) {
                check(id == busr_auth_cmd_can_id(cfg.robot) && r == BUSR_RX_ACCEPTED
                      && (int32_t)(st.fv_last - fv_last) > 0);
                /* applied within the window of the tick its freshness names */
                check((int32_t)(st.tick - st.fv_last) <= (int32_t)cfg.window);
            }
            if (st.session != 0u && st.nonce == nonce) {
                check((int32_t)(st.fv_last - fv_last) >= 0); /* never back within a session */
            }
        } else {
            check(st.session == 0u && st.slot_valid[0] == 0u && st.slot_valid[1] == 0u); /* plain: no slots */
        }
        if (!(is_estop && r == BUSR_RX_ACCEPTED && action == BUSR_ESTOP_STOP)) {
            check(st.stop_counter == old_stop_counter);
        }
        if (sel & 0x10u) {
            int live = busr_rx_poll(&st, &cfg, now);
            check(live == (st.wd_state == BUSR_WD_ACTIVE && st.estop == 0u));
            check_state(&st);
        }
        if (sel & 0x20u) {
            uint8_t status[BUSR_DLC];
            busr_rx_status(&st, &cfg, status);
            check(status[0] == busr_e2e_crc(busr_status_can_id(cfg.robot), status));
            check(busr_status_in_range(status));
            busr_rx_sec_status(&st, &cfg, 0u, status);
            check(status[0] == busr_e2e_crc(busr_sec_status_can_id(cfg.robot), status));
        }
        i += len;
    }
    return 0;
}
