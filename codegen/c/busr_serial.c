/* Hand-written C, copied unchanged into every protocol build by codegen/protocol_gen.py (nothing in
 * it depends on busr/protocol/spec.py; its constants are the header's).  Edit it here:
 * codegen/c/busr_serial.c.
 *
 * COBS + CRC-16 framing of byte streams: frame = COBS(payload, CRC-16/CCITT-FALSE LE) + 0x00.
 * busr_frame_* frame any payload (the firmware's PIL and on-board links); busr_serial_* carry
 * the protocol's packets (CAN id LE + data) on top of them.  The deframers take one byte at a
 * time and resynchronise on every 0x00.  Mirrors busr/protocol/serial.py.
 */
#include "busr_protocol.h"

uint16_t busr_crc16_ccitt(const uint8_t *data, size_t len)
{
    uint16_t crc = 0xFFFFu;
    size_t i;
    unsigned b;
    for (i = 0u; i < len; i++) {
        crc = (uint16_t)(crc ^ (uint16_t)((uint16_t)data[i] << 8));
        for (b = 0u; b < 8u; b++) {
            crc = (crc & 0x8000u) != 0u ? (uint16_t)(((unsigned)crc << 1) ^ 0x1021u) : (uint16_t)((unsigned)crc << 1);
        }
    }
    return crc;
}

void busr_frame_rx_init(busr_frame_rx_t *rx, uint8_t *buf, size_t cap)
{
    unsigned i;
    rx->buf = buf;
    rx->cap = cap;
    rx->n = 0u;
    rx->min_len = 1u + BUSR_FRAME_CRC_BYTES;
    rx->max_len = cap;
    rx->overflow = 0u;
    for (i = 0u; i < BUSR_SER_N_RESULTS; i++) {
        rx->count[i] = 0u;
    }
}

static busr_ser_result_t ser_result(busr_frame_rx_t *rx, busr_ser_result_t r)
{
    if (rx->count[r] != 0xFFFFFFFFu) {
        rx->count[r]++;
    }
    return r;
}

/* Strict COBS decoding of buf[0..n) in place (the output never overtakes the input); returns 1
 * and the decoded length, or 0 if a group runs past the end or holds a 0x00. */
static int cobs_decode_in_place(uint8_t *buf, size_t n, size_t *out_len)
{
    size_t i = 0u;
    size_t o = 0u;
    while (i < n) {
        size_t code = buf[i];
        size_t k;
        if (code == 0u || code > n - i) {
            return 0;
        }
        for (k = 1u; k < code; k++) {
            /* j < n (code <= n - i) and o < j (the output never overtakes the input): both said
               as tests, so a static analyser sees every index inside buf[0..n) */
            const size_t j = i + k;
            if (j >= n || o >= j || buf[j] == 0u) {
                return 0;
            }
            buf[o++] = buf[j];
        }
        i += code;
        if (i < n && code < 0xFFu && o < i) {
            buf[o++] = 0u;
        }
    }
    *out_len = o;
    return 1;
}

busr_ser_result_t busr_frame_rx_feed(busr_frame_rx_t *rx, uint8_t byte, size_t *len)
{
    size_t n;
    size_t dec;
    uint8_t over;
    if (byte != 0u) {
        if (rx->overflow == 0u) {
            if (rx->n >= rx->cap) { /* n never exceeds cap: >= lets an analyser see it */
                rx->overflow = 1u;
            } else {
                rx->buf[rx->n++] = byte;
            }
        }
        return BUSR_SER_NONE;
    }
    n = rx->n;
    over = rx->overflow;
    rx->n = 0u;
    rx->overflow = 0u;
    if (over != 0u) {
        return ser_result(rx, BUSR_SER_LENGTH);
    }
    if (n == 0u) {
        return BUSR_SER_NONE;
    }
    if (cobs_decode_in_place(rx->buf, n, &dec) == 0) {
        return ser_result(rx, BUSR_SER_COBS);
    }
    if (dec < rx->min_len || dec > rx->max_len) {
        return ser_result(rx, BUSR_SER_LENGTH);
    }
    if (busr_crc16_ccitt(rx->buf, dec - BUSR_FRAME_CRC_BYTES)
        != (uint16_t)(rx->buf[dec - 2u] | (uint16_t)((uint16_t)rx->buf[dec - 1u] << 8))) {
        return ser_result(rx, BUSR_SER_CRC);
    }
    *len = dec - BUSR_FRAME_CRC_BYTES;
    return ser_result(rx, BUSR_SER_FRAME);
}

size_t busr_frame_encode(const uint8_t *payload, size_t n, uint8_t *out)
{
    uint16_t crc = busr_crc16_ccitt(payload, n);
    size_t code_at = 0u;
    size_t o = 1u;
    size_t i;
    uint8_t code = 1u;
    for (i = 0u; i < n + BUSR_FRAME_CRC_BYTES; i++) {
        uint8_t b = i < n ? payload[i] : (uint8_t)(i == n ? (crc & 0xFFu) : (crc >> 8));
        if (b == 0u) {
            out[code_at] = code;
            code_at = o++;
            code = 1u;
        } else {
            out[o++] = b;
            code++;
            if (code == 0xFFu) {
                out[code_at] = code;
                code_at = o++;
                code = 1u;
            }
        }
    }
    out[code_at] = code;
    out[o++] = 0u;
    return o;
}

void busr_serial_init(busr_serial_deframer_t *d)
{
    unsigned i;
    for (i = 0u; i < BUSR_SERIAL_MAX_ENCODED; i++) {
        d->buf[i] = 0u;
    }
    busr_frame_rx_init(&d->rx, d->buf, BUSR_SERIAL_MAX_ENCODED);
    d->rx.min_len = BUSR_SERIAL_MIN_PACKET;
    d->rx.max_len = BUSR_SERIAL_MAX_PACKET;
    d->can_id = 0u;
    for (i = 0u; i < BUSR_DLC; i++) {
        d->data[i] = 0u;
    }
    d->len = 0u;
}

busr_ser_result_t busr_serial_feed(busr_serial_deframer_t *d, uint8_t byte)
{
    size_t len = 0u;
    size_t i;
    busr_ser_result_t r = busr_frame_rx_feed(&d->rx, byte, &len);
    /* a frame's len is 2..BUSR_DLC + 2 by the length limits; said again for a static analyser */
    if (r == BUSR_SER_FRAME && len >= 2u && len - 2u <= BUSR_DLC) {
        d->can_id = (uint32_t)d->buf[0] | ((uint32_t)d->buf[1] << 8);
        d->len = (uint8_t)(len - 2u);
        for (i = 0u; i < d->len; i++) {
            d->data[i] = d->buf[2u + i];
        }
    }
    return r;
}

size_t busr_serial_frame(uint32_t can_id, const uint8_t *data, size_t len, uint8_t out[BUSR_SERIAL_MAX_WIRE])
{
    uint8_t pkt[2u + BUSR_DLC];
    size_t i;
    if (len > BUSR_DLC) {
        return 0u;
    }
    pkt[0] = (uint8_t)(can_id & 0xFFu);
    pkt[1] = (uint8_t)((can_id >> 8) & 0xFFu);
    for (i = 0u; i < len; i++) {
        pkt[2u + i] = data[i];
    }
    out[0] = 0u; /* leading delimiter: ends any partial packet on the line */
    return 1u + busr_frame_encode(pkt, 2u + len, &out[1]);
}
