/* PIL request/response server (see pil_server.h).  Static buffers only. */

/* The FPU check ('F') computes a * b + a as two rounded operations, under any build flags (an
 * IDE's gnu11 default would fuse it into one vfma), as the generated sources pin it. */
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#elif defined(__GNUC__)
#pragma GCC optimize ("fp-contract=off")
#endif
#include "pil_server.h"

#include <math.h>
#include <string.h>

#include "busr_protocol.h" /* busr_frame_*: the generated COBS + CRC-16 framing */

#ifdef BUSR_PIL_NO_CONTROLLER
#define PIL_NUMERIC_KIND 1u
#define PIL_VALUE_BYTES 4u
#define PIL_FRAC_BITS 0u
#define PIL_MAX_ROBOTS 0u
#define PIL_MAX_RECORD 64u
#define PIL_LAYOUT_HASH 0u
#else
#include "pil_glue.h"
#endif

#define MAX_PAYLOAD (8u + (PIL_MAX_ROBOTS > 0u ? PIL_MAX_ROBOTS : 1u) * (3u + PIL_MAX_RECORD))

static uint8_t req[BUSR_FRAME_RX_CAP(MAX_PAYLOAD)]; /* COBS bytes, decoded in place */
static uint8_t resp[MAX_PAYLOAD];
static uint8_t tx[BUSR_FRAME_WIRE_MAX(MAX_PAYLOAD)];

__attribute__((noinline)) void pil_mark_begin(void) { __asm volatile("" ::: "memory"); }
__attribute__((noinline)) void pil_mark_end(void) { __asm volatile("" ::: "memory"); }

static uint32_t rd32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

static void wr32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
    p[2] = (uint8_t)(v >> 16);
    p[3] = (uint8_t)(v >> 24);
}

static void wr16(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
}

static void send(const pil_transport_t *t, size_t n)
{
    size_t len = busr_frame_encode(resp, n, tx);
    t->write(t->ctx, tx, len);
}

static size_t error(pil_error_t e)
{
    resp[0] = 'x';
    resp[1] = (uint8_t)e;
    return 2;
}

size_t pil_hello(uint8_t *out, const char *target, unsigned max_robots, unsigned max_payload)
{
    size_t n = strlen(target);
    if (n > 32u) {
        n = 32u;
    }
    out[0] = 'h';
    out[1] = PIL_PROTOCOL_VERSION;
    out[2] = PIL_NUMERIC_KIND;
    out[3] = PIL_VALUE_BYTES;
    out[4] = PIL_FRAC_BITS;
    wr16(&out[5], max_robots);
    wr16(&out[7], max_payload);
    wr32(&out[9], PIL_LAYOUT_HASH);
    memcpy(&out[13], target, n);
    return 13u + n;
}

static float f32_of(uint32_t u)
{
    float f;
    memcpy(&f, &u, sizeof f);
    return f;
}

static uint32_t bits_of(float f)
{
    uint32_t u;
    memcpy(&u, &f, sizeof u);
    return u;
}

static size_t fpu_check(size_t n)
{
    if (n != 9u) {
        return error(PIL_ERR_LENGTH);
    }
    volatile float a = f32_of(rd32(&req[1])); /* volatile: computed at run time, on the FPU */
    volatile float b = f32_of(rd32(&req[5]));
    resp[0] = 'f';
    wr32(&resp[1], bits_of(sqrtf(a) / b));
    wr32(&resp[5], bits_of(a * b + a));
#if defined(__ARM_ARCH_7EM__)
    wr32(&resp[9], *(volatile uint32_t *)0xE000ED88u); /* SCB->CPACR */
#else
    wr32(&resp[9], 0);
#endif
    return 13;
}

#ifdef BUSR_PIL_NO_CONTROLLER
static size_t params(size_t n)
{
    (void)n;
    return error(PIL_ERR_NO_CONTROLLER);
}

static size_t step(const pil_transport_t *t, size_t n)
{
    (void)t;
    (void)n;
    return error(PIL_ERR_NO_CONTROLLER);
}
#else
static size_t params(size_t n)
{
    if (n < 2u) {
        return error(PIL_ERR_LENGTH);
    }
    unsigned robot = req[1];
    if (robot >= PIL_MAX_ROBOTS) {
        return error(PIL_ERR_ROBOT);
    }
    int status = pil_glue_set_params(robot, &req[2], n - 2u);
    if (status != 0) {
        return error(PIL_ERR_LENGTH);
    }
    resp[0] = 'p';
    resp[1] = (uint8_t)robot;
    resp[2] = 0;
    return 3;
}

static size_t step(const pil_transport_t *t, size_t n)
{
    if (n < 6u) {
        return error(PIL_ERR_LENGTH);
    }
    unsigned count = req[5];
    if (count > PIL_MAX_ROBOTS) {
        return error(PIL_ERR_ROBOT);
    }
    memcpy(&resp[1], &req[1], 5u);
    resp[0] = 's';
    size_t i = 6u;
    size_t o = 6u;
    for (unsigned r = 0; r < count; r++) {
        if (i + 3u > n) {
            return error(PIL_ERR_LENGTH);
        }
        unsigned robot = req[i];
        size_t len = (size_t)req[i + 1u] | ((size_t)req[i + 2u] << 8);
        i += 3u;
        if (i + len > n) {
            return error(PIL_ERR_LENGTH);
        }
        long out = pil_glue_step(robot, &req[i], len, &resp[o + 3u]);
        if (out < 0) {
            return error(out == -2 ? PIL_ERR_ROBOT : PIL_ERR_LENGTH);
        }
        if (t->after_step != 0) {
            t->after_step(t->ctx, robot);
        }
        resp[o] = (uint8_t)robot;
        wr16(&resp[o + 1u], (uint32_t)out);
        o += 3u + (size_t)out;
        i += len;
    }
    return i == n ? o : error(PIL_ERR_LENGTH);
}
#endif

int pil_serve(const pil_transport_t *t)
{
    busr_frame_rx_t rx;
    busr_frame_rx_init(&rx, req, sizeof req);
    rx.max_len = MAX_PAYLOAD + BUSR_FRAME_CRC_BYTES;
    for (;;) {
        int byte = t->read_byte(t->ctx);
        if (byte < 0) {
            return -1;
        }
        size_t n = 0;
        busr_ser_result_t r = busr_frame_rx_feed(&rx, (uint8_t)byte, &n);
        if (r == BUSR_SER_NONE) {
            continue;
        }
        size_t out;
        if (r != BUSR_SER_FRAME) {
            out = error(PIL_ERR_FRAME);
        } else {
            switch (req[0]) {
            case 'H':
                out = pil_hello(resp, t->target, PIL_MAX_ROBOTS, MAX_PAYLOAD);
                break;
            case 'E':
                resp[0] = 'e';
                memcpy(&resp[1], &req[1], n - 1u);
                out = n;
                break;
            case 'F':
                out = fpu_check(n);
                break;
            case 'P':
                out = params(n);
                break;
            case 'S':
                out = step(t, n);
                break;
            case 'Q':
                resp[0] = 'q';
                send(t, 1);
                return n > 1 ? req[1] : 0;
            default:
                out = error(PIL_ERR_UNKNOWN);
                break;
            }
        }
        send(t, out);
    }
}
