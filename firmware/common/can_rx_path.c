/* The hardware-independent CAN receive path (can_rx_path.h). */
#include "can_rx_path.h"

#include "busr_protocol.h"

#define SAT_INC(x) ((x) = (x) + ((x) != UINT32_MAX ? 1u : 0u))

/* A 16-bit filter entry of a standard data frame: STID[10:0] at 15:5, RTR 4, IDE 3 (RM0090 fig. 341). */
static uint32_t entry16(uint32_t id) { return (id & 0x7FFu) << 5; }

void can_rx_path_init(can_rx_path_t *p, uint8_t robot)
{
    p->robot = robot;
    p->head = p->tail = 0u;
    p->overflow = p->overflow_seen = 0u;
    p->stop_pending = 0u;
    p->stop_seq = p->skip_before = 0u;
    p->stops = 0u;
}

void can_rx_filter_banks(uint8_t robot, can_rx_bank_t banks[CAN_RX_BANKS])
{
    uint32_t stop_own = busr_estop_can_id(robot);
    uint32_t stop_all = busr_estop_can_id(BUSR_BROADCAST);
    banks[0].fr1 = entry16(busr_thrust_cmd_can_id(robot)) | entry16(busr_servo_cmd_can_id(robot)) << 16;
    banks[0].fr2 = entry16(busr_auth_cmd_can_id(robot)) | entry16(busr_auth_sync_can_id(robot)) << 16;
    banks[0].fifo = CAN_RX_FIFO_CMD;
    banks[1].fr1 = entry16(stop_own) | entry16(stop_all) << 16;
    banks[1].fr2 = banks[1].fr1; /* two ids fill the four entries */
    banks[1].fifo = CAN_RX_FIFO_ESTOP;
    for (unsigned i = 0; i < CAN_RX_BANKS; i++) {
        banks[i].list_mode = 1u;
        banks[i].scale32 = 0u;
    }
}

static int match16(uint32_t a, uint32_t b, int list, uint32_t frame)
{
    if (list) {
        return (frame == (a & 0xFFFFu)) || (frame == (b & 0xFFFFu));
    }
    return ((frame ^ a) & b & 0xFFFFu) == 0u; /* a: id, b: mask */
}

int can_rx_filter_match(const can_rx_bank_t *banks, size_t n, uint32_t std_id, unsigned *fifo)
{
    uint32_t e16 = entry16(std_id);
    uint32_t e32 = (std_id & 0x7FFu) << 21; /* 32-bit: STID at 31:21, EXID 20:3, IDE 2, RTR 1 */
    for (size_t i = 0; i < n; i++) {
        const can_rx_bank_t *b = &banks[i];
        int hit;
        if (b->scale32) {
            hit = b->list_mode ? (e32 == b->fr1 || e32 == b->fr2) : ((e32 ^ b->fr1) & b->fr2) == 0u;
        } else if (b->list_mode) {
            hit = match16(b->fr1, b->fr1 >> 16, 1, e16) || match16(b->fr2, b->fr2 >> 16, 1, e16);
        } else { /* mask mode: FiR1 and FiR2 each hold (mask << 16 | id) */
            hit = match16(b->fr1, b->fr1 >> 16, 0, e16) || match16(b->fr2, b->fr2 >> 16, 0, e16);
        }
        if (hit) {
            *fifo = b->fifo;
            return 1;
        }
    }
    return 0;
}

int can_rx_is_stop(uint8_t robot, uint32_t id, const uint8_t *data, size_t len)
{
    if (id != busr_estop_can_id(robot) && id != busr_estop_can_id(BUSR_BROADCAST)) {
        return 0;
    }
    if (len != BUSR_DLC || data[0] != busr_e2e_crc(id, data) || !busr_estop_in_range(data)) {
        return 0;
    }
    busr_estop_raw_t raw;
    busr_estop_unpack(data, &raw);
    return raw.action == BUSR_ESTOP_STOP;
}

static void copy_frame(can_rx_frame_t *f, uint32_t id, const uint8_t *data, size_t len)
{
    f->id = id;
    f->len = (uint8_t)(len < 8u ? len : 8u);
    for (unsigned i = 0; i < 8u; i++) {
        f->data[i] = i < f->len ? data[i] : 0u;
    }
}

int can_rx_isr_command(can_rx_path_t *p, uint32_t id, const uint8_t *data, size_t len)
{
    uint32_t head = p->head;
    if (head - p->tail >= CAN_RX_RING) {
        SAT_INC(p->overflow);
        return -1;
    }
    copy_frame(&p->ring[head & (CAN_RX_RING - 1u)], id, data, len);
    p->head = head + 1u; /* after the entry: the main loop reads only complete entries */
    return 0;
}

int can_rx_isr_estop(can_rx_path_t *p, uint32_t id, const uint8_t *data, size_t len)
{
    if (!can_rx_is_stop(p->robot, id, data, len)) {
        (void)can_rx_isr_command(p, id, data, len);
        return 0;
    }
    copy_frame(&p->stop, id, data, len);
    p->stop_seq = p->head;
    p->stop_pending = 1u;
    SAT_INC(p->stops);
    return 1;
}

void can_rx_fifo_overrun(can_rx_path_t *p) { SAT_INC(p->overflow); }

int can_rx_take_stop(can_rx_path_t *p, can_rx_frame_t *out)
{
    if (!p->stop_pending) {
        return 0;
    }
    *out = p->stop;
    p->skip_before = p->stop_seq;
    p->stop_pending = 0u;
    return 1;
}

static int is_estop_id(const can_rx_path_t *p, uint32_t id)
{
    return id == busr_estop_can_id(p->robot) || id == busr_estop_can_id(BUSR_BROADCAST);
}

int can_rx_pop(can_rx_path_t *p, can_rx_frame_t *out)
{
    for (;;) {
        uint32_t tail = p->tail;
        if (tail == p->head) {
            return 0;
        }
        *out = p->ring[tail & (CAN_RX_RING - 1u)];
        p->tail = tail + 1u;
        int superseded = (int32_t)(p->skip_before - tail) > 0 && is_estop_id(p, out->id);
        if (!superseded) {
            return 1;
        }
    }
}

int can_rx_overflowed(can_rx_path_t *p)
{
    uint32_t now = p->overflow;
    int lost = now != p->overflow_seen;
    p->overflow_seen = now;
    return lost;
}
