/* Serial framing shared by the firmware images: payload + CRC-16 (little endian), COBS encoded,
 * terminated by a 0x00 byte.  The CRC is the serial protocol's CRC-16/CCITT-FALSE (poly 0x1021,
 * init 0xFFFF, no reflection: busr_crc16_ccitt of the generated busr_protocol.c); frames here
 * are longer than the protocol's 12-byte packets, so the framing itself is separate. */
#ifndef BUSR_FRAME_H
#define BUSR_FRAME_H

#include <stddef.h>
#include <stdint.h>

/* COBS-encodes n bytes into out (room for n + n / 254 + 1 bytes); returns the encoded length
 * (no terminating 0x00). */
size_t cobs_encode(const uint8_t *in, size_t n, uint8_t *out);

/* Decodes COBS data of n bytes (no 0x00 inside); returns the decoded
 * length, or -1 if the data is not valid COBS or does not fit in cap bytes. */
long cobs_decode(const uint8_t *in, size_t n, uint8_t *out, size_t cap);

/* Incremental frame receiver: feed bytes; frame_rx_push returns the payload length (CRC
 * checked and removed) when a frame completes, 0 while incomplete, -1 for a bad frame. */
typedef struct {
    uint8_t *buf;   /* raw COBS bytes of the frame being received */
    size_t cap;
    size_t len;
    int overflow;
} frame_rx_t;
long frame_rx_push(frame_rx_t *rx, uint8_t byte, uint8_t *payload, size_t payload_cap);

/* Appends the CRC to payload (which needs 2 spare bytes after n) and COBS-encodes both into
 * out (room for FRAME_MAX_ENCODED(n)); returns the frame length including the 0x00. */
#define FRAME_MAX_ENCODED(n) ((n) + 2u + ((n) + 2u) / 254u + 2u)
size_t frame_encode(uint8_t *payload, size_t n, uint8_t *out);

#endif
