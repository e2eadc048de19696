/* bxCAN1 on BOARD_PIN_CAN1_RX / _TX (PB8 / PB9 on the ZGT6), classic CAN 2.0 (RM0090 32).  Bit timing for 42 MHz APB1:
 * prescaler 42 MHz / (bitrate * 14 tq), 1 + 11 + 2 tq, sample point 85.7 %.  One filter bank
 * in mask mode accepts every frame into FIFO 0; the protocol receiver does the filtering.
 * FIFO 0 pending interrupt -> a ring buffer drained by the control loop. */
#include "board.h"

#define TQ_PER_BIT 14u
#define TS1 11u
#define TS2 2u
#define SPINS 200000u
#define RX_RING 16u /* power of two */

static can_frame_t rx_ring[RX_RING];
static volatile uint32_t rx_head;
static volatile uint32_t rx_tail;
static volatile uint32_t rx_dropped;

static int wait_msr(uint32_t mask, uint32_t value)
{
    for (uint32_t i = 0; i < SPINS; i++) {
        if ((CAN_MSR & mask) == value) {
            return 0;
        }
    }
    return -1;
}

int bxcan_init(uint32_t pclk1_hz, uint32_t bitrate)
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

    /* filter bank 0: 32-bit mask mode, mask 0 (accept all), FIFO 0 (RM0090 32.7.4) */
    CAN_FMR |= CAN_FMR_FINIT;
    CAN_FA1R &= ~1u;
    CAN_FS1R |= 1u;
    CAN_FM1R &= ~1u;
    CAN_FFA1R &= ~1u;
    CAN_FR1(0) = 0;
    CAN_FR2(0) = 0;
    CAN_FA1R |= 1u;
    CAN_FMR &= ~CAN_FMR_FINIT;

    rx_head = rx_tail = 0;
    CAN_IER = CAN_IER_FMPIE0;
    CAN_MCR &= ~CAN_MCR_INRQ;
    if (wait_msr(CAN_MSR_INAK, 0) != 0) {
        return -1;
    }
    nvic_enable(IRQ_CAN1_RX0, 3u);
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

int bxcan_send(const can_frame_t *f)
{
    uint32_t tsr = CAN_TSR;
    if (!(tsr & CAN_TSR_TME_ALL)) { /* no empty mailbox */
        return -1;
    }
    unsigned m = (tsr >> CAN_TSR_CODE_POS) & 3u; /* next empty mailbox */
    uint32_t tir = f->extended ? ((f->id << CAN_IR_EXID_POS) | CAN_IR_IDE) : (f->id << CAN_IR_STID_POS);
    uint8_t pad[8] = {0};
    for (unsigned i = 0; i < f->len && i < 8u; i++) {
        pad[i] = f->data[i];
    }
    CAN_TDTR(m) = f->len & 0xFu;
    CAN_TDLR(m) = le32(&pad[0]);
    CAN_TDHR(m) = le32(&pad[4]);
    CAN_TIR(m) = tir | CAN_TIR_TXRQ;
    return 0;
}

void CAN1_RX0_IRQHandler(void)
{
    while (CAN_RF0R & CAN_RF0R_FMP0_MASK) {
        uint32_t rir = CAN_RI0R;
        uint32_t head = rx_head;
        if (head - rx_tail < RX_RING && !(rir & CAN_IR_RTR)) {
            can_frame_t *f = &rx_ring[head & (RX_RING - 1u)];
            f->extended = (rir & CAN_IR_IDE) ? 1u : 0u;
            f->id = f->extended ? (rir >> CAN_IR_EXID_POS) : (rir >> CAN_IR_STID_POS);
            f->len = (uint8_t)(CAN_RDT0R & 0xFu);
            if (f->len > 8u) {
                f->len = 8u;
            }
            store_le32(CAN_RDL0R, &f->data[0]);
            store_le32(CAN_RDH0R, &f->data[4]);
            rx_head = head + 1u;
        } else {
            rx_dropped++;
        }
        CAN_RF0R |= CAN_RF0R_RFOM0; /* release the FIFO output mailbox */
    }
    if (CAN_RF0R & CAN_RF0R_FOVR0) {
        rx_dropped++;
        CAN_RF0R = CAN_RF0R_FOVR0; /* rc_w1 */
    }
}

int bxcan_receive(can_frame_t *f)
{
    uint32_t tail = rx_tail;
    if (tail == rx_head) {
        return 0;
    }
    *f = rx_ring[tail & (RX_RING - 1u)];
    rx_tail = tail + 1u;
    return 1;
}

uint32_t bxcan_dropped(void) { return rx_dropped; }
