/* The Jetson's link to the STM32F407: SocketCAN or a serial port carrying the protocol's frames
 * (serial: 0x00, COBS(id, data, CRC-16), 0x00 as busr_serial_frame writes them). */
#ifndef BUSR_JETSON_LINK_H
#define BUSR_JETSON_LINK_H

#include <stdint.h>

#include "busr_protocol.h"

typedef struct {
    int fd;
    int is_can;
    busr_serial_deframer_t deframer;
} bus_t;

int bus_open_can(bus_t *bus, const char *iface);           /* 1 ok, 0 error (errno set) */
int bus_open_serial(bus_t *bus, const char *dev, long baud);
void bus_send(bus_t *bus, uint32_t can_id, const uint8_t data[BUSR_DLC]);
int bus_poll(bus_t *bus, uint32_t *can_id, uint8_t data[BUSR_DLC]); /* 1 if a frame was read, never blocks */

#endif
