/* ARM semihosting SYS_EXIT_EXTENDED (ARM IHI 0061, operation 0x20): ends a QEMU run with an
 * exit code.  Only in PIL builds (-DBUSR_SEMIHOSTING): on a board without a debugger the
 * bkpt instruction faults. */
#include "board.h"

#ifdef BUSR_SEMIHOSTING
void semihost_exit(int code)
{
    uint32_t block[2] = {0x20026u, (uint32_t)code}; /* ADP_Stopped_ApplicationExit, status */
    register uint32_t r0 __asm("r0") = 0x20u;
    register uint32_t *r1 __asm("r1") = block;
    __asm volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
    for (;;) {
    }
}
#else
void semihost_exit(int code)
{
    (void)code;
    for (;;) {
        __asm volatile("wfi");
    }
}
#endif
