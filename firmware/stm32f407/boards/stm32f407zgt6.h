/* Board: STM32F407ZGT6 (LQFP144), the MCU of the paper's robots.  1 MiB flash, 128 KiB SRAM +
 * 64 KiB CCM, 8 MHz HSE crystal.
 *
 * Every pin the firmware drives is defined here and nowhere else (the drivers take these
 * macros; an exported project's README lists this table).  The paper does not publish its
 * robot's wiring: this map uses USART1, CAN1, TIM3 and TIM4 on pins that the LQFP144 and the
 * LQFP100 (STM32F407VG) both bond out; edit the right-hand columns for your PCB.  Alternate
 * functions: DS8626 table 9.
 *
 * Format (one pin a line, read by pil/boards.py):
 *   #define BOARD_PIN_<signal> GPIO<port>_BASE, <pin>u, <AF>u  <comment: what it connects to>
 */
#ifndef BUSR_BOARD_PINS_H
#define BUSR_BOARD_PINS_H

#define BOARD_NAME "STM32F407ZGT6"
#define BOARD_PACKAGE "LQFP144"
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
