/* Deployment entry point of the STM32F407 firmware, in one of two modes chosen at build time.
 *
 * Command node (busr-fw.elf): the formation controller runs on the Jetson, which sends one
 * THRUST_CMD + SERVO_CMD pair per 20 ms step over CAN1 or, with the same payloads, over USART1
 * (COBS + CRC-16).  Every frame goes through the generated protocol receiver (length, E2E CRC,
 * counter, range, pairing); the 50 Hz SysTick loop runs its command watchdog, writes the
 * accepted codes to the PWM outputs (or the safe state when the receiver is not live).
 *
 * On-board controller (busr-onboard.elf, -DBUSR_ONBOARD, onboard.h): the Jetson uploads the
 * robot's parameters once and streams its typed inputs over USART1; the loop runs busr_step on
 * the latest inputs and drives the PWM from its outputs, or the safe state when the inputs are
 * older than the watchdog timeout, the step reports a fault, or the receiver holds an e-stop.
 *
 * Both: the status heartbeat every 100 ms on both links, and the independent watchdog refreshed
 * only after a complete loop.
 *
 * Authenticated mode (-DBUSR_AUTH, the default of busr firmware build): the robot's key
 * (busr_key.c, generated from its key file) is built in; a pair is applied only with its valid
 * AUTH_CMD, a RESET needs its MAC, and the session nonce comes from the RNG (rng.c) at boot and
 * after every accepted AUTH_SYNC; SEC_STATUS goes out with the status heartbeat. */
#include "board.h"
#include "busr_protocol.h"
#ifdef BUSR_ONBOARD
#include "onboard.h"
#endif

#ifndef BUSR_ROBOT_ID
#define BUSR_ROBOT_ID 1u
#endif
/* timing and links from the generated protocol header (busr/protocol/spec.py) */
#define US_PER_TICK BUSR_CONTROL_PERIOD_US
#define LOOP_HZ (1000000u / US_PER_TICK)
#define STATUS_TICKS (BUSR_STATUS_PERIOD_US / US_PER_TICK)
#define IWDG_TIMEOUT_MS (BUSR_DEFAULT_TIMEOUT_US / 1000u) /* the missed loops of the command timeout */

#ifdef BUSR_AUTH
extern const uint8_t busr_robot_key[BUSR_KEY_BYTES]; /* busr_key.c, generated from the key file */
static busr_cmac_key_t key;
static uint8_t sec_flags; /* BUSR_SEC_WEAK_NONCE once a nonce did not come from the RNG */
#define RX_KEY (&key)
#else
#define RX_KEY NULL
#endif
static const busr_rx_config_t rx_cfg = {BUSR_ROBOT_ID, BUSR_DEFAULT_TIMEOUT_US, BUSR_DEFAULT_MAX_DELTA, RX_KEY,
                                        BUSR_DEFAULT_WINDOW};
static busr_rx_state_t rx;
static busr_serial_deframer_t ser;

/* Around every received frame: the instruction counter (benchmarks/auth_cost.py) counts between. */
__attribute__((noinline)) void rx_mark_begin(void) { __asm volatile("" ::: "memory"); }
__attribute__((noinline)) void rx_mark_end(void) { __asm volatile("" ::: "memory"); }

static void handle_frame(uint32_t now_us, uint32_t id, const uint8_t *data, size_t len)
{
    rx_mark_begin();
    (void)busr_rx_frame(&rx, &rx_cfg, now_us, id, data, len);
    rx_mark_end();
}

#ifdef BUSR_AUTH
/* A session nonce: the RNG, or (no RNG) the boot-to-boot variation mixed with the key. */
static void new_session(void)
{
    uint32_t nonce;
    if (rng_read(&nonce) != 0) {
        uint8_t seed[16];
        uint8_t mac[16];
        rng_weak_seed(seed);
        busr_cmac(&key, seed, sizeof seed, mac);
        nonce = (uint32_t)mac[0] | ((uint32_t)mac[1] << 8) | ((uint32_t)mac[2] << 16) | ((uint32_t)mac[3] << 24);
        sec_flags |= BUSR_SEC_WEAK_NONCE;
    }
    busr_rx_session(&rx, nonce);
}
#endif

static void send_both(const can_frame_t *f)
{
    (void)bxcan_send(f);
    uint8_t wire[BUSR_SERIAL_MAX_WIRE];
    size_t n = busr_serial_frame(f->id, f->data, f->len, wire);
    usart1_write(wire, n);
}

static void send_status(void)
{
    can_frame_t f = {busr_status_can_id(BUSR_ROBOT_ID), 0u, BUSR_DLC, {0}};
    busr_rx_status(&rx, &rx_cfg, f.data);
#ifdef BUSR_ONBOARD
    /* the watchdog is the input watchdog: its state and timeout flag replace the receiver's */
    busr_status_t st;
    busr_status_raw_t raw;
    busr_status_decode(f.data, &st);
    busr_status_unpack(f.data, &raw);
    uint8_t wd = onboard_wd_state();
    st.wd_state = wd;
    st.fault = (st.fault & ~(uint32_t)BUSR_FAULT_TIMEOUT) | (wd == BUSR_WD_EXPIRED ? BUSR_FAULT_TIMEOUT : 0u);
    (void)busr_status_encode(&st, BUSR_ROBOT_ID, (uint8_t)raw.counter, f.data);
#endif
    send_both(&f);
#ifdef BUSR_AUTH
    can_frame_t s = {busr_sec_status_can_id(BUSR_ROBOT_ID), 0u, BUSR_DLC, {0}};
    can_frame_t t = {busr_sec_tick_can_id(BUSR_ROBOT_ID), 0u, BUSR_DLC, {0}};
    can_frame_t m = {busr_sec_mac_can_id(BUSR_ROBOT_ID), 0u, BUSR_DLC, {0}};
    busr_rx_sec_status(&rx, &rx_cfg, sec_flags, s.data);
    busr_rx_sec_tick(&rx, &rx_cfg, t.data);
    busr_rx_sec_mac(&rx, &rx_cfg, f.data, s.data, t.data, m.data); /* the host believes only this */
    send_both(&s);
    send_both(&t);
    send_both(&m);
#endif
}

#ifndef BUSR_ONBOARD
static void apply_outputs(int live)
{
    if (!live) {
        safe_state_enter(rx.estop ? SAFE_ESTOP : SAFE_TIMEOUT);
        return;
    }
    int32_t thrust[4];
    int32_t servo[4];
    busr_rx_output(&rx, thrust, servo);
    pwm_apply_codes(thrust, servo);
    safe_state_clear();
}
#endif

int main(void)
{
    clocks_t clk;
    clocks_init(&clk);
    pwm_init(clk.tim_apb1_hz);
    safe_state_enter(iwdg_caused_reset() ? SAFE_FAULT : SAFE_BOOT);
    usart1_init(clk.pclk2_hz, BUSR_SERIAL_BAUD);
    int can_ok = bxcan_init(clk.pclk1_hz, BUSR_CAN_BITRATE) == 0;
    busr_rx_init(&rx);
    busr_serial_init(&ser);
#ifdef BUSR_AUTH
    busr_cmac_init(&key, busr_robot_key);
#endif
#ifdef BUSR_ONBOARD
    onboard_init(BUSR_ROBOT_ID);
#endif
    systick_init(clk.sysclk_hz, LOOP_HZ);
    iwdg_start(IWDG_TIMEOUT_MS);
    irq_enable();
#ifdef BUSR_AUTH
    new_session(); /* after the SysTick runs: its phase feeds the RNG-less fallback */
#endif

    uint32_t last = systick_ticks();
    for (;;) {
        uint32_t now = systick_ticks();
        if (now == last) {
            __asm volatile("wfi"); /* SysTick, UART and CAN interrupts wake the loop */
            continue;
        }
        last = now;
        uint32_t now_us = now * US_PER_TICK;
        for (int byte = usart1_read(); byte >= 0; byte = usart1_read()) {
            if (busr_serial_feed(&ser, (uint8_t)byte) == BUSR_SER_FRAME) {
                handle_frame(now_us, ser.can_id, ser.data, ser.len);
            }
#ifdef BUSR_ONBOARD
            onboard_feed((uint8_t)byte, now);
#endif
        }
        can_frame_t f;
        while (can_ok && bxcan_receive(&f)) {
            if (!f.extended) {
                handle_frame(now_us, f.id, f.data, f.len);
            }
        }
#ifdef BUSR_ONBOARD
        (void)busr_rx_poll(&rx, &rx_cfg, now_us); /* command pairs are counted, not applied */
        onboard_tick(now, rx.estop);
#else
        apply_outputs(busr_rx_poll(&rx, &rx_cfg, now_us));
#endif
#ifdef BUSR_AUTH
        if (rx.session == 0u) { /* an AUTH_SYNC ended the session */
            new_session();
        }
#endif
        if (now % STATUS_TICKS == 0u) {
            send_status();
        }
        iwdg_refresh();
    }
}
