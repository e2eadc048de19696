/* SysTick (PM0214 4.5) on the processor clock: the 50 Hz control tick. */
#include "board.h"

static volatile uint32_t ticks;

void systick_init(uint32_t hclk_hz, uint32_t rate_hz)
{
    SYST_CSR = 0;
    SYST_RVR = hclk_hz / rate_hz - 1u; /* 24-bit: 168 MHz / 50 Hz = 3.36e6 fits */
    SYST_CVR = 0;
    SYST_CSR = SYST_CSR_CLKSOURCE | SYST_CSR_TICKINT | SYST_CSR_ENABLE;
}

void SysTick_Handler(void) { ticks++; }

uint32_t systick_ticks(void) { return ticks; }
