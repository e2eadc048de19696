/* Actuator PWM (RM0090 18.3.9, PWM mode 1 with preload): 1 us counter tick, 20 ms period.
 * TIM3 CH1..CH4 drive the four thruster ESCs, TIM4 CH1..CH4 the four servos (pins:
 * BOARD_PIN_THRUSTER1..4 and BOARD_PIN_SERVO1..4, PC6..PC9 and PD12..PD15 on the ZGT6).  The
 * period is the control period: one pulse per step.  Pulse widths are clamped to the ESC / servo range here, whatever the caller. */
#include "board.h"
#include "busr_protocol.h"

#define SERVO_US_MIN 1000u
#define SERVO_US_MAX 2000u

/* C99 compile-time check: the period fits the 16-bit timers at 1 us and is longer than a pulse */
typedef char pwm_period_fits[(PWM_PERIOD_US <= 65536u && PWM_PERIOD_US > THRUST_US_MAX) ? 1 : -1];

static void timer_init(uint32_t base, uint32_t tim_clk_hz, uint32_t idle_us)
{
    TIM_CR1(base) = 0;
    TIM_PSC(base) = tim_clk_hz / 1000000u - 1u;
    TIM_ARR(base) = PWM_PERIOD_US - 1u;
    TIM_CCMR1(base) = TIM_CCMR_PWM1_PRELOAD | (TIM_CCMR_PWM1_PRELOAD << 8);
    TIM_CCMR2(base) = TIM_CCMR_PWM1_PRELOAD | (TIM_CCMR_PWM1_PRELOAD << 8);
    for (unsigned ch = 0; ch < 4u; ch++) {
        TIM_CCR(base, ch) = idle_us;
    }
    TIM_CCER(base) = TIM_CCER_CCE(0) | TIM_CCER_CCE(1) | TIM_CCER_CCE(2) | TIM_CCER_CCE(3);
    TIM_EGR(base) = TIM_EGR_UG; /* load PSC, ARR and the CCR preloads */
    TIM_CR1(base) = TIM_CR1_ARPE | TIM_CR1_CEN;
}

void pwm_init(uint32_t tim_clk_hz)
{
    RCC_APB1ENR |= RCC_APB1ENR_TIM3EN | RCC_APB1ENR_TIM4EN;
    timer_init(TIM3_BASE, tim_clk_hz, THRUST_US_MIN);
    timer_init(TIM4_BASE, tim_clk_hz, SERVO_US_NEUTRAL);
    gpio_set_af(BOARD_PIN_THRUSTER1, 0);
    gpio_set_af(BOARD_PIN_THRUSTER2, 0);
    gpio_set_af(BOARD_PIN_THRUSTER3, 0);
    gpio_set_af(BOARD_PIN_THRUSTER4, 0);
    gpio_set_af(BOARD_PIN_SERVO1, 0);
    gpio_set_af(BOARD_PIN_SERVO2, 0);
    gpio_set_af(BOARD_PIN_SERVO3, 0);
    gpio_set_af(BOARD_PIN_SERVO4, 0);
}

static uint32_t clamp_us(uint32_t us, uint32_t lo, uint32_t hi)
{
    return us < lo ? lo : (us > hi ? hi : us);
}

void pwm_thrust_us(unsigned i, uint32_t us)
{
    if (i < 4u) {
        TIM_CCR(TIM3_BASE, i) = clamp_us(us, THRUST_US_MIN, THRUST_US_MAX);
    }
}

void pwm_servo_us(unsigned i, uint32_t us)
{
    if (i < 4u) {
        TIM_CCR(TIM4_BASE, i) = clamp_us(us, SERVO_US_MIN, SERVO_US_MAX);
    }
}

/* thrust code -> ESC pulse: 1000 us at 0 N .. 2000 us at the code of the thrust limit (RAW_MAX) */
uint32_t pwm_thrust_code_us(int32_t code)
{
    if (code <= 0) {
        return THRUST_US_MIN;
    }
    uint32_t span = THRUST_US_MAX - THRUST_US_MIN;
    return THRUST_US_MIN + ((uint32_t)code * span + BUSR_THRUST_CMD_THRUST_1_RAW_MAX / 2u) /
                               BUSR_THRUST_CMD_THRUST_1_RAW_MAX;
}

/* servo code (1 / CODES_PER_UNIT rad) -> pulse: 1500 us neutral, SERVO_US_PER_RAD, rounded half
 * away from zero: code * SERVO_US_PER_RAD / CODES_PER_UNIT us */
#define SERVO_CODES_PER_RAD ((int32_t)BUSR_SERVO_CMD_SERVO_1_CODES_PER_UNIT)
uint32_t pwm_servo_code_us(int32_t code)
{
    int32_t delta = (code * (int32_t)SERVO_US_PER_RAD * 2 + (code >= 0 ? SERVO_CODES_PER_RAD : -SERVO_CODES_PER_RAD)) /
                    (2 * SERVO_CODES_PER_RAD);
    return (uint32_t)((int32_t)SERVO_US_NEUTRAL + delta);
}

void pwm_apply_codes(const int32_t thrust[4], const int32_t servo[4])
{
    for (unsigned i = 0; i < 4u; i++) {
        pwm_thrust_us(i, pwm_thrust_code_us(thrust[i]));
        pwm_servo_us(i, pwm_servo_code_us(servo[i]));
    }
}

void pwm_read_us(uint16_t out[8])
{
    for (unsigned ch = 0; ch < 4u; ch++) {
        out[ch] = (uint16_t)TIM_CCR(TIM3_BASE, ch);
        out[4u + ch] = (uint16_t)TIM_CCR(TIM4_BASE, ch);
    }
}
