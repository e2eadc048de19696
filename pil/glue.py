"""C glue between the PIL server (firmware/common/pil_server.c) and the generated controller.

Renders ``pil_glue.h`` / ``pil_glue.c`` for one build from ``pil/templates``: unpack the
parameters and inputs from the wire (``sil.layout``), call ``busr_step``, pack the outputs and
next state.  The rows come from the struct model, so the C and the host agree by construction
(and the hello's layout hash checks it at run time).  No arithmetic: values are copied as raw
bits.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from busr.numeric.backends import Backend
from codegen.templating import environment
from sil.layout import INT_BYTES, Codec, WireLayout

KIND = {"f64": 0, "f32": 1}
TEMPLATES = Path(__file__).parent / "templates"


def numeric_kind(b: Backend) -> int:
    return 2 if b.kind == "fixed" else KIND[b.name]


def _rows(c: Codec, start: int = 0) -> list[dict[str, Any]]:
    """(C path, byte offset, real?) of every scalar of ``c`` in wire order."""
    rows, off = [], start
    for x in c.scalars:
        rows.append({"path": x.path, "offset": off, "real": x.real})
        off += c.real_bytes if x.real else INT_BYTES
    return rows


def render(b: Backend, lay: WireLayout, max_robots: int) -> dict[str, str]:
    """{"pil_glue.h": ..., "pil_glue.c": ...}."""
    env = environment(TEMPLATES)
    wide = b.bits_width == 64
    ctx = {
        "numeric": b.name,
        "kind": numeric_kind(b),
        "value_bytes": b.bits_width // 8,
        "frac_bits": getattr(b, "frac_bits", 0),
        "max_robots": max_robots,
        "params_bytes": lay.params.size,
        "inputs_bytes": lay.inputs.size,
        "result_bytes": lay.result_size,
        "max_record": max(lay.params.size, lay.inputs.size, lay.result_size),
        "layout_hash": lay.digest(),
        "raw_type": "uint64_t" if wide else "uint32_t",
        "rd": "rd64" if wide else "rd32",
        "wr": "wr64" if wide else "wr32",
        "params": _rows(lay.params),
        "inputs": _rows(lay.inputs),
        "outputs": _rows(lay.outputs),
        "state": _rows(lay.state, lay.outputs.size),
    }
    return {name: env.get_template(f"{name}.j2").render(ctx) for name in ("pil_glue.h", "pil_glue.c")}
