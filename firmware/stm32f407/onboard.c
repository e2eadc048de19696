/* On-board controller mode (see onboard.h).  The controller is the generated busr_step behind
 * the PIL glue (raw bits in, raw bits out); the outputs become THRUST_CMD / SERVO_CMD codes
 * through the generated protocol encoder, exactly as the Jetson quantises them, and drive the
 * PWM with the command node's mapping.  Static buffers only. */
#include "onboard.h"

#include <string.h>

#include "board.h"
#include "busr_protocol.h"
#include "pil_glue.h"
#include "pil_server.h"
#ifdef BUSR_HAVE_CONFIG
#include "busr_config.h" /* the scenario's parameters, built in: no upload needed */
#if BUSR_CONFIG_STEP_US != BUSR_CONTROL_PERIOD_US
#error "busr_config.h: the scenario's control step is not the firmware's control period (BUSR_CONTROL_PERIOD_US)"
#endif
#endif

#define SLOT 0u
#define S_HEADER 9u                   /* 'S' u32 seq, u8 count, u8 slot, u16 len */
#define P_REQUEST (2u + PIL_PARAMS_BYTES)
#define S_REQUEST (S_HEADER + PIL_INPUTS_BYTES)
#define ECHO_MAX 64u
#define MAX3(a, b, c) ((a) > (b) ? ((a) > (c) ? (a) : (c)) : ((b) > (c) ? (b) : (c)))
#define REQ_CAP MAX3(P_REQUEST, S_REQUEST, ECHO_MAX)
#define TLM_HEADER 27u                /* 't' u32, u32, u8, u8, 8 x u16 */
#define RESP_CAP MAX3(TLM_HEADER + PIL_RESULT_BYTES, PIL_HELLO_MAX, ECHO_MAX)

static uint8_t req[BUSR_FRAME_RX_CAP(REQ_CAP)]; /* COBS bytes, decoded in place */
static uint8_t resp[RESP_CAP];
static uint8_t tx[BUSR_FRAME_WIRE_MAX(RESP_CAP)];
static uint8_t inputs_raw[PIL_INPUTS_BYTES];
static busr_frame_rx_t frx;

static struct {
    uint8_t robot;
    uint8_t have_params;
    uint8_t have_inputs;
    uint8_t need_reset;
    uint8_t wd_state;
    uint32_t in_tick;
    uint32_t in_seq;
} ob;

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

static void send(size_t n)
{
    usart1_write(tx, busr_frame_encode(resp, n, tx));
}

static void send_error(pil_error_t e)
{
    resp[0] = 'x';
    resp[1] = (uint8_t)e;
    send(2);
}

void onboard_init(uint8_t robot)
{
    busr_frame_rx_init(&frx, req, sizeof req);
    frx.max_len = REQ_CAP + BUSR_FRAME_CRC_BYTES;
    memset(&ob, 0, sizeof ob);
    ob.robot = robot;
    ob.need_reset = 1;
    ob.wd_state = BUSR_WD_WAITING;
#ifdef BUSR_HAVE_CONFIG
    for (unsigned i = 0; i < BUSR_CONFIG_ROBOTS; i++) {
        if (busr_config_robot_numbers[i] == robot && pil_glue_load(SLOT, busr_config_robots[i]) == 0) {
            ob.have_params = 1; /* an upload ('P') still replaces them */
        }
    }
#endif
}

static void params(size_t n)
{
    if (n != P_REQUEST || req[1] != SLOT) {
        send_error(n != P_REQUEST ? PIL_ERR_LENGTH : PIL_ERR_ROBOT);
        return;
    }
    if (pil_glue_set_params(SLOT, &req[2], n - 2u) != 0) {
        ob.have_params = 0;
        send_error(PIL_ERR_LENGTH);
        return;
    }
    ob.have_params = 1;
    ob.have_inputs = 0; /* inputs of the old parameters are not stepped */
    ob.need_reset = 1;
    ob.wd_state = BUSR_WD_WAITING;
    resp[0] = 'p';
    resp[1] = SLOT;
    resp[2] = 0;
    send(3);
}

static void inputs(size_t n, uint32_t now)
{
    size_t len = (size_t)req[7] | ((size_t)req[8] << 8);
    if (n != S_REQUEST || req[5] != 1u || len != PIL_INPUTS_BYTES) {
        send_error(PIL_ERR_LENGTH);
        return;
    }
    if (req[6] != SLOT || !ob.have_params) {
        send_error(PIL_ERR_ROBOT);
        return;
    }
    memcpy(inputs_raw, &req[S_HEADER], PIL_INPUTS_BYTES);
    ob.in_seq = rd32(&req[1]);
    ob.in_tick = now;
    ob.have_inputs = 1;
}

void onboard_feed(uint8_t byte, uint32_t now)
{
    size_t n = 0;
    busr_ser_result_t r = busr_frame_rx_feed(&frx, byte, &n);
    if (r == BUSR_SER_NONE) {
        return;
    }
    if (r != BUSR_SER_FRAME) {
        send_error(PIL_ERR_FRAME);
        return;
    }
    switch (req[0]) {
    case 'H':
        send(pil_hello(resp, "stm32f407-onboard", 1u, REQ_CAP));
        break;
    case 'E':
        if (n > ECHO_MAX) {
            send_error(PIL_ERR_LENGTH);
            break;
        }
        resp[0] = 'e';
        memcpy(&resp[1], &req[1], n - 1u);
        send(n);
        break;
    case 'P':
        params(n);
        break;
    case 'S':
        inputs(n, now);
        break;
    default:
        if (req[0] >= 0x20u) {
            send_error(PIL_ERR_UNKNOWN);
        } /* else a serial protocol packet (CAN id below 0x800: low byte < 0x20), not ours */
        break;
    }
}

static double real_value(busr_real v)
{
#if PIL_NUMERIC_KIND == 2
    return (double)v / (double)(1ul << PIL_FRAC_BITS); /* raw fixed point, exact in a double */
#else
    return (double)v;
#endif
}

/* The outputs as command codes, quantised by the generated encoder (as the Jetson sends them). */
static void command_codes(const busr_outputs *o, int32_t thrust[4], int32_t servo[4])
{
    busr_thrust_cmd_t t = {real_value(o->thrust[0]), real_value(o->thrust[1]), real_value(o->thrust[2]),
                           real_value(o->thrust[3])};
    busr_servo_cmd_t s = {real_value(o->servo[0]), real_value(o->servo[1]), real_value(o->servo[2]),
                          real_value(o->servo[3])};
    uint8_t data[BUSR_DLC];
    busr_thrust_cmd_raw_t tr;
    busr_servo_cmd_raw_t sr;
    (void)busr_thrust_cmd_encode(&t, ob.robot, 0u, data);
    busr_thrust_cmd_unpack(data, &tr);
    (void)busr_servo_cmd_encode(&s, ob.robot, 0u, data);
    busr_servo_cmd_unpack(data, &sr);
    thrust[0] = (int32_t)tr.thrust_1;
    thrust[1] = (int32_t)tr.thrust_2;
    thrust[2] = (int32_t)tr.thrust_3;
    thrust[3] = (int32_t)tr.thrust_4;
    servo[0] = sr.servo_1;
    servo[1] = sr.servo_2;
    servo[2] = sr.servo_3;
    servo[3] = sr.servo_4;
}

void onboard_tick(uint32_t now, int estop)
{
    safe_reason_t why = SAFE_NONE;
    uint8_t flags = 0;
    if (ob.have_inputs) {
        int stale = now - ob.in_tick > ONBOARD_TIMEOUT_TICKS;
        ob.wd_state = stale ? BUSR_WD_EXPIRED : BUSR_WD_ACTIVE;
        why = stale ? SAFE_TIMEOUT : SAFE_NONE;
    } else {
        why = safe_state_reason() == SAFE_FAULT ? SAFE_FAULT : SAFE_BOOT;
    }
    if (estop) {
        why = SAFE_ESTOP;
    }
    if (why != SAFE_NONE) {
        safe_state_enter(why);
        ob.need_reset = 1; /* the state describes a past motion: start afresh */
    } else {
        if (ob.need_reset) {
            (void)pil_glue_reset(SLOT);
            ob.need_reset = 0;
            flags |= ONBOARD_RESET;
        }
        (void)pil_glue_step(SLOT, inputs_raw, sizeof inputs_raw, &resp[TLM_HEADER]);
        flags |= ONBOARD_STEPPED;
        const busr_outputs *o = pil_glue_outputs();
        if (o->fault != 0) {
            why = SAFE_CONTROLLER;
            safe_state_enter(why);
        } else {
            int32_t thrust[4];
            int32_t servo[4];
            command_codes(o, thrust, servo);
            pwm_apply_codes(thrust, servo);
            safe_state_clear();
        }
    }
    uint16_t us[8];
    pwm_read_us(us);
    resp[0] = 't';
    wr32(&resp[1], now);
    wr32(&resp[5], ob.in_seq);
    resp[9] = (uint8_t)why;
    resp[10] = flags;
    for (unsigned i = 0; i < 8u; i++) {
        resp[11u + 2u * i] = (uint8_t)us[i];
        resp[12u + 2u * i] = (uint8_t)(us[i] >> 8);
    }
    send(TLM_HEADER + ((flags & ONBOARD_STEPPED) ? PIL_RESULT_BYTES : 0u));
}

uint8_t onboard_wd_state(void) { return ob.wd_state; }
