/* The boot counter of the session nonce: a number that grows on every boot, kept across resets
 * and power cycles, in an append-only log of 32-bit words in flash sectors 10 and 11 (0x080C0000
 * and 0x080E0000, 128 KiB each, outside the image: the linker script stops the code below them).
 *
 * Why flash: the RTC backup registers and the backup SRAM keep their content across a power
 * cycle only with a battery on VBAT, which the paper's robots do not have, so a power cycle would
 * reset them and the counter with them.  Flash keeps it without power; its limit is endurance
 * (10 000 erase cycles per sector, DS8626 table 41): every boot programs one word (a 32-bit word
 * is programmed once, 1 -> 0 bits only, without erase), a sector holds 32 768 boots, so a sector
 * is erased once per 32 768 boots and the two sectors last 2 x 10 000 x 32 768 = 6.5e8 boots.
 *
 * The log: each programmed word holds the boot count it was written for; the count of this boot
 * is the largest word in both sectors + 1 (a word cut by a power failure reads as some other
 * value: the count can jump forward, never back).  When the sector holding the largest word is
 * full, the other one is erased and the new count goes into its first word: the old sector keeps
 * the largest value until the new one holds a larger, so a power failure during the erase (up to
 * 4 s, RM0090 3.6.3) loses nothing.  Programming stalls the CPU (one flash bank), so this runs at
 * boot, before the watchdog and the interrupts start.  Every wait is bounded; the count is
 * accepted only if it reads back, so a flash that cannot be written (an emulator, a protected
 * part) reports failure and the caller treats the count as unknown. */
#include "board.h"

#define SECTOR_WORDS (128u * 1024u / 4u)
#define ERASED 0xFFFFFFFFu
#define FLASH_SPINS 40000000u /* > the 4 s worst-case sector erase at 168 MHz */

static volatile uint32_t *const sector[2] = {(volatile uint32_t *)0x080C0000u, (volatile uint32_t *)0x080E0000u};
static const uint32_t sector_number[2] = {10u, 11u};

static int flash_wait(void)
{
    for (uint32_t i = 0; i < FLASH_SPINS; i++) {
        if ((FLASH_SR & FLASH_SR_BSY) == 0u) {
            return (FLASH_SR & FLASH_SR_ERRORS) != 0u ? -1 : 0;
        }
    }
    return -1;
}

static void flash_unlock(void)
{
    if (FLASH_CR & FLASH_CR_LOCK) {
        FLASH_KEYR = FLASH_KEY1;
        FLASH_KEYR = FLASH_KEY2;
    }
    FLASH_SR = FLASH_SR_ERRORS; /* clear earlier errors (rc_w1) */
}

static void flash_done(void)
{
    FLASH_CR = FLASH_CR_LOCK;
    /* the data cache may hold the old words (RM0090 3.5.2): reset it */
    FLASH_ACR &= ~FLASH_ACR_DCEN;
    FLASH_ACR |= FLASH_ACR_DCRST;
    FLASH_ACR &= ~FLASH_ACR_DCRST;
    FLASH_ACR |= FLASH_ACR_DCEN;
}

static int erase(unsigned s)
{
    if (flash_wait() != 0) {
        return -1;
    }
    FLASH_CR = FLASH_CR_PSIZE_X32 | FLASH_CR_SER | (sector_number[s] << FLASH_CR_SNB_POS);
    FLASH_CR |= FLASH_CR_STRT;
    return flash_wait();
}

static int program(volatile uint32_t *word, uint32_t value)
{
    if (flash_wait() != 0) {
        return -1;
    }
    FLASH_CR = FLASH_CR_PSIZE_X32 | FLASH_CR_PG;
    *word = value;
    return flash_wait();
}

/* the first erased word of a sector (SECTOR_WORDS if full) and its largest programmed word */
static uint32_t scan(unsigned s, uint32_t *largest, int *any)
{
    uint32_t first = SECTOR_WORDS;
    for (uint32_t i = SECTOR_WORDS; i-- > 0u;) {
        uint32_t w = sector[s][i];
        if (w == ERASED) {
            first = i;
        } else {
            *any = 1;
            if (w > *largest) {
                *largest = w;
            }
        }
    }
    return first;
}

int bootlog_next(uint32_t *count)
{
    uint32_t largest[2] = {0u, 0u};
    int any[2] = {0, 0};
    uint32_t first[2] = {scan(0u, &largest[0], &any[0]), scan(1u, &largest[1], &any[1])};
    unsigned s = (any[1] && (!any[0] || largest[1] > largest[0])) ? 1u : 0u; /* the newer sector */
    uint32_t next = (any[0] || any[1]) ? largest[s] + 1u : 1u;
    if (next == ERASED) {
        return -1; /* 2^32 - 1 boots: the log is used up */
    }
    flash_unlock();
    int ok;
    volatile uint32_t *word;
    if (first[s] < SECTOR_WORDS) {
        word = &sector[s][first[s]]; /* append after the last programmed word */
        ok = program(word, next) == 0;
    } else {
        unsigned other = 1u - s; /* full: start the other sector */
        word = &sector[other][0];
        ok = erase(other) == 0 && program(word, next) == 0;
    }
    flash_done();
    if (!ok || *word != next) {
        return -1; /* not kept: the count would come back on the next boot */
    }
    *count = next;
    return 0;
}
