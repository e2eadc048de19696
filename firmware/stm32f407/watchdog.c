/* Independent watchdog (RM0090 21) and the safe state.
 *
 * The IWDG runs from the ~32 kHz LSI, so it still resets the MCU if the clock tree or the
 * main loop dies; the loop refreshes it only after a complete, on-time control step.  The
 * safe state (zero thrust, neutral servos) writes the compare registers directly, so fault
 * handlers can call it without any driver state. */
#include "board.h"

static volatile safe_reason_t reason = SAFE_BOOT;

void iwdg_start(uint32_t timeout_ms)
{
    DBGMCU_APB1_FZ |= DBGMCU_IWDG_STOP; /* halted debugger: the watchdog stops too */
    IWDG_KR = IWDG_KEY_START;           /* starting it also starts the LSI (21.3.2) */
    IWDG_KR = IWDG_KEY_ENABLE;
    IWDG_PR = IWDG_PR_DIV32;            /* 1 ms per count */
    IWDG_RLR = timeout_ms > 4095u ? 4095u : timeout_ms;
    IWDG_KR = IWDG_KEY_RELOAD;
}

void iwdg_refresh(void) { IWDG_KR = IWDG_KEY_RELOAD; }

int iwdg_caused_reset(void)
{
    int hit = (RCC_CSR & RCC_CSR_IWDGRSTF) != 0;
    RCC_CSR |= RCC_CSR_RMVF;
    return hit;
}

void safe_state_enter(safe_reason_t why)
{
    for (unsigned ch = 0; ch < 4u; ch++) {
        TIM_CCR(TIM3_BASE, ch) = THRUST_US_MIN;
        TIM_CCR(TIM4_BASE, ch) = SERVO_US_NEUTRAL;
    }
    reason = why;
}

safe_reason_t safe_state_reason(void) { return reason; }

void safe_state_clear(void) { reason = SAFE_NONE; }
