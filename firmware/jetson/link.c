/* SocketCAN (linux/can.h, CAN_RAW) and serial (termios, raw 8N1) transports of the protocol. */
#define _DEFAULT_SOURCE
#include "link.h"

#include <errno.h>
#include <fcntl.h>
#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <termios.h>
#include <unistd.h>

int bus_open_can(bus_t *bus, const char *iface)
{
    memset(bus, 0, sizeof *bus);
    bus->is_can = 1;
    bus->fd = socket(PF_CAN, SOCK_RAW | SOCK_NONBLOCK, CAN_RAW);
    if (bus->fd < 0) {
        return 0;
    }
    struct ifreq ifr;
    memset(&ifr, 0, sizeof ifr);
    strncpy(ifr.ifr_name, iface, IFNAMSIZ - 1);
    if (ioctl(bus->fd, SIOCGIFINDEX, &ifr) < 0) {
        close(bus->fd);
        return 0;
    }
    struct sockaddr_can addr;
    memset(&addr, 0, sizeof addr);
    addr.can_family = AF_CAN;
    addr.can_ifindex = ifr.ifr_ifindex;
    if (bind(bus->fd, (struct sockaddr *)&addr, sizeof addr) < 0) {
        close(bus->fd);
        return 0;
    }
    return 1;
}

static speed_t speed_of(long baud)
{
    switch (baud) {
    case 115200:
        return B115200;
    case 230400:
        return B230400;
    case 460800:
        return B460800;
    case 921600:
        return B921600;
    default:
        return B0;
    }
}

int bus_open_serial(bus_t *bus, const char *dev, long baud)
{
    memset(bus, 0, sizeof *bus);
    busr_serial_init(&bus->deframer);
    speed_t speed = speed_of(baud);
    if (speed == B0) {
        errno = EINVAL;
        return 0;
    }
    bus->fd = open(dev, O_RDWR | O_NOCTTY | O_NONBLOCK);
    if (bus->fd < 0) {
        return 0;
    }
    struct termios tio;
    if (tcgetattr(bus->fd, &tio) < 0) {
        close(bus->fd);
        return 0;
    }
    cfmakeraw(&tio);
    tio.c_cflag |= CLOCAL | CREAD;
    tio.c_cflag &= ~(tcflag_t)(CSTOPB | CRTSCTS);
    cfsetispeed(&tio, speed);
    cfsetospeed(&tio, speed);
    if (tcsetattr(bus->fd, TCSANOW, &tio) < 0) {
        close(bus->fd);
        return 0;
    }
    return 1;
}

void bus_send(bus_t *bus, uint32_t can_id, const uint8_t data[BUSR_DLC])
{
    if (bus->is_can) {
        struct can_frame f;
        memset(&f, 0, sizeof f);
        f.can_id = can_id & CAN_SFF_MASK;
        f.can_dlc = BUSR_DLC;
        memcpy(f.data, data, BUSR_DLC);
        (void)!write(bus->fd, &f, sizeof f);
    } else {
        uint8_t wire[BUSR_SERIAL_MAX_WIRE];
        size_t n = busr_serial_frame(can_id, data, BUSR_DLC, wire);
        (void)!write(bus->fd, wire, n);
    }
}

int bus_poll(bus_t *bus, uint32_t *can_id, uint8_t data[BUSR_DLC])
{
    if (bus->is_can) {
        struct can_frame f;
        ssize_t n = read(bus->fd, &f, sizeof f);
        if (n != (ssize_t)sizeof f || (f.can_id & (CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_ERR_FLAG)) ||
            f.can_dlc != BUSR_DLC) {
            return 0;
        }
        *can_id = f.can_id & CAN_SFF_MASK;
        memcpy(data, f.data, BUSR_DLC);
        return 1;
    }
    uint8_t byte;
    while (read(bus->fd, &byte, 1) == 1) {
        if (busr_serial_feed(&bus->deframer, byte) == BUSR_SER_FRAME && bus->deframer.len == BUSR_DLC) {
            *can_id = bus->deframer.can_id;
            memcpy(data, bus->deframer.data, BUSR_DLC);
            return 1;
        }
    }
    return 0;
}
