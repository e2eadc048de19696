/* Board variant: STM32F407VG (LQFP100), e.g. the STM32F4-Discovery.  1 MiB flash, 128 KiB SRAM +
 * 64 KiB CCM, 8 MHz HSE.  The pins of the ZGT6 map (stm32f407zgt6.h): all of them are bonded out
 * on the LQFP100 too.  Build with -DBUSR_BOARD_STM32F407VG.
 *
 * Format (one pin a line, read by pil/boards.py):
 *   #define BOARD_PIN_<signal> GPIO<port>_BASE, <pin>u, <AF>u  <comment: what it connects to>
 */
#ifndef BUSR_BOARD_PINS_H
#define BUSR_BOARD_PINS_H

#define BOARD_NAME "STM32F407VG"
#define BOARD_PACKAGE "LQFP100"
#define BOARD_HSE_HZ 8000000u /* crystal */
#define BOARD_PLL_M 8u        /* HSE / M = 1 MHz PLL input (RM0090 6.3.2) */

#define BOARD_PIN_USART1_TX GPIOA_BASE, 9u, 7u    /* PA9  USART1_TX: to the Jetson's UART RX */
#define BOARD_PIN_USART1_RX GPIOA_BASE, 10u, 7u   /* PA10 USART1_RX: from the Jetson's UART TX */
#define BOARD_PIN_CAN1_RX GPIOB_BASE, 8u, 9u      /* PB8  CAN1_RX: CAN transceiver RXD */
#define BOARD_PIN_CAN1_TX GPIOB_BASE, 9u, 9u      /* PB9  CAN1_TX: CAN transceiver TXD */
#define BOARD_PIN_THRUSTER1 GPIOC_BASE, 6u, 2u    /* PC6  TIM3_CH1: ESC of thruster 1 */
#define BOARD_PIN_THRUSTER2 GPIOC_BASE, 7u, 2u    /* PC7  TIM3_CH2: ESC of thruster 2 */
#define BOARD_PIN_THRUSTER3 GPIOC_BASE, 8u, 2u    /* PC8  TIM3_CH3: ESC of thruster 3 */
#define BOARD_PIN_THRUSTER4 GPIOC_BASE, 9u, 2u    /* PC9  TIM3_CH4: ESC of thruster 4 */
#define BOARD_PIN_SERVO1 GPIOD_BASE, 12u, 2u      /* PD12 TIM4_CH1: servo 1 */
#define BOARD_PIN_SERVO2 GPIOD_BASE, 13u, 2u      /* PD13 TIM4_CH2: servo 2 */
#define BOARD_PIN_SERVO3 GPIOD_BASE, 14u, 2u      /* PD14 TIM4_CH3: servo 3 */
#define BOARD_PIN_SERVO4 GPIOD_BASE, 15u, 2u      /* PD15 TIM4_CH4: servo 4 */

#endif
