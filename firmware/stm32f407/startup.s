/* Reset entry of the STM32F407 firmware.
 *
 * The FPU is enabled first (CPACR CP10/CP11 full access, PM0214 4.6.1), then dsb/isb, before
 * any compiled code runs: GCC may use FPU registers even in integer code.  Then .data is
 * copied from flash, .bss is zeroed, and main() is called.  Written in assembly so that no
 * compiler-generated code precedes the FPU enable.
 */
    .syntax unified
    .cpu cortex-m4
    .fpu fpv4-sp-d16
    .thumb

    .section .text.Reset_Handler, "ax", %progbits
    .global Reset_Handler
    .type Reset_Handler, %function
Reset_Handler:
    ldr r0, =0xE000ED88          /* SCB->CPACR */
    ldr r1, [r0]
    orr r1, r1, #(0xF << 20)     /* CP10, CP11: full access */
    str r1, [r0]
    dsb
    isb

    ldr r0, =_sidata             /* .data: flash image -> SRAM */
    ldr r1, =_sdata
    ldr r2, =_edata
1:  cmp r1, r2
    bhs 2f
    ldr r3, [r0], #4
    str r3, [r1], #4
    b 1b
2:  ldr r1, =_sbss               /* .bss: zero */
    ldr r2, =_ebss
    movs r3, #0
3:  cmp r1, r2
    bhs 4f
    str r3, [r1], #4
    b 3b
4:  bl main
5:  b 5b                         /* main does not return */
    .size Reset_Handler, . - Reset_Handler
