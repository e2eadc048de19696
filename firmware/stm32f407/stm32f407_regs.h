/* STM32F407 register map (every xG part and the F405): only the registers and bits this firmware uses.
 *
 * Peripheral addresses and bit positions from RM0090 (STM32F405/415/407/417 reference manual,
 * rev. 19); core registers from PM0214 (Cortex-M4 programming manual).  Section numbers are
 * given per block.  No vendor HAL or CMSIS header is used.
 */
#ifndef BUSR_STM32F407_REGS_H
#define BUSR_STM32F407_REGS_H

#include <stdint.h>

#define REG32(addr) (*(volatile uint32_t *)(uintptr_t)(addr))
#define REG8(addr) (*(volatile uint8_t *)(uintptr_t)(addr))

/* ---- Memory map (RM0090 2.3, table 1) ------------------------------------------------ */
#define FLASH_BASE 0x08000000u
#define SRAM1_BASE 0x20000000u
#define CCMRAM_BASE 0x10000000u

/* ---- Flash interface (RM0090 3.9) ---------------------------------------------------- */
#define FLASH_R_BASE 0x40023C00u
#define FLASH_ACR REG32(FLASH_R_BASE + 0x00u)
#define FLASH_ACR_LATENCY_5WS 5u /* 150 < HCLK <= 168 MHz at 2.7-3.6 V (table 10) */
#define FLASH_ACR_PRFTEN (1u << 8)
#define FLASH_ACR_ICEN (1u << 9)
#define FLASH_ACR_DCEN (1u << 10)
#define FLASH_ACR_DCRST (1u << 12)
#define FLASH_KEYR REG32(FLASH_R_BASE + 0x04u)
#define FLASH_SR REG32(FLASH_R_BASE + 0x0Cu)
#define FLASH_CR REG32(FLASH_R_BASE + 0x10u)
#define FLASH_KEY1 0x45670123u /* 3.6.1: unlock sequence of FLASH_CR */
#define FLASH_KEY2 0xCDEF89ABu
#define FLASH_SR_ERRORS 0xF2u  /* OPERR, WRPERR, PGAERR, PGPERR, PGSERR (rc_w1) */
#define FLASH_SR_BSY (1u << 16)
#define FLASH_CR_PG (1u << 0)
#define FLASH_CR_SER (1u << 1)
#define FLASH_CR_SNB_POS 3u
#define FLASH_CR_PSIZE_X32 (2u << 8) /* 32-bit parallelism: 2.7..3.6 V */
#define FLASH_CR_STRT (1u << 16)
#define FLASH_CR_LOCK (1u << 31)

/* ---- PWR (RM0090 5.4) ---------------------------------------------------------------- */
#define PWR_BASE 0x40007000u
#define PWR_CR REG32(PWR_BASE + 0x00u)
#define PWR_CR_VOS (1u << 14) /* regulator scale 1: needed for 168 MHz */

/* ---- RCC (RM0090 7.3) ---------------------------------------------------------------- */
#define RCC_BASE 0x40023800u
#define RCC_CR REG32(RCC_BASE + 0x00u)
#define RCC_PLLCFGR REG32(RCC_BASE + 0x04u)
#define RCC_CFGR REG32(RCC_BASE + 0x08u)
#define RCC_AHB1ENR REG32(RCC_BASE + 0x30u)
#define RCC_APB1ENR REG32(RCC_BASE + 0x40u)
#define RCC_APB2ENR REG32(RCC_BASE + 0x44u)
#define RCC_CSR REG32(RCC_BASE + 0x74u)

#define RCC_CR_HSION (1u << 0)
#define RCC_CR_HSIRDY (1u << 1)
#define RCC_CR_HSEON (1u << 16)
#define RCC_CR_HSERDY (1u << 17)
#define RCC_CR_PLLON (1u << 24)
#define RCC_CR_PLLRDY (1u << 25)

#define RCC_PLLCFGR_PLLM_POS 0u   /* [5:0] VCO input divider */
#define RCC_PLLCFGR_PLLN_POS 6u   /* [14:6] VCO multiplier */
#define RCC_PLLCFGR_PLLP_POS 16u  /* [17:16] 0 = /2 */
#define RCC_PLLCFGR_PLLSRC_HSE (1u << 22)
#define RCC_PLLCFGR_PLLQ_POS 24u  /* [27:24] USB/SDIO divider */

#define RCC_CFGR_SW_MASK 3u
#define RCC_CFGR_SW_PLL 2u
#define RCC_CFGR_SWS_MASK (3u << 2)
#define RCC_CFGR_SWS_PLL (2u << 2)
#define RCC_CFGR_HPRE_POS 4u      /* [7:4] AHB prescaler, 0 = /1 */
#define RCC_CFGR_PPRE1_DIV4 (5u << 10) /* [12:10] APB1 = HCLK / 4 */
#define RCC_CFGR_PPRE2_DIV2 (4u << 13) /* [15:13] APB2 = HCLK / 2 */

/* RCC_AHB1ENR bit n (n = 0 for A .. 8 for I): GPIO port n, whose registers are at GPIOA_BASE + n * 0x400 */
#define RCC_APB1ENR_TIM3EN (1u << 1)
#define RCC_APB1ENR_TIM4EN (1u << 2)
#define RCC_APB1ENR_CAN1EN (1u << 25)
#define RCC_APB1ENR_PWREN (1u << 28)
#define RCC_APB2ENR_USART1EN (1u << 4)

#define RCC_CSR_LSION (1u << 0)
#define RCC_CSR_LSIRDY (1u << 1)
#define RCC_CSR_RMVF (1u << 24)
#define RCC_CSR_IWDGRSTF (1u << 29)

#define RCC_AHB2ENR REG32(RCC_BASE + 0x34u)
#define RCC_AHB2ENR_RNGEN (1u << 6)

/* ---- RNG (RM0090 24.4): clocked by PLL48CLK (PLLQ) ------------------------------------ */
#define RNG_BASE 0x50060800u
#define RNG_CR REG32(RNG_BASE + 0x00u)
#define RNG_SR REG32(RNG_BASE + 0x04u)
#define RNG_DR REG32(RNG_BASE + 0x08u)
#define RNG_CR_RNGEN (1u << 2)
#define RNG_SR_DRDY (1u << 0)
#define RNG_SR_CECS (1u << 1) /* clock error: PLL48CLK too slow */
#define RNG_SR_SECS (1u << 2) /* seed error: the analog noise source failed */
#define RNG_SR_CEIS (1u << 5)
#define RNG_SR_SEIS (1u << 6)

/* ---- GPIO (RM0090 8.4) --------------------------------------------------------------- */
#define GPIOA_BASE 0x40020000u
#define GPIOB_BASE 0x40020400u
#define GPIOC_BASE 0x40020800u
#define GPIOD_BASE 0x40020C00u
#define GPIOE_BASE 0x40021000u
#define GPIOF_BASE 0x40021400u
#define GPIOG_BASE 0x40021800u
#define GPIOH_BASE 0x40021C00u
#define GPIOI_BASE 0x40022000u
#define GPIO_MODER(b) REG32((b) + 0x00u)   /* 2 bits per pin: 10 = alternate function */
#define GPIO_OSPEEDR(b) REG32((b) + 0x08u) /* 2 bits per pin: 10 = high speed */
#define GPIO_PUPDR(b) REG32((b) + 0x0Cu)   /* 2 bits per pin: 01 = pull-up */
#define GPIO_AFRL(b) REG32((b) + 0x20u)    /* 4 bits per pin 0..7 */
#define GPIO_AFRH(b) REG32((b) + 0x24u)    /* 4 bits per pin 8..15 */
#define GPIO_MODE_AF 2u
#define GPIO_SPEED_HIGH 2u
#define GPIO_PULL_UP 1u

/* ---- USART1 (RM0090 30.6) ------------------------------------------------------------ */
#define USART1_BASE 0x40011000u
#define USART1_SR REG32(USART1_BASE + 0x00u)
#define USART1_DR REG32(USART1_BASE + 0x04u)
#define USART1_BRR REG32(USART1_BASE + 0x08u)
#define USART1_CR1 REG32(USART1_BASE + 0x0Cu)
#define USART1_CR2 REG32(USART1_BASE + 0x10u)
#define USART1_CR3 REG32(USART1_BASE + 0x14u)
#define USART_SR_ORE (1u << 3)
#define USART_SR_RXNE (1u << 5)
#define USART_SR_TXE (1u << 7)
#define USART_CR1_RE (1u << 2)
#define USART_CR1_TE (1u << 3)
#define USART_CR1_RXNEIE (1u << 5)
#define USART_CR1_UE (1u << 13)

/* ---- General-purpose timers TIM3/TIM4 (RM0090 18.4) ---------------------------------- */
#define TIM3_BASE 0x40000400u
#define TIM4_BASE 0x40000800u
#define TIM_CR1(b) REG32((b) + 0x00u)
#define TIM_EGR(b) REG32((b) + 0x14u)
#define TIM_CCMR1(b) REG32((b) + 0x18u)
#define TIM_CCMR2(b) REG32((b) + 0x1Cu)
#define TIM_CCER(b) REG32((b) + 0x20u)
#define TIM_PSC(b) REG32((b) + 0x28u)
#define TIM_ARR(b) REG32((b) + 0x2Cu)
#define TIM_CCR(b, ch) REG32((b) + 0x34u + 4u * (uint32_t)(ch)) /* ch 0..3 = CCR1..CCR4 */
#define TIM_CR1_CEN (1u << 0)
#define TIM_CR1_ARPE (1u << 7)
#define TIM_EGR_UG (1u << 0)
#define TIM_CCMR_PWM1_PRELOAD 0x68u /* OCxM = 110 (PWM mode 1) | OCxPE, low byte of a channel */
#define TIM_CCER_CCE(ch) (1u << (4u * (uint32_t)(ch)))

/* ---- Independent watchdog (RM0090 21.4) ---------------------------------------------- */
#define IWDG_BASE 0x40003000u
#define IWDG_KR REG32(IWDG_BASE + 0x00u)
#define IWDG_PR REG32(IWDG_BASE + 0x04u)
#define IWDG_RLR REG32(IWDG_BASE + 0x08u)
#define IWDG_SR REG32(IWDG_BASE + 0x0Cu)
#define IWDG_KEY_RELOAD 0xAAAAu
#define IWDG_KEY_ENABLE 0x5555u
#define IWDG_KEY_START 0xCCCCu
#define IWDG_PR_DIV32 3u /* LSI (32 kHz) / 32 = 1 kHz counter */

/* ---- bxCAN 1 (RM0090 32.9) ----------------------------------------------------------- */
#define CAN1_BASE 0x40006400u
#define CAN_MCR REG32(CAN1_BASE + 0x000u)
#define CAN_MSR REG32(CAN1_BASE + 0x004u)
#define CAN_TSR REG32(CAN1_BASE + 0x008u)
#define CAN_RF0R REG32(CAN1_BASE + 0x00Cu)
#define CAN_RF1R REG32(CAN1_BASE + 0x010u)
#define CAN_IER REG32(CAN1_BASE + 0x014u)
#define CAN_ESR REG32(CAN1_BASE + 0x018u)
#define CAN_BTR REG32(CAN1_BASE + 0x01Cu)
#define CAN_TIR(m) REG32(CAN1_BASE + 0x180u + 0x10u * (uint32_t)(m))
#define CAN_TDTR(m) REG32(CAN1_BASE + 0x184u + 0x10u * (uint32_t)(m))
#define CAN_TDLR(m) REG32(CAN1_BASE + 0x188u + 0x10u * (uint32_t)(m))
#define CAN_TDHR(m) REG32(CAN1_BASE + 0x18Cu + 0x10u * (uint32_t)(m))
#define CAN_RI0R REG32(CAN1_BASE + 0x1B0u)
#define CAN_RDT0R REG32(CAN1_BASE + 0x1B4u)
#define CAN_RDL0R REG32(CAN1_BASE + 0x1B8u)
#define CAN_RDH0R REG32(CAN1_BASE + 0x1BCu)
#define CAN_RI1R REG32(CAN1_BASE + 0x1C0u)
#define CAN_RDT1R REG32(CAN1_BASE + 0x1C4u)
#define CAN_RDL1R REG32(CAN1_BASE + 0x1C8u)
#define CAN_RDH1R REG32(CAN1_BASE + 0x1CCu)
#define CAN_FMR REG32(CAN1_BASE + 0x200u)
#define CAN_FM1R REG32(CAN1_BASE + 0x204u)
#define CAN_FS1R REG32(CAN1_BASE + 0x20Cu)
#define CAN_FFA1R REG32(CAN1_BASE + 0x214u)
#define CAN_FA1R REG32(CAN1_BASE + 0x21Cu)
#define CAN_FR1(n) REG32(CAN1_BASE + 0x240u + 8u * (uint32_t)(n))
#define CAN_FR2(n) REG32(CAN1_BASE + 0x244u + 8u * (uint32_t)(n))
#define CAN_MCR_INRQ (1u << 0)
#define CAN_MCR_SLEEP (1u << 1)
#define CAN_MCR_TXFP (1u << 2)  /* transmit in request order */
#define CAN_MCR_ABOM (1u << 6)  /* automatic bus-off recovery */
#define CAN_MSR_INAK (1u << 0)
#define CAN_MSR_SLAK (1u << 1)
#define CAN_TSR_TME_ALL (7u << 26) /* TME0..TME2 */
#define CAN_TSR_CODE_POS 24u
#define CAN_TSR_RQCP_ALL ((1u << 0) | (1u << 8) | (1u << 16)) /* RQCP0..RQCP2, rc_w1 */
#define CAN_RF0R_FMP0_MASK 3u
#define CAN_IER_TMEIE (1u << 0)
#define CAN_IER_FMPIE0 (1u << 1)
#define CAN_IER_FOVIE0 (1u << 3)
#define CAN_IER_FMPIE1 (1u << 4)
#define CAN_IER_FOVIE1 (1u << 6)
#define CAN_RF0R_FOVR0 (1u << 4)
#define CAN_RF0R_RFOM0 (1u << 5)
#define CAN_RF1R_FMP1_MASK 3u
#define CAN_RF1R_FOVR1 (1u << 4)
#define CAN_RF1R_RFOM1 (1u << 5)
#define CAN_TIR_TXRQ (1u << 0)
#define CAN_IR_RTR (1u << 1)
#define CAN_IR_IDE (1u << 2)
#define CAN_IR_STID_POS 21u
#define CAN_IR_EXID_POS 3u
#define CAN_FMR_FINIT (1u << 0)
#define CAN_BTR_TS1_POS 16u
#define CAN_BTR_TS2_POS 20u
#define CAN_BTR_SJW_POS 24u

/* ---- Cortex-M4 core (PM0214 4.3-4.6) ------------------------------------------------- */
#define SCB_VTOR REG32(0xE000ED08u)
#define SCB_AIRCR REG32(0xE000ED0Cu)
#define SCB_CPACR REG32(0xE000ED88u)
#define SCB_AIRCR_VECTKEY (0x05FAu << 16)
#define SCB_AIRCR_SYSRESETREQ (1u << 2)
#define SCB_CPACR_CP10_CP11_FULL (0xFu << 20)
#define SYST_CSR REG32(0xE000E010u)
#define SYST_RVR REG32(0xE000E014u)
#define SYST_CVR REG32(0xE000E018u)
#define SYST_CSR_ENABLE (1u << 0)
#define SYST_CSR_TICKINT (1u << 1)
#define SYST_CSR_CLKSOURCE (1u << 2) /* processor clock */
#define NVIC_ISER(n) REG32(0xE000E100u + 4u * (uint32_t)(n))
#define NVIC_IPR(irq) REG8(0xE000E400u + (uint32_t)(irq))
#define DBGMCU_APB1_FZ REG32(0xE0042008u)
#define DBGMCU_IWDG_STOP (1u << 12)

/* IRQ numbers (RM0090 12.2, table 61) */
#define IRQ_CAN1_TX 19u
#define IRQ_CAN1_RX0 20u
#define IRQ_CAN1_RX1 21u
#define IRQ_USART1 37u

#endif
