/* COBS framing with the CRC-16 of the serial protocol (see frame.h). */
#include "frame.h"

#include "busr_protocol.h" /* busr_crc16_ccitt: the protocol's CRC-16, generated */

size_t cobs_encode(const uint8_t *in, size_t n, uint8_t *out)
{
    size_t code_at = 0;
    size_t o = 1;
    uint8_t code = 1;
    for (size_t i = 0; i < n; i++) {
        if (in[i] == 0) {
            out[code_at] = code;
            code_at = o++;
            code = 1;
        } else {
            out[o++] = in[i];
            if (++code == 0xFFu) {
                out[code_at] = code;
                code_at = o++;
                code = 1;
            }
        }
    }
    out[code_at] = code;
    return o;
}

long cobs_decode(const uint8_t *in, size_t n, uint8_t *out, size_t cap)
{
    size_t i = 0;
    size_t o = 0;
    while (i < n) {
        uint8_t code = in[i++];
        if (code == 0) {
            return -1;
        }
        for (uint8_t k = 1; k < code; k++) {
            if (i >= n || in[i] == 0 || o >= cap) {
                return -1;
            }
            out[o++] = in[i++];
        }
        if (code != 0xFFu && i < n) {
            if (o >= cap) {
                return -1;
            }
            out[o++] = 0;
        }
    }
    return (long)o;
}

long frame_rx_push(frame_rx_t *rx, uint8_t byte, uint8_t *payload, size_t payload_cap)
{
    if (byte != 0) {
        if (rx->len < rx->cap) {
            rx->buf[rx->len++] = byte;
        } else {
            rx->overflow = 1;
        }
        return 0;
    }
    size_t len = rx->len;
    int overflow = rx->overflow;
    rx->len = 0;
    rx->overflow = 0;
    if (len == 0) {
        return 0; /* idle delimiter */
    }
    if (overflow) {
        return -1;
    }
    long n = cobs_decode(rx->buf, len, payload, payload_cap);
    if (n < 3) { /* at least one payload byte and the CRC */
        return -1;
    }
    size_t body = (size_t)n - 2u;
    uint16_t crc = (uint16_t)(payload[body] | ((uint16_t)payload[body + 1u] << 8));
    if (crc != busr_crc16_ccitt(payload, body)) {
        return -1;
    }
    return (long)body;
}

size_t frame_encode(uint8_t *payload, size_t n, uint8_t *out)
{
    uint16_t crc = busr_crc16_ccitt(payload, n);
    payload[n] = (uint8_t)crc;
    payload[n + 1u] = (uint8_t)(crc >> 8);
    size_t len = cobs_encode(payload, n + 2u, out);
    out[len++] = 0;
    return len;
}
