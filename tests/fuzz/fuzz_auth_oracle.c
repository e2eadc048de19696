/* libFuzzer target with an oracle: the generated authenticated receiver (busr_rx_*) against an
 * honest host that holds the key, and an attacker who holds none.
 *
 * The harness is the host: it signs its own steps, RESETs and SYNCs (busr_auth_cmd_sign,
 * busr_secoc_mac) and remembers each (nonce, freshness value, frames).  The fuzz input is a
 * script; byte 0 sets the robot and max_delta, then each op byte (low 3 bits: the op, the rest
 * its argument) is one of
 *   0 STEP   the host signs the next step with the receiver's tick (as its verified report tells
 *            it) less bits 3..4 of the argument (a host that signed it that many periods before
 *            sending), and above the last one signed; argument bits 0..2 deliver its thrust, servo
 *            and AUTH_CMD frames (a frame not delivered is held back for REPLAY); 2 bytes: the
 *            thrust values
 *   1 REPLAY 1 byte: deliver a frame the host signed earlier, unchanged (record, which frame)
 *   2 FORGE  1 + 8 bytes: a frame of the attacker's (which id, its bytes; a valid E2E CRC)
 *   3 MUTATE 3 bytes: a recorded frame with one byte of 1..7 changed, its CRC made valid again
 *   4 TIME   2 bytes: time passes (64 us units), then the watchdog runs
 *   5 STOP   a plain STOP (anyone may stop a robot), counter from the argument
 *   6 RESET  the host signs a RESET (argument bit 0: deliver it now)
 *   7 SYNC   the host signs an AUTH_SYNC (argument bit 0: deliver it now); when the receiver takes
 *            it, the "firmware" draws a new nonce (busr_rx_session)
 * Oracle (abort on a violation):
 *   - forged acceptance: a pair is applied only by the very AUTH_CMD frame the host signed for
 *     that pair, nonce and freshness value; a latch is released only by a RESET, a session ended
 *     only by a SYNC, that the host signed, byte for byte, for that state (a SYNC: its MAC; its
 *     alive counter is covered by nothing and means nothing);
 *   - replay: no signed step is applied twice, and the freshness value never goes back in a session;
 *   - delay: delay_ok(): a step is applied at most `window` periods after the tick its freshness
 *     names (a step held back and replayed later is never applied), from a thrust frame younger
 *     than the watchdog timeout;
 *   - thrust while latched: the output is zero whenever the e-stop latch is set, and an accepted
 *     STOP always latches.
 */
#include <stdint.h>
#ifdef FUZZ_TRACE
#include <stdio.h>
#endif
#include <stdlib.h>
#include <string.h>

#include "busr_protocol.h"

#define RECORDS 16u
#define FRAME_US 100u /* between two frames of one step */

static const uint8_t fuzz_key[BUSR_KEY_BYTES] = {0x2Bu, 0x7Eu, 0x15u, 0x16u, 0x28u, 0xAEu, 0xD2u, 0xA6u,
                                                  0xABu, 0xF7u, 0x15u, 0x88u, 0x09u, 0xCFu, 0x4Fu, 0x3Cu};

enum { KIND_STEP, KIND_RESET, KIND_SYNC };

typedef struct {
    uint8_t used;
    uint8_t kind;
    uint8_t applied;      /* the receiver applied it (a step, a RESET, a SYNC) */
    uint32_t nonce;
    uint32_t fv;
    uint8_t frame[3][BUSR_DLC]; /* step: thrust, servo, AUTH_CMD; RESET / SYNC: frame[0] */
} record_t;

/* Every thrust frame the receiver was given, newest last: more than the timeout's worth (a frame
 * takes FRAME_US at least), so a frame not found here arrived longer ago than the timeout. */
#define SEEN 1024u
typedef struct {
    uint8_t frame[BUSR_DLC];
    uint32_t us;
} seen_t;

typedef struct {
    busr_rx_state_t st;
    busr_rx_config_t cfg;
    busr_cmac_key_t key;
    record_t rec[RECORDS];
    unsigned next;
    uint32_t host_fv;     /* last freshness value the host signed in this session */
    uint32_t nonces;      /* sessions so far (the next nonce) */
    uint32_t now;
    seen_t seen[SEEN];
    unsigned nseen;       /* thrust frames given so far */
} world_t;

static void check(int ok)
{
    if (!ok) {
        abort();
    }
}

/* The timing rule of an applied step (docs/protocol.md, threat model): it arrives at most `window`
 * ticks after the tick its freshness names (the host signs with the receiver's tick), and it
 * applies only from a thrust candidate younger than the watchdog timeout. */
static int delay_ok(const world_t *w, const record_t *r)
{
    unsigned k;
    if ((int32_t)(w->st.tick - r->fv) > (int32_t)w->cfg.window) {
        return 0; /* applied DELAYED-late */
    }
    for (k = 0u; k < SEEN && k < w->nseen; k++) { /* the newest delivery of the step's thrust frame */
        const seen_t *s = &w->seen[(w->nseen - 1u - k) % SEEN];
        if (memcmp(s->frame, r->frame[0], BUSR_DLC) == 0) {
            return (uint32_t)(w->now - s->us) < w->cfg.timeout_us;
        }
    }
    return 0;
}

/* The freshness of the host's next message: the receiver's tick now (what its verified status
 * report and the host's clock tell the host) less `late` periods, and above the last one sent. */
static uint32_t host_fresh(const world_t *w, uint32_t late)
{
    uint32_t tick = w->st.tick + (uint32_t)(w->now - w->st.tick_us) / BUSR_CONTROL_PERIOD_US;
    uint32_t fv = tick - late;
    return (int32_t)(fv - w->host_fv) > 0 ? fv : w->host_fv + 1u;
}

static void pack_thrust(uint32_t counter, uint32_t seed, uint8_t robot, uint8_t out[BUSR_DLC])
{
    busr_thrust_cmd_raw_t t;
    t.crc = 0u;
    t.counter = counter;
    t.thrust_1 = seed % 7601u;
    t.thrust_2 = (seed * 7u + 1u) % 7601u;
    t.thrust_3 = (seed * 13u + 2u) % 7601u;
    t.thrust_4 = (seed * 31u + 3u) % 7601u;
    busr_thrust_cmd_pack(&t, out);
    out[0] = busr_e2e_crc(busr_thrust_cmd_can_id(robot), out);
}

static void pack_servo(uint32_t counter, uint32_t seed, uint8_t robot, uint8_t out[BUSR_DLC])
{
    busr_servo_cmd_raw_t v;
    v.crc = 0u;
    v.counter = counter;
    v.servo_1 = (int32_t)(seed % 5237u) - 2618;
    v.servo_2 = (int32_t)((seed * 3u) % 5237u) - 2618;
    v.servo_3 = (int32_t)((seed * 5u) % 5237u) - 2618;
    v.servo_4 = (int32_t)((seed * 11u) % 5237u) - 2618;
    busr_servo_cmd_pack(&v, out);
    out[0] = busr_e2e_crc(busr_servo_cmd_can_id(robot), out);
}

static uint32_t frame_id(const world_t *w, const record_t *r, unsigned which)
{
    if (r->kind == KIND_RESET) {
        return busr_estop_can_id(w->cfg.robot);
    }
    if (r->kind == KIND_SYNC) {
        return busr_auth_sync_can_id(w->cfg.robot);
    }
    return which == 0u ? busr_thrust_cmd_can_id(w->cfg.robot)
                       : which == 1u ? busr_servo_cmd_can_id(w->cfg.robot) : busr_auth_cmd_can_id(w->cfg.robot);
}

/* The applied pair is the one of record r. */
static int is_applied_pair(const busr_rx_state_t *st, const record_t *r)
{
    busr_thrust_cmd_raw_t t;
    busr_servo_cmd_raw_t v;
    busr_thrust_cmd_unpack(r->frame[0], &t);
    busr_servo_cmd_unpack(r->frame[1], &v);
    return st->thrust[0] == (int32_t)t.thrust_1 && st->thrust[1] == (int32_t)t.thrust_2
           && st->thrust[2] == (int32_t)t.thrust_3 && st->thrust[3] == (int32_t)t.thrust_4
           && st->servo[0] == v.servo_1 && st->servo[1] == v.servo_2 && st->servo[2] == v.servo_3
           && st->servo[3] == v.servo_4;
}

static record_t *signed_for(world_t *w, unsigned kind, uint32_t nonce, uint32_t fv)
{
    unsigned i;
    for (i = 0u; i < RECORDS; i++) {
        record_t *r = &w->rec[i];
        if (r->used && r->kind == kind && r->nonce == nonce && r->fv == fv
            && (kind != KIND_STEP || is_applied_pair(&w->st, r))) {
            return r;
        }
    }
    return NULL;
}

static void check_output(const busr_rx_state_t *st)
{
    int32_t thrust[4];
    int32_t servo[4];
    unsigned i;
    busr_rx_output(st, thrust, servo);
    for (i = 0u; i < 4u; i++) {
        if (st->estop != 0u) {
            check(thrust[i] == 0); /* thrust while latched */
        }
    }
}

/* One frame to the receiver, and the oracle on what it did. */
static void deliver(world_t *w, uint32_t id, const uint8_t frame[BUSR_DLC])
{
    busr_rx_state_t *st = &w->st;
    uint32_t applied = st->applied;
    uint8_t estop = st->estop;
    uint8_t session = st->session;
    uint32_t nonce = st->nonce;
    uint32_t fv_last = st->fv_last;
    busr_rx_result_t res;
    w->now += FRAME_US;
    if (id == busr_thrust_cmd_can_id(w->cfg.robot)) { /* the harness sees the bus */
        seen_t *s = &w->seen[w->nseen % SEEN];
        memcpy(s->frame, frame, BUSR_DLC);
        s->us = w->now;
        w->nseen++;
    }
    res = busr_rx_frame(st, &w->cfg, w->now, id, frame, BUSR_DLC);
#ifdef FUZZ_TRACE
    fprintf(stderr, "t=%u id=0x%03x [%02x %02x %02x %02x] -> %d applied %u estop %u->%u session %u->%u fv %u->%u\n",
            (unsigned)w->now, (unsigned)id, frame[0], frame[1], frame[2], frame[3], (int)res, (unsigned)st->applied,
            estop, st->estop, session, st->session, (unsigned)fv_last, (unsigned)st->fv_last);
#endif
    check((unsigned)res < BUSR_RX_N_RESULTS);
    if (st->applied != applied) {
        record_t *r = signed_for(w, KIND_STEP, nonce, st->fv_last);
        check(session != 0u && st->nonce == nonce);
        check(r != NULL);          /* forged acceptance: a pair the host never signed for this state */
        check(id == busr_auth_cmd_can_id(w->cfg.robot) && memcmp(frame, r->frame[2], BUSR_DLC) == 0);
        check(r->applied == 0u);   /* replay: a signed step applied twice */
        check(delay_ok(w, r));     /* delay: applied later than the rule allows */
        r->applied = 1u;
    }
    if (estop != 0u && st->estop == 0u) {
        record_t *r = signed_for(w, KIND_RESET, nonce, st->fv_last);
        check(r != NULL && r->applied == 0u); /* a RESET the host did not sign for this state */
        check(memcmp(frame, r->frame[0], BUSR_DLC) == 0);
        r->applied = 1u;
    }
    if (session != 0u && st->session == 0u) {
        record_t *r = signed_for(w, KIND_SYNC, nonce, 0u);
        check(r != NULL && r->applied == 0u); /* a SYNC the host did not sign for this session */
        check(memcmp(&frame[2], &r->frame[0][2], BUSR_MAC_BYTES) == 0); /* its counter means nothing */
        r->applied = 1u;
        w->nonces++;
        busr_rx_session(st, 0x9E3779B9u * w->nonces + 1u); /* the firmware draws a new nonce */
        w->host_fv = st->fv_last; /* nothing sent in the new session */
    } else if (session != 0u && st->nonce == nonce) {
        check((int32_t)(st->fv_last - fv_last) >= 0); /* never back within a session */
    }
    if (id == busr_estop_can_id(w->cfg.robot) && res == BUSR_RX_ACCEPTED && (frame[1] >> 4) == BUSR_ESTOP_STOP) {
        check(st->estop == 1u);
    }
    check_output(st);
}

static record_t *new_record(world_t *w, unsigned kind, uint32_t fv)
{
    record_t *r = &w->rec[w->next];
    w->next = (w->next + 1u) % RECORDS;
    memset(r, 0, sizeof *r);
    r->used = 1u;
    r->kind = (uint8_t)kind;
    r->nonce = w->st.nonce;
    r->fv = fv;
    return r;
}

static void host_step(world_t *w, uint8_t arg, uint32_t seed)
{
    uint32_t fv;
    record_t *r;
    unsigned k;
    w->now += BUSR_CONTROL_PERIOD_US;
    fv = host_fresh(w, (arg >> 3) & 3u);
    r = new_record(w, KIND_STEP, fv);
    w->host_fv = fv;
    pack_thrust(fv & 0xFu, seed, w->cfg.robot, r->frame[0]);
    pack_servo(fv & 0xFu, seed, w->cfg.robot, r->frame[1]);
    busr_auth_cmd_sign(&w->key, w->cfg.robot, w->st.nonce, fv, r->frame[0], r->frame[1], r->frame[2]);
    for (k = 0u; k < 3u; k++) {
        if (arg & (1u << k)) {
            deliver(w, frame_id(w, r, k), r->frame[k]);
        }
    }
}

static void host_reset(world_t *w, uint8_t arg)
{
    uint32_t fv = host_fresh(w, 0u);
    record_t *r = new_record(w, KIND_RESET, fv);
    busr_estop_raw_t e = {0u, 0u, 0u, 0u};
    w->host_fv = fv;
    e.counter = fv & 0xFu;
    e.action = BUSR_ESTOP_RESET;
    busr_estop_pack(&e, r->frame[0]);
    busr_secoc_mac(&w->key, busr_estop_can_id(w->cfg.robot), w->st.nonce, fv, &r->frame[0][1], 1u,
                   &r->frame[0][2]);
    r->frame[0][0] = busr_e2e_crc(busr_estop_can_id(w->cfg.robot), r->frame[0]);
    if (arg & 1u) {
        deliver(w, frame_id(w, r, 0u), r->frame[0]);
    }
}

static void host_sync(world_t *w, uint8_t arg)
{
    record_t *r = new_record(w, KIND_SYNC, 0u);
    busr_auth_sync_t m = {0u};
    (void)busr_auth_sync_encode(&m, w->cfg.robot, 0u, r->frame[0]);
    busr_secoc_mac(&w->key, busr_auth_sync_can_id(w->cfg.robot), w->st.nonce, 0u, NULL, 0u, &r->frame[0][2]);
    r->frame[0][0] = busr_e2e_crc(busr_auth_sync_can_id(w->cfg.robot), r->frame[0]);
    if (arg & 1u) {
        deliver(w, frame_id(w, r, 0u), r->frame[0]);
    }
}

static uint32_t forged_id(const world_t *w, uint8_t which)
{
    switch (which % 6u) {
    case 0: return busr_thrust_cmd_can_id(w->cfg.robot);
    case 1: return busr_servo_cmd_can_id(w->cfg.robot);
    case 2: return busr_auth_cmd_can_id(w->cfg.robot);
    case 3: return busr_estop_can_id(w->cfg.robot);
    case 4: return busr_auth_sync_can_id(w->cfg.robot);
    default: return busr_estop_can_id(BUSR_BROADCAST);
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *in, size_t n)
{
    static world_t w; /* large: off the stack; every field set below */
    size_t i = 1u;
    if (n == 0u) {
        return 0;
    }
    memset(&w, 0, sizeof w);
    busr_cmac_init(&w.key, fuzz_key);
    w.cfg.robot = (uint8_t)(1u + in[0] % BUSR_MAX_ROBOT);
    w.cfg.max_delta = (uint8_t)(1u + ((in[0] >> 4) & 7u));
    w.cfg.timeout_us = BUSR_DEFAULT_TIMEOUT_US;
    w.cfg.key = &w.key;
    w.cfg.window = BUSR_DEFAULT_WINDOW;
    busr_rx_init(&w.st);
    w.nonces = 1u;
    busr_rx_session(&w.st, 0x9E3779B9u + 1u);
    w.host_fv = w.st.fv_last;
    while (i < n) {
        uint8_t op = in[i++];
        uint8_t arg = (uint8_t)(op >> 3);
        switch (op & 7u) {
        case 0:
            if (i + 2u > n) {
                return 0;
            }
            host_step(&w, arg, (uint32_t)in[i] | ((uint32_t)in[i + 1u] << 8));
            i += 2u;
            break;
        case 1: {
            const record_t *r;
            if (i + 1u > n) {
                return 0;
            }
            r = &w.rec[in[i] % RECORDS];
            if (r->used) {
                unsigned which = r->kind == KIND_STEP ? (in[i] >> 4) % 3u : 0u;
                deliver(&w, frame_id(&w, r, which), r->frame[which]);
            }
            i += 1u;
            break;
        }
        case 2: {
            uint8_t frame[BUSR_DLC];
            uint32_t id;
            if (i + 1u + BUSR_DLC > n) {
                return 0;
            }
            id = forged_id(&w, in[i]);
            memcpy(frame, &in[i + 1u], BUSR_DLC);
            frame[0] = busr_e2e_crc(id, frame);
            deliver(&w, id, frame);
            i += 1u + BUSR_DLC;
            break;
        }
        case 3: {
            const record_t *r;
            if (i + 3u > n) {
                return 0;
            }
            r = &w.rec[in[i] % RECORDS];
            if (r->used && in[i + 2u] != 0u) {
                unsigned which = r->kind == KIND_STEP ? (in[i] >> 4) % 3u : 0u;
                uint32_t id = frame_id(&w, r, which);
                uint8_t frame[BUSR_DLC];
                memcpy(frame, r->frame[which], BUSR_DLC);
                frame[1u + in[i + 1u] % 7u] ^= in[i + 2u];
                frame[0] = busr_e2e_crc(id, frame);
                deliver(&w, id, frame);
            }
            i += 3u;
            break;
        }
        case 4:
            if (i + 2u > n) {
                return 0;
            }
            w.now += ((uint32_t)in[i] | ((uint32_t)in[i + 1u] << 8)) * 64u;
            (void)busr_rx_poll(&w.st, &w.cfg, w.now);
            check_output(&w.st);
            i += 2u;
            break;
        case 5: {
            busr_estop_raw_t e = {0u, 0u, 0u, 0u};
            uint8_t frame[BUSR_DLC];
            e.counter = arg & 0xFu;
            e.action = BUSR_ESTOP_STOP;
            busr_estop_pack(&e, frame);
            frame[0] = busr_e2e_crc(busr_estop_can_id(w.cfg.robot), frame);
            deliver(&w, busr_estop_can_id(w.cfg.robot), frame);
            break;
        }
        case 6:
            host_reset(&w, arg);
            break;
        default:
            host_sync(&w, arg);
            break;
        }
    }
    return 0;
}
