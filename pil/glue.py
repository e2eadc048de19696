"""C glue between the PIL server (firmware/common/pil_server.c) and the generated controller.

Emits ``pil_glue.h`` / ``pil_glue.c`` for one build: unpack the parameters and inputs from the
wire (``sil.layout``), call ``busr_step``, pack the outputs and next state.  Field for field from
``codegen.structs``, so the C and the host agree by construction (and the hello's layout hash
checks it at run time).  No arithmetic: values are copied as raw bits.
"""

from __future__ import annotations

from busr.numeric import Backend
from sil.layout import INT_BYTES, Codec, WireLayout

KIND = {"f64": 0, "f32": 1}


def numeric_kind(b: Backend) -> int:
    return 2 if b.kind == "fixed" else KIND[b.name]


def render(b: Backend, lay: WireLayout, max_robots: int) -> dict[str, str]:
    """{"pil_glue.h": ..., "pil_glue.c": ...}."""
    frac = getattr(b, "frac_bits", 0)
    record = max(lay.params.size, lay.inputs.size, lay.result_size)
    header = f"""/* pil_glue.h: PIL wire layout of this build ({b.name}).  Written by pil/glue.py. */
#ifndef BUSR_PIL_GLUE_H
#define BUSR_PIL_GLUE_H

#include <stddef.h>
#include <stdint.h>

#include "busr_controller.h"

#define PIL_NUMERIC_KIND {numeric_kind(b)}u
#define PIL_VALUE_BYTES {b.bits_width // 8}u
#define PIL_FRAC_BITS {frac}u
#define PIL_MAX_ROBOTS {max_robots}u
#define PIL_PARAMS_BYTES {lay.params.size}u
#define PIL_INPUTS_BYTES {lay.inputs.size}u
#define PIL_RESULT_BYTES {lay.result_size}u
#define PIL_MAX_RECORD {record}u
#define PIL_LAYOUT_HASH 0x{lay.digest():08x}u

/* Sets robot's parameters from PIL_PARAMS_BYTES raw bytes and resets its state: 0, or -1. */
int pil_glue_set_params(unsigned robot, const uint8_t *raw, size_t n);
/* One step of robot from PIL_INPUTS_BYTES raw bytes; writes outputs then state to out and
 * returns PIL_RESULT_BYTES, or -1 (length) / -2 (robot without parameters). */
long pil_glue_step(unsigned robot, const uint8_t *in, size_t n, uint8_t *out);
/* Resets robot's state to the initial state (its parameters stay): 0, or -1 without them. */
int pil_glue_reset(unsigned robot);
/* The outputs of the last step (for the deployment hooks). */
const busr_outputs *pil_glue_outputs(void);

#endif
"""
    rd = "rd64" if b.bits_width == 64 else "rd32"
    wr = "wr64" if b.bits_width == 64 else "wr32"
    rtype = "uint64_t" if b.bits_width == 64 else "uint32_t"
    body = [
        f"/* pil_glue.c: PIL wire layout of this build ({b.name}).  Written by pil/glue.py. */",
        '#include "pil_glue.h"',
        "",
        "#include <string.h>",
        "",
        '#include "pil_server.h"',
        "",
        "static busr_params params[PIL_MAX_ROBOTS];",
        "static busr_state state[PIL_MAX_ROBOTS];",
        "static uint8_t ready[PIL_MAX_ROBOTS];",
        "static busr_inputs inputs;",
        "static busr_outputs outputs;",
        "",
        "static uint32_t rd32(const uint8_t *p)",
        "{",
        "    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) |",
        "           ((uint32_t)p[3] << 24);",
        "}",
        "",
        "static void wr32(uint8_t *p, uint32_t v)",
        "{",
        "    p[0] = (uint8_t)v;",
        "    p[1] = (uint8_t)(v >> 8);",
        "    p[2] = (uint8_t)(v >> 16);",
        "    p[3] = (uint8_t)(v >> 24);",
        "}",
        "",
    ]
    if b.bits_width == 64:
        body += [
            "static uint64_t rd64(const uint8_t *p)",
            "{",
            "    return (uint64_t)rd32(p) | ((uint64_t)rd32(p + 4) << 32);",
            "}",
            "",
            "static void wr64(uint8_t *p, uint64_t v)",
            "{",
            "    wr32(p, (uint32_t)v);",
            "    wr32(p + 4, (uint32_t)(v >> 32));",
            "}",
            "",
        ]
    body += [
        f"static busr_real real_of({rtype} u)",
        "{",
        "    busr_real v;",
        "    memcpy(&v, &u, sizeof v);",
        "    return v;",
        "}",
        "",
        f"static {rtype} bits_of(busr_real v)",
        "{",
        f"    {rtype} u;",
        "    memcpy(&u, &v, sizeof u);",
        "    return u;",
        "}",
        "",
        '_Static_assert(sizeof(busr_real) == PIL_VALUE_BYTES, "pil: value size differs from the layout");',
        "",
    ]

    def unpack(c: Codec, var: str, src: str) -> list[str]:
        lines, off = [], 0
        for x in c.scalars:
            if x.real:
                lines.append(f"    {var}->{x.path} = real_of({rd}({src} + {off}));")
                off += c.real_bytes
            else:
                lines.append(f"    {var}->{x.path} = (int32_t){'rd32'}({src} + {off});")
                off += INT_BYTES
        return lines

    def pack(c: Codec, var: str, dst: str, start: int) -> list[str]:
        lines, off = [], start
        for x in c.scalars:
            if x.real:
                lines.append(f"    {wr}({dst} + {off}, bits_of({var}->{x.path}));")
                off += c.real_bytes
            else:
                lines.append(f"    wr32({dst} + {off}, (uint32_t){var}->{x.path});")
                off += INT_BYTES
        return lines

    body += [
        "int pil_glue_set_params(unsigned robot, const uint8_t *raw, size_t n)",
        "{",
        "    if (robot >= PIL_MAX_ROBOTS || n != PIL_PARAMS_BYTES) {",
        "        return -1;",
        "    }",
        "    busr_params *p = &params[robot];",
        *unpack(lay.params, "p", "raw"),
        "    if (p->n_neighbours < 0 || p->n_neighbours > BUSR_MAX_NEIGHBOURS) {",
        "        return -1;",
        "    }",
        "    busr_initial_state(&state[robot]);",
        "    ready[robot] = 1;",
        "    return 0;",
        "}",
        "",
        "long pil_glue_step(unsigned robot, const uint8_t *in, size_t n, uint8_t *out)",
        "{",
        "    if (robot >= PIL_MAX_ROBOTS || !ready[robot]) {",
        "        return -2;",
        "    }",
        "    if (n != PIL_INPUTS_BYTES) {",
        "        return -1;",
        "    }",
        "    busr_inputs *i = &inputs;",
        *unpack(lay.inputs, "i", "in"),
        "    pil_mark_begin();",
        "    busr_step(&params[robot], &state[robot], &inputs, &outputs);",
        "    pil_mark_end();",
        "    const busr_outputs *o = &outputs;",
        "    const busr_state *s = &state[robot];",
        *pack(lay.outputs, "o", "out", 0),
        *pack(lay.state, "s", "out", lay.outputs.size),
        "    return (long)PIL_RESULT_BYTES;",
        "}",
        "",
        "int pil_glue_reset(unsigned robot)",
        "{",
        "    if (robot >= PIL_MAX_ROBOTS || !ready[robot]) {",
        "        return -1;",
        "    }",
        "    busr_initial_state(&state[robot]);",
        "    return 0;",
        "}",
        "",
        "const busr_outputs *pil_glue_outputs(void) { return &outputs; }",
        "",
    ]
    return {"pil_glue.h": header, "pil_glue.c": "\n".join(body)}
