/* Board variant: QEMU's netduinoplus2 machine, the PIL target: an STM32F405RG (LQFP64, the same
 * Cortex-M4F core, 1 MiB flash, 128 KiB SRAM + 64 KiB CCM) with the Netduino Plus 2's 25 MHz
 * crystal.  The LQFP64 has no PD12..PD15, so the servos move to TIM4 on PB6..PB9 and CAN1 to
 * PA11/PA12.  QEMU models neither GPIO nor RCC: any map runs there; this one is what the package
 * could carry.  Build with -DBUSR_BOARD_NETDUINOPLUS2.
 *
 * Format (one pin a line, read by pil/boards.py):
 *   #define BOARD_PIN_<signal> GPIO<port>_BASE, <pin>u, <AF>u  <comment: what it connects to>
 */
#ifndef BUSR_BOARD_PINS_H
#define BUSR_BOARD_PINS_H

#define BOARD_NAME "netduinoplus2 (STM32F405RG)"
#define BOARD_PACKAGE "LQFP64"
#define BOARD_HSE_HZ 25000000u /* crystal */
#define BOARD_PLL_M 25u        /* HSE / M = 1 MHz PLL input (RM0090 6.3.2) */

#define BOARD_PIN_USART1_TX GPIOA_BASE, 9u, 7u    /* PA9  USART1_TX: the PIL link (QEMU: a TCP socket) */
#define BOARD_PIN_USART1_RX GPIOA_BASE, 10u, 7u   /* PA10 USART1_RX: the PIL link */
#define BOARD_PIN_CAN1_RX GPIOA_BASE, 11u, 9u     /* PA11 CAN1_RX */
#define BOARD_PIN_CAN1_TX GPIOA_BASE, 12u, 9u     /* PA12 CAN1_TX */
#define BOARD_PIN_THRUSTER1 GPIOC_BASE, 6u, 2u    /* PC6  TIM3_CH1: thruster 1 */
#define BOARD_PIN_THRUSTER2 GPIOC_BASE, 7u, 2u    /* PC7  TIM3_CH2: thruster 2 */
#define BOARD_PIN_THRUSTER3 GPIOC_BASE, 8u, 2u    /* PC8  TIM3_CH3: thruster 3 */
#define BOARD_PIN_THRUSTER4 GPIOC_BASE, 9u, 2u    /* PC9  TIM3_CH4: thruster 4 */
#define BOARD_PIN_SERVO1 GPIOB_BASE, 6u, 2u       /* PB6  TIM4_CH1: servo 1 */
#define BOARD_PIN_SERVO2 GPIOB_BASE, 7u, 2u       /* PB7  TIM4_CH2: servo 2 */
#define BOARD_PIN_SERVO3 GPIOB_BASE, 8u, 2u       /* PB8  TIM4_CH3: servo 3 */
#define BOARD_PIN_SERVO4 GPIOB_BASE, 9u, 2u       /* PB9  TIM4_CH4: servo 4 */

#endif
