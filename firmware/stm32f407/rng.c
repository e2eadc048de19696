/* The session nonce of the authenticated command mode: the hardware RNG (RM0090 24), with its
 * error checks (clock and seed errors, a value equal to the previous one: 24.3.1 asks for that
 * continuous test), every wait bounded.
 *
 * QEMU 7.2's netduinoplus2 does not model the RNG (the block reads as zero: DRDY never comes), nor
 * does any board whose RNG fails; then main.c derives the nonce from what varies from boot to boot
 * (rng_weak_seed: SysTick phase samples while it spins, a counter kept in RAM across resets) mixed
 * through the CMAC with the robot's key, and reports it as weak (SEC_STATUS flag WEAK_NONCE): the
 * host is told that replay protection across boots then rests on those, not on the RNG. */
#include "board.h"

#define RNG_SPINS 16384u /* a generous bound: DRDY comes within 40 RNG clocks (RM0090 24.3.1), about 1 us */

static uint32_t previous;
static uint32_t have_previous;

int rng_read(uint32_t *out)
{
    RCC_AHB2ENR |= RCC_AHB2ENR_RNGEN;
    RNG_CR |= RNG_CR_RNGEN;
    for (unsigned tries = 0; tries < 2u; tries++) { /* the first value only seeds the check */
        uint32_t spins = 0;
        while ((RNG_SR & RNG_SR_DRDY) == 0u) {
            if ((RNG_SR & (RNG_SR_CECS | RNG_SR_SECS)) != 0u || ++spins > RNG_SPINS) {
                RNG_SR = 0u; /* clear CEIS / SEIS */
                return -1;
            }
        }
        uint32_t v = RNG_DR;
        if (have_previous && v == previous) {
            return -1; /* continuous test failed */
        }
        previous = v;
        have_previous = 1u;
    }
    *out = previous;
    return 0;
}

/* a word that survives a reset (not a power cycle): the linker's .noinit section */
__attribute__((section(".noinit"))) static uint32_t boots;

void rng_weak_seed(uint8_t out[16])
{
    uint32_t w[4] = {++boots, 0u, 0u, 0u};
    for (unsigned i = 0; i < 64u; i++) { /* the SysTick phase while the loop waits */
        w[2 + (i & 1u)] = (w[2 + (i & 1u)] << 5 | w[2 + (i & 1u)] >> 27) ^ SYST_CVR;
        for (volatile unsigned spin = 0; spin < 31u * (i + 1u); spin++) {
        }
    }
    for (unsigned i = 0; i < 16u; i++) {
        out[i] = (uint8_t)(w[i / 4u] >> (8u * (i % 4u)));
    }
}
