/* Clock tree (RM0090 6.2, 7.3): HSE 8 MHz -> PLL (M 8, N 336, P 2, Q 7) -> SYSCLK 168 MHz,
 * AHB /1, APB1 /4 = 42 MHz (timers 84 MHz), APB2 /2 = 84 MHz.  Every wait is bounded: if the
 * crystal or the PLL does not come up the firmware stays on the 16 MHz HSI and says so.
 *
 * An RCC whose HSIRDY reads 0 is not silicon: the HSI is the reset clock and ready whenever code
 * runs (RM0090 6.3.1, reset value of RCC_CR).  That is an emulator without a clock tree (QEMU's
 * netduinoplus2 reads RCC as zero) whose core and SysTick run at the nominal 168 MHz; the firmware
 * takes the nominal tree there, so its 50 Hz loop and watchdogs keep real time in emulation too
 * (on the HSI figures they would run 10.5 times fast). */
#include "board.h"

#define HSE_HZ 8000000u
#define HSI_HZ 16000000u
#define PLL_M 8u
#define PLL_N 336u
#define PLL_P 2u
#define PLL_Q 7u
#define READY_SPINS 100000u

static int wait_set(volatile uint32_t *reg, uint32_t mask, uint32_t value)
{
    for (uint32_t i = 0; i < READY_SPINS; i++) {
        if ((*reg & mask) == value) {
            return 1;
        }
    }
    return 0;
}

static void nominal_tree(clocks_t *out)
{
    out->sysclk_hz = HSE_HZ / PLL_M * PLL_N / PLL_P;
    out->pclk1_hz = out->sysclk_hz / 4u;
    out->pclk2_hz = out->sysclk_hz / 2u;
    out->tim_apb1_hz = out->pclk1_hz * 2u; /* APB prescaler != 1: timers run at 2 x PCLK (7.2) */
}

void clocks_init(clocks_t *out)
{
    out->sysclk_hz = HSI_HZ;
    out->pclk1_hz = HSI_HZ;
    out->pclk2_hz = HSI_HZ;
    out->tim_apb1_hz = HSI_HZ;
    out->on_pll = 0;
    out->emulated = 0;
    if (!(RCC_CR & RCC_CR_HSIRDY)) {
        nominal_tree(out);
        out->emulated = 1;
        return;
    }

    RCC_APB1ENR |= RCC_APB1ENR_PWREN;
    PWR_CR |= PWR_CR_VOS;
    RCC_CR |= RCC_CR_HSEON;
    if (!wait_set(&RCC_CR, RCC_CR_HSERDY, RCC_CR_HSERDY)) {
        RCC_CR &= ~RCC_CR_HSEON;
        return;
    }
    RCC_PLLCFGR = (PLL_M << RCC_PLLCFGR_PLLM_POS) | (PLL_N << RCC_PLLCFGR_PLLN_POS) |
                  (((PLL_P / 2u) - 1u) << RCC_PLLCFGR_PLLP_POS) | RCC_PLLCFGR_PLLSRC_HSE |
                  (PLL_Q << RCC_PLLCFGR_PLLQ_POS);
    RCC_CR |= RCC_CR_PLLON;
    if (!wait_set(&RCC_CR, RCC_CR_PLLRDY, RCC_CR_PLLRDY)) {
        RCC_CR &= ~(RCC_CR_PLLON | RCC_CR_HSEON);
        return;
    }
    /* flash wait states before raising the clock (RM0090 3.5.1) */
    FLASH_ACR = FLASH_ACR_LATENCY_5WS | FLASH_ACR_PRFTEN | FLASH_ACR_ICEN | FLASH_ACR_DCEN;
    RCC_CFGR = (0u << RCC_CFGR_HPRE_POS) | RCC_CFGR_PPRE1_DIV4 | RCC_CFGR_PPRE2_DIV2;
    RCC_CFGR = (RCC_CFGR & ~RCC_CFGR_SW_MASK) | RCC_CFGR_SW_PLL;
    if (!wait_set(&RCC_CFGR, RCC_CFGR_SWS_MASK, RCC_CFGR_SWS_PLL)) {
        RCC_CFGR &= ~(RCC_CFGR_SW_MASK | RCC_CFGR_PPRE1_DIV4 | RCC_CFGR_PPRE2_DIV2);
        return;
    }
    nominal_tree(out);
    out->on_pll = 1;
}

void gpio_set_af(uint32_t port_base, unsigned pin, unsigned af, int pull_up)
{
    uint32_t two = 2u * pin;
    GPIO_MODER(port_base) = (GPIO_MODER(port_base) & ~(3u << two)) | (GPIO_MODE_AF << two);
    GPIO_OSPEEDR(port_base) = (GPIO_OSPEEDR(port_base) & ~(3u << two)) | (GPIO_SPEED_HIGH << two);
    GPIO_PUPDR(port_base) = (GPIO_PUPDR(port_base) & ~(3u << two)) | ((pull_up ? GPIO_PULL_UP : 0u) << two);
    if (pin < 8u) {
        GPIO_AFRL(port_base) = (GPIO_AFRL(port_base) & ~(0xFu << (4u * pin))) | (af << (4u * pin));
    } else {
        unsigned p = pin - 8u;
        GPIO_AFRH(port_base) = (GPIO_AFRH(port_base) & ~(0xFu << (4u * p))) | (af << (4u * p));
    }
}
