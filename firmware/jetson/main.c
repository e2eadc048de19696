/* busr-jetson: the formation controller on the Jetson (Linux; TK1 Cortex-A15 or AArch64).
 *
 *   busr-jetson --pil
 *       PIL server on stdin/stdout (firmware/common/pil_server.h): the host sends parameters
 *       and per-step typed inputs, gets every output and state field back as raw bits.
 *   busr-jetson --robot N (--can IFACE | --serial DEV [--baud B])
 *       Deployment: the navigation stack writes the same framed step requests (this robot's
 *       typed inputs) to stdin and reads the replies on stdout; after every step the thrust
 *       and servo commands go to the robot's STM32F407 as one THRUST_CMD + SERVO_CMD pair over
 *       SocketCAN or a serial port (COBS + CRC-16), and the MCU's status frames are reported on
 *       stderr.  Built with busr_config.h (-DBUSR_HAVE_CONFIG), robot N's parameters are in
 *       slot 0 from the start: no parameter upload is needed.  Built with a key (busr firmware build --target jetson --key FILE --robot N,
 *       -DBUSR_AUTH) it authenticates them: at start-up it takes the MCU's nonce from SEC_STATUS,
 *       resynchronises with AUTH_SYNC (a refusal is a one-line error, exit code 2), then sends
 *       every step's AUTH_CMD, and follows a new nonce (an MCU reset) from SEC_STATUS.
 *
 * The same source builds for the TK1 (32-bit ARMv7) and the 64-bit Jetsons (AArch64).
 */
#define _DEFAULT_SOURCE
#include <errno.h>
#include <stdio.h>
#include <time.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "busr_protocol.h"
#include "link.h"
#include "pil_glue.h"
#include "pil_server.h"
#ifdef BUSR_HAVE_CONFIG
#include "busr_config.h" /* the scenario's parameters, built in */
#endif

#if defined(__aarch64__)
#define TARGET_NAME "jetson-aarch64" /* Nano, TX2, Xavier, Orin: Cortex-A57 / Carmel / A78AE */
#else
#define TARGET_NAME "jetson" /* TK1: Cortex-A15 */
#endif

typedef struct {
    int in_fd;
    int out_fd;
    uint8_t buf[4096];
    size_t len;
    size_t pos;
    bus_t bus;
    uint8_t robot;
    uint8_t counter;
    int have_nonce; /* authenticated: the MCU's session, from its latest verified status report */
    uint32_t nonce;
    int have_fv;    /* a message was sent under this nonce */
    uint32_t fv;    /* freshness of the last authenticated message sent */
    uint32_t tick;  /* the MCU's tick in its latest verified report ... */
    uint32_t since; /* ... and the control steps (pairs sent) since it arrived: the Jetson's clock */
    uint8_t report[3u * BUSR_DLC]; /* the report's STATUS, SEC_STATUS, SEC_TICK frames so far */
    unsigned have_report; /* bit i: frame i of the report received */
    unsigned refused;     /* complete reports whose SEC_MAC did not verify */
} io_t;

#ifdef BUSR_AUTH
extern const uint8_t busr_robot_key[BUSR_KEY_BYTES]; /* busr_key.c, generated from the key file */
static busr_cmac_key_t key;
#endif

#ifdef BUSR_AUTH
/* Collects the robot's status report (STATUS, SEC_STATUS, SEC_TICK, then SEC_MAC) and believes it
 * only if SEC_MAC verifies with the key: then takes its tick (the freshness of the next commands
 * follows it) and its nonce.  Returns 1 if the nonce is a new session's (nothing sent under it yet). */
static int track_session(io_t *io, uint32_t id, const uint8_t data[BUSR_DLC])
{
    const uint32_t ids[3] = {busr_status_can_id(io->robot), busr_sec_status_can_id(io->robot),
                             busr_sec_tick_can_id(io->robot)};
    uint8_t want[BUSR_MAC_BYTES];
    busr_sec_status_t st;
    busr_sec_tick_t tk;
    if (data[0] != busr_e2e_crc(id, data)) {
        return 0;
    }
    for (unsigned i = 0; i < 3u; i++) {
        if (id == ids[i]) {
            memcpy(&io->report[i * BUSR_DLC], data, BUSR_DLC);
            io->have_report |= 1u << i;
            return 0;
        }
    }
    if (id != busr_sec_mac_can_id(io->robot)) {
        return 0;
    }
    unsigned complete = io->have_report == 7u;
    io->have_report = 0u;
    if (!complete) {
        return 0;
    }
    busr_sec_status_decode(&io->report[BUSR_DLC], &st);
    busr_sec_tick_decode(&io->report[2u * BUSR_DLC], &tk);
    busr_secoc_mac(&key, id, st.nonce, tk.tick, io->report, sizeof io->report, want);
    if (!busr_mac_equal(want, &data[2], BUSR_MAC_BYTES)) {
        io->refused++;
        return 0; /* not the robot's: forged or another key */
    }
    io->tick = tk.tick;
    io->since = 0u;
    if ((st.flags & BUSR_SEC_NO_SESSION) != 0u || (io->have_nonce && st.nonce == io->nonce)) {
        return 0;
    }
    io->have_nonce = 1;
    io->nonce = st.nonce;
    io->have_fv = 0;
    return 1;
}

/* The freshness of the next message: max(last + 1, the MCU's tick estimated now), the estimate
 * being the latest verified report's tick plus the control steps since it arrived (one pair is
 * sent per step of the 50 Hz loop). */
static uint32_t next_fresh(const io_t *io)
{
    uint32_t est = io->tick + io->since;
    uint32_t nxt = io->fv + 1u;
    if (!io->have_fv || (uint32_t)(est - nxt) < 0x80000000u) {
        return est;
    }
    return nxt;
}
#else
static int track_session(io_t *io, uint32_t id, const uint8_t data[BUSR_DLC])
{
    (void)io;
    (void)id;
    (void)data;
    return 0;
}
#endif

#ifdef BUSR_AUTH
static double seconds(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* Waits up to 1 s for the robot's next verified status report announcing a new session. */
static int wait_session(io_t *io)
{
    double end = seconds() + 1.0;
    uint32_t id;
    uint8_t data[BUSR_DLC];
    while (seconds() < end) {
        if (!bus_poll(&io->bus, &id, data)) {
            usleep(1000);
        } else if (track_session(io, id, data)) {
            return 1;
        }
    }
    return 0;
}
#endif

static int read_byte(void *ctx)
{
    io_t *io = ctx;
    if (io->pos == io->len) {
        ssize_t n;
        do {
            n = read(io->in_fd, io->buf, sizeof io->buf);
        } while (n < 0 && errno == EINTR);
        if (n <= 0) {
            return -1;
        }
        io->len = (size_t)n;
        io->pos = 0;
    }
    return io->buf[io->pos++];
}

static void write_all(void *ctx, const uint8_t *data, size_t n)
{
    io_t *io = ctx;
    while (n > 0) {
        ssize_t w = write(io->out_fd, data, n);
        if (w < 0 && errno == EINTR) {
            continue;
        }
        if (w <= 0) {
            exit(3);
        }
        data += w;
        n -= (size_t)w;
    }
}

/* After each deployment step: the command pair for the MCU, then its status frames. */
static void send_commands(void *ctx, unsigned robot)
{
    io_t *io = ctx;
    (void)robot;
    const busr_outputs *o = pil_glue_outputs();
    busr_thrust_cmd_t t = {(double)o->thrust[0], (double)o->thrust[1], (double)o->thrust[2], (double)o->thrust[3]};
    busr_servo_cmd_t s = {(double)o->servo[0], (double)o->servo[1], (double)o->servo[2], (double)o->servo[3]};
    uint8_t data[BUSR_DLC];
    uint8_t servo_data[BUSR_DLC];
#ifdef BUSR_AUTH
    uint32_t fv = next_fresh(io);
    io->counter = (uint8_t)(fv % BUSR_COUNTER_MODULO); /* bits 0..3 of the freshness */
#endif
    (void)busr_thrust_cmd_encode(&t, io->robot, io->counter, data); /* returns the clip mask */
    bus_send(&io->bus, busr_thrust_cmd_can_id(io->robot), data);
    (void)busr_servo_cmd_encode(&s, io->robot, io->counter, servo_data);
    bus_send(&io->bus, busr_servo_cmd_can_id(io->robot), servo_data);
#ifdef BUSR_AUTH
    uint8_t auth[BUSR_DLC];
    io->fv = fv;
    io->have_fv = 1;
    io->since++;
    busr_auth_cmd_sign(&key, io->robot, io->nonce, io->fv, data, servo_data, auth);
    bus_send(&io->bus, busr_auth_cmd_can_id(io->robot), auth);
#endif
    io->counter = (uint8_t)((io->counter + 1u) % BUSR_COUNTER_MODULO);
    uint32_t rid;
    while (bus_poll(&io->bus, &rid, data)) {
        (void)track_session(io, rid, data);
        if (rid == busr_status_can_id(io->robot)) {
            busr_status_t st;
            busr_status_decode(data, &st);
            fprintf(stderr, "mcu %u: watchdog %u fault 0x%02x rejected crc %u counter %u range %u\n", io->robot,
                    (unsigned)st.wd_state, (unsigned)st.fault, (unsigned)st.rej_crc, (unsigned)st.rej_counter,
                    (unsigned)st.rej_range);
        }
    }
}

static int usage(void)
{
    fprintf(stderr, "usage: busr-jetson --pil\n"
                    "       busr-jetson --robot N (--can IFACE | --serial DEV [--baud B])\n");
    return 2;
}

int main(int argc, char **argv)
{
    static io_t io;
    io.in_fd = 0;
    io.out_fd = 1;
    const char *can = 0;
    const char *serial = 0;
    long baud = BUSR_SERIAL_BAUD;
    int pil = 0;
    long robot = 0;
    for (int i = 1; i < argc; i++) {
        if (strcmp(argv[i], "--pil") == 0) {
            pil = 1;
        } else if (i + 1 < argc && strcmp(argv[i], "--can") == 0) {
            can = argv[++i];
        } else if (i + 1 < argc && strcmp(argv[i], "--serial") == 0) {
            serial = argv[++i];
        } else if (i + 1 < argc && strcmp(argv[i], "--baud") == 0) {
            baud = strtol(argv[++i], 0, 10);
        } else if (i + 1 < argc && strcmp(argv[i], "--robot") == 0) {
            robot = strtol(argv[++i], 0, 10);
        } else {
            return usage();
        }
    }
    pil_transport_t t = {read_byte, write_all, &io, TARGET_NAME, 0};
    if (!pil) {
        if ((can == 0) == (serial == 0) || robot < 1 || robot > (long)BUSR_MAX_ROBOT) {
            return usage();
        }
        io.robot = (uint8_t)robot;
        int ok = can ? bus_open_can(&io.bus, can) : bus_open_serial(&io.bus, serial, baud);
        if (!ok) {
            fprintf(stderr, "busr-jetson: cannot open %s: %s\n", can ? can : serial, strerror(errno));
            return 1;
        }
        t.after_step = send_commands;
#ifdef BUSR_HAVE_CONFIG
        for (unsigned i = 0; i < BUSR_CONFIG_ROBOTS; i++) {
            if (busr_config_robot_numbers[i] == robot) {
                (void)pil_glue_load(0, busr_config_robots[i]); /* slot 0; a 'P' request replaces it */
            }
        }
#endif
#ifdef BUSR_AUTH
        busr_cmac_init(&key, busr_robot_key);
        uint32_t old;
        uint8_t sync[BUSR_DLC];
        busr_auth_sync_t m = {0u};
        if (!wait_session(&io)) {
            if (io.refused != 0u) {
                fprintf(stderr, "busr-jetson: no status report of robot %ld verifies with its key: its firmware "
                                "holds another key\n", robot);
            } else {
                fprintf(stderr, "busr-jetson: no status report from robot %ld within 1 s (authenticated "
                                "firmware?)\n", robot);
            }
            return 2;
        }
        old = io.nonce;
        (void)busr_auth_sync_encode(&m, io.robot, 0u, sync);
        busr_secoc_mac(&key, busr_auth_sync_can_id(io.robot), io.nonce, 0u, NULL, 0u, &sync[2]);
        sync[0] = busr_e2e_crc(busr_auth_sync_can_id(io.robot), sync);
        bus_send(&io.bus, busr_auth_sync_can_id(io.robot), sync);
        if (!wait_session(&io) || io.nonce == old) {
            fprintf(stderr, "busr-jetson: robot %ld refused the authentication handshake (AUTH_SYNC): its "
                            "firmware holds another key\n", robot);
            return 2;
        }
#endif
    }
    int code = pil_serve(&t);
    return code < 0 ? 0 : code;
}
