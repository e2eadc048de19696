/* The CAN receive path of the command node, independent of the hardware: the acceptance filter
 * table (bxCAN filter banks, RM0090 32.7.4), the STOP fast path of the e-stop FIFO's interrupt,
 * and the command ring the 50 Hz loop drains.  bxcan.c calls it from the two receive interrupts;
 * the bus model (bus/rx_model.py) runs the same code on the host.
 *
 * Filters: bank 0 holds the node's four command ids (THRUST_CMD, SERVO_CMD, AUTH_CMD, AUTH_SYNC)
 * and routes them to FIFO 0; bank 1 holds its ESTOP id and the broadcast ESTOP (0x010) and routes
 * them to FIFO 1.  Both banks are in 16-bit identifier-list mode: a frame is kept only if its
 * standard id is one of the entries, so other robots' traffic never reaches the software.
 *
 * FIFO 1 (e-stop ids): a valid STOP (id, length, E2E CRC, range, action STOP) sets the STOP slot
 * and returns 1: the caller drives the outputs to the safe state at once.  The main loop passes
 * the latest STOP to the receiver before any queued frame (can_rx_take_stop), and e-stop frames
 * that arrived before that STOP are skipped (it supersedes them), so the latch ends as in arrival
 * order.  Every other e-stop frame (a RESET, a damaged frame) goes into the ring.
 *
 * The ring (CAN_RX_RING entries): a frame takes at least 47 bit times on the wire (0 data bytes,
 * no stuff bit, 3-bit intermission), 94 us at 500 kbit/s, so the bus carries at most 213 frames
 * in one 20 ms control period, even if every one of them passed the filters.  256 entries hold
 * all of them and 4 ms of loop lateness more (24 ms of back-to-back minimal frames, 56 ms of the
 * protocol's 8-byte frames); the node's own traffic is 3 frames per period (4 with an AUTH_SYNC).
 * A frame that finds the ring full is counted (overflow), as is a hardware FIFO overrun. */
#ifndef BUSR_CAN_RX_PATH_H
#define BUSR_CAN_RX_PATH_H

#include <stddef.h>
#include <stdint.h>

#define CAN_RX_RING 256u   /* power of two; see above for the worst case it holds */
#define CAN_RX_BANKS 2u    /* filter banks used: commands (FIFO 0), e-stops (FIFO 1) */
#define CAN_RX_FIFO_CMD 0u
#define CAN_RX_FIFO_ESTOP 1u

typedef struct {
    uint32_t id; /* 11-bit identifier */
    uint8_t len; /* 0..8 */
    uint8_t data[8];
} can_rx_frame_t;

/* One filter bank as written to the registers: CAN_FiR1, CAN_FiR2, and its bits of CAN_FM1R
 * (1: identifier list), CAN_FS1R (1: one 32-bit filter, 0: two 16-bit ones), CAN_FFA1R (FIFO). */
typedef struct {
    uint32_t fr1;
    uint32_t fr2;
    uint8_t list_mode;
    uint8_t scale32;
    uint8_t fifo;
} can_rx_bank_t;

typedef struct {
    uint8_t robot;
    can_rx_frame_t ring[CAN_RX_RING];
    volatile uint32_t head;       /* written by the FIFO interrupts */
    volatile uint32_t tail;       /* written by the main loop */
    volatile uint32_t overflow;   /* frames lost: ring full or hardware FIFO overrun (saturating) */
    uint32_t overflow_seen;       /* overflow at the last can_rx_overflowed call */
    volatile uint8_t stop_pending; /* a STOP the receiver has not seen yet */
    can_rx_frame_t stop;          /* the latest STOP */
    volatile uint32_t stop_seq;   /* ring position when it arrived: e-stop frames before it are superseded */
    uint32_t skip_before;         /* main loop: skip e-stop frames queued before this position */
    volatile uint32_t stops;      /* STOPs latched by the fast path (saturating) */
} can_rx_path_t;

void can_rx_path_init(can_rx_path_t *p, uint8_t robot);
/* The filter banks of a robot (CAN_RX_BANKS of them), from the generated ids. */
void can_rx_filter_banks(uint8_t robot, can_rx_bank_t banks[CAN_RX_BANKS]);
/* What the bxCAN does with a standard data frame under these banks: 1 and its FIFO if a filter
 * matches (RM0090 32.7.4, list and mask modes, 16- and 32-bit scale), else 0. */
int can_rx_filter_match(const can_rx_bank_t *banks, size_t n, uint32_t std_id, unsigned *fifo);
/* 1 if the frame is a valid STOP for this robot (its ESTOP id or the broadcast one). */
int can_rx_is_stop(uint8_t robot, uint32_t id, const uint8_t *data, size_t len);

/* ---- interrupt side ---- */
/* A frame from FIFO 0 into the ring; 0, or -1 if the ring was full (counted). */
int can_rx_isr_command(can_rx_path_t *p, uint32_t id, const uint8_t *data, size_t len);
/* A frame from FIFO 1: 1 if it is a valid STOP (drive the outputs safe now), else 0 (queued). */
int can_rx_isr_estop(can_rx_path_t *p, uint32_t id, const uint8_t *data, size_t len);
/* A hardware FIFO overrun (FOVRx): one frame lost. */
void can_rx_fifo_overrun(can_rx_path_t *p);

/* ---- main loop side ---- */
/* The pending STOP (call with the FIFO 1 interrupt masked): 1 and the frame, or 0. */
int can_rx_take_stop(can_rx_path_t *p, can_rx_frame_t *out);
/* The next queued frame to hand to the receiver: 1 and the frame, or 0 when the ring is empty.
 * E-stop frames superseded by a STOP already taken are skipped. */
int can_rx_pop(can_rx_path_t *p, can_rx_frame_t *out);
/* 1 if a frame was lost since the previous call (the STATUS fault bit RX_OVERFLOW). */
int can_rx_overflowed(can_rx_path_t *p);

#endif
