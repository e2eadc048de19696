/* Deployment entry point of the STM32F407 firmware: the thruster/servo node.
 *
 * The formation controller runs on the Jetson, which sends one THRUST_CMD + SERVO_CMD pair per
 * 20 ms step over CAN1 or, with the same payloads, over USART1 (COBS + CRC-16).  Every frame
 * goes through the generated protocol receiver (length, E2E CRC, counter, range, pairing); the
 * 50 Hz SysTick loop runs its command watchdog, writes the accepted codes to the PWM outputs
 * (or the safe state when the receiver is not live), sends the status heartbeat every 100 ms
 * on both links, and refreshes the independent watchdog only after a complete loop. */
#include "board.h"
#include "busr_protocol.h"

#ifndef BUSR_ROBOT_ID
#define BUSR_ROBOT_ID 1u
#endif
#define LOOP_HZ 50u
#define US_PER_TICK (1000000u / LOOP_HZ)
#define STATUS_TICKS 5u         /* 100 ms */
#define IWDG_TIMEOUT_MS 100u    /* five missed loops reset the MCU */
#define UART_BAUD 921600u
#define CAN_BITRATE 500000u

static const busr_rx_config_t rx_cfg = {BUSR_ROBOT_ID, 5u * US_PER_TICK, 3u};
static busr_rx_state_t rx;
static busr_serial_deframer_t ser;

/* thrust code (0.0005 N) -> ESC pulse: 1000 us at 0 N .. 2000 us at the 3.8 N code (7600) */
static uint32_t thrust_us(int32_t code)
{
    if (code <= 0) {
        return THRUST_US_MIN;
    }
    uint32_t span = THRUST_US_MAX - THRUST_US_MIN;
    return THRUST_US_MIN + ((uint32_t)code * span + BUSR_THRUST_CMD_THRUST_1_RAW_MAX / 2u) /
                               BUSR_THRUST_CMD_THRUST_1_RAW_MAX;
}

/* servo code (0.0002 rad) -> pulse: 1500 us neutral, SERVO_US_PER_RAD; 0.0002 * 636 = 0.1272 us */
static uint32_t servo_us(int32_t code)
{
    int32_t delta = (code * (int32_t)SERVO_US_PER_RAD * 2 + (code >= 0 ? 5000 : -5000)) / 10000;
    return (uint32_t)((int32_t)SERVO_US_NEUTRAL + delta);
}

static void handle_frame(uint32_t now_us, uint32_t id, const uint8_t *data, size_t len)
{
    (void)busr_rx_frame(&rx, &rx_cfg, now_us, id, data, len);
}

static void send_status(void)
{
    can_frame_t f = {busr_status_can_id(BUSR_ROBOT_ID), 0u, BUSR_DLC, {0}};
    busr_rx_status(&rx, &rx_cfg, f.data);
    (void)bxcan_send(&f);
    uint8_t wire[BUSR_SERIAL_MAX_WIRE];
    size_t n = busr_serial_frame(f.id, f.data, f.len, wire);
    usart1_write(wire, n);
}

static void apply_outputs(int live)
{
    if (!live) {
        safe_state_enter(rx.estop ? SAFE_ESTOP : SAFE_TIMEOUT);
        return;
    }
    int32_t thrust[4];
    int32_t servo[4];
    busr_rx_output(&rx, thrust, servo);
    for (unsigned i = 0; i < 4u; i++) {
        pwm_thrust_us(i, thrust_us(thrust[i]));
        pwm_servo_us(i, servo_us(servo[i]));
    }
    safe_state_clear();
}

int main(void)
{
    clocks_t clk;
    clocks_init(&clk);
    pwm_init(clk.tim_apb1_hz);
    safe_state_enter(iwdg_caused_reset() ? SAFE_FAULT : SAFE_BOOT);
    usart1_init(clk.pclk2_hz, UART_BAUD);
    int can_ok = bxcan_init(clk.pclk1_hz, CAN_BITRATE) == 0;
    busr_rx_init(&rx);
    busr_serial_init(&ser);
    systick_init(clk.sysclk_hz, LOOP_HZ);
    iwdg_start(IWDG_TIMEOUT_MS);
    irq_enable();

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
        }
        can_frame_t f;
        while (can_ok && bxcan_receive(&f)) {
            if (!f.extended) {
                handle_frame(now_us, f.id, f.data, f.len);
            }
        }
        apply_outputs(busr_rx_poll(&rx, &rx_cfg, now_us));
        if (now % STATUS_TICKS == 0u) {
            send_status();
        }
        iwdg_refresh();
    }
}
