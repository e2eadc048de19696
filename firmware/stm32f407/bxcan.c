/* bxCAN1 on BOARD_PIN_CAN1_RX / _TX (PB8 / PB9 on the ZGT6), classic CAN 2.0 (RM0090 32).  Bit timing for 42 MHz APB1:
 * prescaler 42 MHz / (bitrate * 14 tq), 1 + 11 + 2 tq, sample point 85.7 %.
 *
 * Receive (can_rx_path.h): two filter banks in 16-bit identifier-list mode pass only the node's
 * command ids (FIFO 0) and its e-stop ids, own and broadcast (FIFO 1); everything else on the bus
 * is dropped by the hardware.  FIFO 1 has its own interrupt, above FIFO 0's and USART1's: a valid
 * STOP drives the outputs to the safe state inside it (safe_state_enter) and waits in the path's STOP slot
 * for the receiver; FIFO 0 frames go into the path's ring.  Each interrupt empties its 3-deep FIFO
 * (RM0090 32.7.5) and counts an overrun (FOVRx) as a lost frame.  Without a path (the PIL image)
 * no filter is active and nothing is received.
 *
 * Transmit: three hardware mailboxes sent in request order (TXFP), behind a software queue of
 * TX_QUEUE frames that the mailbox-empty interrupt refills them from: the status report is four
 * frames sent back to back (STATUS, SEC_STATUS, SEC_TICK, SEC_MAC), one more than the mailboxes,
 * and on a busy bus a mailbox may wait for arbitration for several frame times.  A frame is
 * refused (bxcan_send returns -1) only when the queue is full, i.e. the bus has not taken a frame
 * for TX_QUEUE + 3 sends. */
#include "board.h"

#define TQ_PER_BIT 14u
#define TS1 11u
#define TS2 2u
#define SPINS 200000u
#define PRIO_ESTOP 1u /* above USART1 (2) and the command FIFO (3) */
#define PRIO_CMD 3u
#define PRIO_TX 3u
#define TX_QUEUE 8u /* two status reports of 4 frames beyond the 3 mailboxes */

static can_rx_path_t *path;
static can_frame_t tx_queue[TX_QUEUE]; /* frames waiting for a mailbox, oldest at tx_head */
static unsigned tx_head;
static unsigned tx_count;

/* Interrupt masking that nests: the previous PRIMASK comes back. */
static inline uint32_t irq_save(void)
{
    uint32_t primask;
    __asm volatile("mrs %0, primask\n\tcpsid i" : "=r"(primask)::"memory");
    return primask;
}

static inline void irq_restore(uint32_t primask) { __asm volatile("msr primask, %0" ::"r"(primask) : "memory"); }

static int wait_msr(uint32_t mask, uint32_t value)
{
    for (uint32_t i = 0; i < SPINS; i++) {
        if ((CAN_MSR & mask) == value) {
            return 0;
        }
    }
    return -1;
}

/* the banks of can_rx_filter_banks into the filter registers (RM0090 32.7.4, 32.9.5) */
static void set_filters(uint8_t robot)
{
    can_rx_bank_t banks[CAN_RX_BANKS];
    can_rx_filter_banks(robot, banks);
    CAN_FMR |= CAN_FMR_FINIT;
    for (unsigned i = 0; i < CAN_RX_BANKS; i++) {
        uint32_t bit = 1u << i;
        CAN_FA1R &= ~bit;
        CAN_FS1R = banks[i].scale32 ? (CAN_FS1R | bit) : (CAN_FS1R & ~bit);
        CAN_FM1R = banks[i].list_mode ? (CAN_FM1R | bit) : (CAN_FM1R & ~bit);
        CAN_FFA1R = banks[i].fifo ? (CAN_FFA1R | bit) : (CAN_FFA1R & ~bit);
        CAN_FR1(i) = banks[i].fr1;
        CAN_FR2(i) = banks[i].fr2;
        CAN_FA1R |= bit;
    }
    CAN_FMR &= ~CAN_FMR_FINIT;
}

int bxcan_init(uint32_t pclk1_hz, uint32_t bitrate, can_rx_path_t *rx_path)
{
    RCC_APB1ENR |= RCC_APB1ENR_CAN1EN;
    gpio_set_af(BOARD_PIN_CAN1_RX, 1);
    gpio_set_af(BOARD_PIN_CAN1_TX, 0);

    CAN_MCR = (CAN_MCR & ~CAN_MCR_SLEEP) | CAN_MCR_INRQ; /* leave sleep, enter initialisation */
    if (wait_msr(CAN_MSR_INAK | CAN_MSR_SLAK, CAN_MSR_INAK) != 0) {
        return -1;
    }
    CAN_MCR = CAN_MCR_INRQ | CAN_MCR_ABOM | CAN_MCR_TXFP;
    uint32_t brp = pclk1_hz / (bitrate * TQ_PER_BIT);
    CAN_BTR = ((brp - 1u) & 0x3FFu) | ((TS1 - 1u) << CAN_BTR_TS1_POS) | ((TS2 - 1u) << CAN_BTR_TS2_POS) |
              (0u << CAN_BTR_SJW_POS);

    path = rx_path;
    tx_head = 0u;
    tx_count = 0u;
    CAN_IER = 0u; /* TMEIE only while frames wait (bxcan_send) */
    if (path != NULL) {
        set_filters(path->robot);
        CAN_IER = CAN_IER_FMPIE0 | CAN_IER_FOVIE0 | CAN_IER_FMPIE1 | CAN_IER_FOVIE1;
    }
    CAN_MCR &= ~CAN_MCR_INRQ;
    if (wait_msr(CAN_MSR_INAK, 0) != 0) {
        return -1;
    }
    if (path != NULL) {
        nvic_enable(IRQ_CAN1_RX1, PRIO_ESTOP);
        nvic_enable(IRQ_CAN1_RX0, PRIO_CMD);
    }
    nvic_enable(IRQ_CAN1_TX, PRIO_TX);
    return 0;
}

static uint32_t le32(const uint8_t *d)
{
    return (uint32_t)d[0] | ((uint32_t)d[1] << 8) | ((uint32_t)d[2] << 16) | ((uint32_t)d[3] << 24);
}

static void store_le32(uint32_t w, uint8_t *d)
{
    d[0] = (uint8_t)w;
    d[1] = (uint8_t)(w >> 8);
    d[2] = (uint8_t)(w >> 16);
    d[3] = (uint8_t)(w >> 24);
}

/* Loads f into the next empty mailbox; the caller checked that one is empty. */
static void load_mailbox(const can_frame_t *f)
{
    unsigned m = (CAN_TSR >> CAN_TSR_CODE_POS) & 3u; /* next empty mailbox */
    uint32_t tir = f->extended ? ((f->id << CAN_IR_EXID_POS) | CAN_IR_IDE) : (f->id << CAN_IR_STID_POS);
    uint8_t pad[8] = {0};
    for (unsigned i = 0; i < f->len && i < 8u; i++) {
        pad[i] = f->data[i];
    }
    CAN_TDTR(m) = f->len & 0xFu;
    CAN_TDLR(m) = le32(&pad[0]);
    CAN_TDHR(m) = le32(&pad[4]);
    CAN_TIR(m) = tir | CAN_TIR_TXRQ;
}

/* Queued frames into the empty mailboxes, in order; the interrupt off once none waits. */
static void tx_refill(void)
{
    while (tx_count > 0u && (CAN_TSR & CAN_TSR_TME_ALL)) {
        load_mailbox(&tx_queue[tx_head]);
        tx_head = (tx_head + 1u) % TX_QUEUE;
        tx_count--;
    }
    if (tx_count == 0u) {
        CAN_IER &= ~CAN_IER_TMEIE;
    }
}

int bxcan_send(const can_frame_t *f)
{
    int result = 0;
    uint32_t primask = irq_save();
    if (tx_count == 0u && (CAN_TSR & CAN_TSR_TME_ALL)) {
        load_mailbox(f);
    } else if (tx_count < TX_QUEUE) { /* behind the frames already waiting: request order kept */
        tx_queue[(tx_head + tx_count) % TX_QUEUE] = *f;
        tx_count++;
        CAN_IER |= CAN_IER_TMEIE;
    } else {
        result = -1; /* the bus took nothing for TX_QUEUE + 3 frames */
    }
    irq_restore(primask);
    return result;
}

void CAN1_TX_IRQHandler(void)
{
    CAN_TSR = CAN_TSR_RQCP_ALL; /* acknowledge the completed requests (the interrupt's source) */
    tx_refill();
}

/* The output mailbox of a FIFO: 1 and a standard data frame (id, length, bytes), or 0 for an
 * extended or remote frame (the list filters pass neither; kept as a guard). */
static int read_mailbox(uint32_t rir, uint32_t rdtr, uint32_t rdlr, uint32_t rdhr, uint32_t *id, uint8_t data[8],
                        size_t *len)
{
    if (rir & (CAN_IR_IDE | CAN_IR_RTR)) {
        return 0;
    }
    *id = rir >> CAN_IR_STID_POS;
    *len = rdtr & 0xFu;
    if (*len > 8u) {
        *len = 8u;
    }
    store_le32(rdlr, &data[0]);
    store_le32(rdhr, &data[4]);
    return 1;
}

void CAN1_RX0_IRQHandler(void)
{
    while (CAN_RF0R & CAN_RF0R_FMP0_MASK) {
        uint32_t id;
        uint8_t data[8];
        size_t len;
        if (read_mailbox(CAN_RI0R, CAN_RDT0R, CAN_RDL0R, CAN_RDH0R, &id, data, &len)) {
            (void)can_rx_isr_command(path, id, data, len);
        }
        CAN_RF0R = CAN_RF0R_RFOM0; /* release the output mailbox (FOVR0 is rc_w1: left alone) */
    }
    if (CAN_RF0R & CAN_RF0R_FOVR0) {
        can_rx_fifo_overrun(path);
        CAN_RF0R = CAN_RF0R_FOVR0;
    }
}

void CAN1_RX1_IRQHandler(void)
{
    while (CAN_RF1R & CAN_RF1R_FMP1_MASK) {
        uint32_t id;
        uint8_t data[8];
        size_t len;
        int got = read_mailbox(CAN_RI1R, CAN_RDT1R, CAN_RDL1R, CAN_RDH1R, &id, data, &len);
        CAN_RF1R = CAN_RF1R_RFOM1;
        if (got && can_rx_isr_estop(path, id, data, len)) {
            safe_state_enter(SAFE_ESTOP); /* the safe state now, not at the next loop period */
        }
    }
    if (CAN_RF1R & CAN_RF1R_FOVR1) {
        can_rx_fifo_overrun(path);
        CAN_RF1R = CAN_RF1R_FOVR1;
    }
}
