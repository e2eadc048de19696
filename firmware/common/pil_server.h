/* Processor-in-the-loop server: answers the host's framed requests (busr_frame_*: COBS + CRC-16) over any byte
 * transport.  Messages (first payload byte; all integers little endian):
 *   'H'                          -> 'h' u8 version, u8 kind (0 f64, 1 f32, 2 fixed), u8 value
 *                                   bytes, u8 frac bits, u16 max robots, u16 max payload,
 *                                   u32 layout hash, target name (ASCII)
 *   'E' bytes                    -> 'e' bytes (link check)
 *   'F' u32 a, u32 b (float32)   -> 'f' u32 sqrtf(a) / b, u32 a * b + a, u32 CPACR (FPU check)
 *   'P' u8 robot, params         -> 'p' u8 robot, u8 status (0 ok); also resets the state
 *   'S' u32 step, u8 count, count x (u8 robot, u16 len, inputs)
 *                                -> 's' u32 step, u8 count, count x (u8 robot, u16 len, outputs
 *                                   then next state)
 *   'Q' u8 code                  -> 'q', then the server returns code
 * A request that cannot be served gets 'x' u8 error (pil_error_t). */
#ifndef BUSR_PIL_SERVER_H
#define BUSR_PIL_SERVER_H

#include <stddef.h>
#include <stdint.h>

#define PIL_PROTOCOL_VERSION 1u

typedef enum {
    PIL_ERR_FRAME = 1,   /* bad CRC, COBS or overflow */
    PIL_ERR_UNKNOWN = 2, /* unknown request type */
    PIL_ERR_LENGTH = 3,  /* request length does not match the layout */
    PIL_ERR_ROBOT = 4,   /* robot index out of range or without parameters */
    PIL_ERR_NO_CONTROLLER = 5,
} pil_error_t;

typedef struct {
    int (*read_byte)(void *ctx);                              /* blocking; -1 at end of input */
    void (*write)(void *ctx, const uint8_t *data, size_t n);
    void *ctx;
    const char *target;
    void (*after_step)(void *ctx, unsigned robot); /* optional: deployment acts on the outputs */
} pil_transport_t;

/* Writes the 'h' reply (at most PIL_HELLO_MAX bytes) of an image holding max_robots robots and
 * accepting requests of max_payload bytes; returns its length. */
#define PIL_HELLO_MAX 45u
size_t pil_hello(uint8_t *out, const char *target, unsigned max_robots, unsigned max_payload);

/* Serves requests until 'Q' (returns its code) or the end of input (returns -1). */
int pil_serve(const pil_transport_t *t);

/* Called by the glue right before and right after the controller step: the instruction
 * counter (benchmarks/target_cost.py) counts what runs between them. */
void pil_mark_begin(void);
void pil_mark_end(void);

#endif
