/* Vector table (PM0214 2.3.4; IRQ positions: RM0090 12.2, table 61) and fault handling.
 * Every fault puts the actuators in the safe state first, then waits for the watchdog. */
#include <stdint.h>

#include "board.h"

extern uint32_t _estack;
void Reset_Handler(void);
void USART1_IRQHandler(void);
void CAN1_TX_IRQHandler(void);
void CAN1_RX0_IRQHandler(void);
void CAN1_RX1_IRQHandler(void);
void SysTick_Handler(void);

#define N_IRQ 82u

static void fault_handler(void)
{
    safe_state_enter(SAFE_FAULT);
    for (;;) {
        /* wait for the independent watchdog to reset the MCU */
    }
}

void Default_Handler(void) { fault_handler(); }
void HardFault_Handler(void) { fault_handler(); }
void NMI_Handler(void) __attribute__((weak, alias("Default_Handler")));
void MemManage_Handler(void) __attribute__((weak, alias("HardFault_Handler")));
void BusFault_Handler(void) __attribute__((weak, alias("HardFault_Handler")));
void UsageFault_Handler(void) __attribute__((weak, alias("HardFault_Handler")));

typedef void (*vector_t)(void);
#define D Default_Handler

__attribute__((section(".isr_vector"), used)) static const vector_t vector_table[16u + N_IRQ] = {
    (vector_t)(uintptr_t)&_estack,
    Reset_Handler,
    NMI_Handler,
    HardFault_Handler,
    MemManage_Handler,
    BusFault_Handler,
    UsageFault_Handler,
    0,
    0,
    0,
    0,
    Default_Handler /* SVCall */,
    Default_Handler /* DebugMonitor */,
    0,
    Default_Handler /* PendSV */,
    SysTick_Handler,
    /* IRQ  0 */ D, D, D, D, D, D,
    /* IRQ  6 */ D, D, D, D, D, D,
    /* IRQ 12 */ D, D, D, D, D, D,
    /* IRQ 18 */ D, CAN1_TX_IRQHandler, CAN1_RX0_IRQHandler, CAN1_RX1_IRQHandler, D, D,
    /* IRQ 24 */ D, D, D, D, D, D,
    /* IRQ 30 */ D, D, D, D, D, D,
    /* IRQ 36 */ D, USART1_IRQHandler, D, D, D, D,
    /* IRQ 42 */ D, D, D, D, D, D,
    /* IRQ 48 */ D, D, D, D, D, D,
    /* IRQ 54 */ D, D, D, D, D, D,
    /* IRQ 60 */ D, D, D, D, D, D,
    /* IRQ 66 */ D, D, D, D, D, D,
    /* IRQ 72 */ D, D, D, D, D, D,
    /* IRQ 78 */ D, D, D, D,
};
