/* libFuzzer target: the generated CAN receiver (busr_rx_*) under ASan + UBSan.
 *
 * Input: byte 0 picks the node's robot id and max_delta; then records
 *   [dt_lo, dt_hi, sel, len, data[len]]
 * dt: time step in units of 16 us; sel: bits 0..2 choose the CAN id (own thrust, servo, e-stop,
 * broadcast e-stop, another robot's frame, status, two raw ids), bit 3 asks for a valid CRC
 * (so the counter, range and pairing logic is reached), bit 4 polls the watchdog, bit 5 makes a
 * status frame.  Each frame is copied into a buffer of exactly len bytes, so any read past the
 * frame is an ASan finding.  Invariants are checked after every call; a violation aborts.
 * E-stop rule: an accepted STOP always latches and records its counter; the latch is released
 * only by an accepted RESET whose counter is 1..max_delta after the recorded STOP counter.
 */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "busr_protocol.h"

static uint32_t pick_id(uint8_t sel, uint8_t robot, const uint8_t *rec)
{
    uint8_t other = (uint8_t)(robot % BUSR_MAX_ROBOT + 1u);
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

int LLVMFuzzerTestOneInput(const uint8_t *in, size_t n)
{
    busr_rx_state_t st;
    busr_rx_config_t cfg;
    uint32_t now = 0u;
    size_t i = 1u;
    if (n == 0u) {
        return 0;
    }
    cfg.robot = (uint8_t)(1u + in[0] % BUSR_MAX_ROBOT);
    cfg.max_delta = (uint8_t)(1u + (in[0] >> 4) % 15u);
    cfg.timeout_us = BUSR_DEFAULT_TIMEOUT_US;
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
        i += 4u;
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
            check(d >= 1u && d <= cfg.max_delta);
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
        }
        i += len;
    }
    return 0;
}
