/* On-board controller mode of the deployment image (busr-onboard.elf, main.c built with
 * -DBUSR_ONBOARD): the generated controller runs on the MCU in the 50 Hz loop.
 *
 * Built with busr_config.h (-DBUSR_HAVE_CONFIG: busr codegen/firmware build/firmware export with
 * --config), the image holds its robot's parameters (the entry of busr_config_robots whose number
 * is the robot id) and steps as soon as inputs arrive; an upload replaces them.
 *
 * USART1 carries, next to the serial protocol's packets, frames (busr_frame_*, the generated COBS + CRC-16 framing) in
 * the PIL wire layout (pil/layout.py; all integers little endian):
 *   'H'                                  -> 'h' hello as in PIL (max robots 1)
 *   'E' bytes                            -> 'e' bytes
 *   'P' u8 slot (0), params              -> 'p' u8 0, u8 0; resets the controller state
 *   'S' u32 seq, u8 1, u8 slot (0), u16 len, inputs
 *                                        -> no reply: the latest inputs, stepped by the loop
 * and the loop answers every tick with telemetry:
 *   't' u32 tick, u32 seq of the inputs, u8 safe reason (safe_reason_t, 0 = outputs applied),
 *       u8 flags (ONBOARD_STEPPED, ONBOARD_RESET), u16 x 8 compare registers (us: thrusters
 *       1..4, servos 1..4), then if stepped: the outputs and next state (PIL_RESULT_BYTES)
 * A request that cannot be served gets 'x' u8 error (pil_error_t). */
#ifndef BUSR_ONBOARD_H
#define BUSR_ONBOARD_H

#include <stdint.h>

#include "busr_protocol.h"

#define ONBOARD_STEPPED 1u      /* busr_step ran this tick on the latest inputs */
#define ONBOARD_RESET 2u        /* the state was reset to the initial state before the step */
#define ONBOARD_TIMEOUT_TICKS BUSR_DEFAULT_TIMEOUT_PERIODS /* inputs older than this many loop periods: safe state */

void onboard_init(uint8_t robot);
/* One byte from USART1 received in loop tick now. */
void onboard_feed(uint8_t byte, uint32_t now);
/* The control step of loop tick now: busr_step on the latest inputs and the PWM outputs, or the
 * safe state (estop set, no parameters or inputs yet, inputs too old, controller fault); then
 * the telemetry frame. */
void onboard_tick(uint32_t now, int estop);
/* BUSR_WD_* of the input watchdog (for the status heartbeat). */
uint8_t onboard_wd_state(void);

#endif
