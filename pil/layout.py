"""The wire layout of the PIL link: every scalar of the generated C structs, in declaration order.

Both ends are derived from ``codegen.structs`` (the one description of the C structs): the host
packs the reference's typed values field by field with it, and ``pil.glue`` emits the C that
unpacks and packs the same fields.  Values travel as raw bits, little endian: a real is the
backend's bit pattern (8 bytes for f64, 4 for f32 and fixed point), an int32 is 4 bytes.
Neighbour arrays carry all ``max_neighbours`` slots (unused slots are zero).
"""

from __future__ import annotations

import hashlib
import struct
from dataclasses import dataclass, fields, is_dataclass
from itertools import product
from typing import Any

from busr.controller import RobotInputs, RobotParams
from busr.numeric import Backend
from codegen import structs

NESTED = {s.name: s for s in (structs.ALLOC_PARAMS,)}
DERIVED = {"n_neighbours": lambda obj: len(obj.neighbour_weight)}  # C-only fields
INT_BYTES = 4


@dataclass(frozen=True)
class Scalar:
    path: str  # C access path below the struct, e.g. "alloc.f_max", "neighbour_vertex[1][0]"
    attrs: tuple[str, ...]  # attribute chain on the Python object
    index: tuple[int, ...]
    real: bool


def scalars(
    s: structs.Struct, max_neighbours: int, prefix: str = "", attrs: tuple[str, ...] = ()
) -> list[Scalar]:
    """Every scalar of struct ``s``, nested structs expanded."""
    out: list[Scalar] = []
    for f in s.fields:
        if f.ctype in NESTED:
            out += scalars(NESTED[f.ctype], max_neighbours, f"{prefix}{f.name}.", (*attrs, f.name))
            continue
        dims = [max_neighbours if d == structs.MAXN else int(d) for d in f.dims]
        for ix in product(*(range(d) for d in dims)):
            suffix = "".join(f"[{i}]" for i in ix)
            out.append(Scalar(f"{prefix}{f.name}{suffix}", (*attrs, f.name), ix, f.ctype == structs.REAL))
    return out


class Codec:
    """Raw-bit packing of one struct for one backend."""

    def __init__(self, b: Backend, s: structs.Struct, max_neighbours: int) -> None:
        self.b = b
        self.struct = s
        self.scalars = scalars(s, max_neighbours)
        self.real_bytes = b.bits_width // 8
        real = "Q" if self.real_bytes == 8 else "I"
        self.format = struct.Struct("<" + "".join(real if x.real else "I" for x in self.scalars))
        self.size = self.format.size

    def pack(self, obj: Any) -> bytes:
        """The raw bits of dataclass ``obj`` (RobotParams, RobotInputs, ...) in wire order."""
        return self.format.pack(*(self._raw(obj, x) for x in self.scalars))

    def unpack_bits(self, data: bytes | memoryview) -> tuple[int, ...]:
        """Raw bit patterns (unsigned) of every scalar."""
        return self.format.unpack(data)

    def _raw(self, obj: Any, x: Scalar) -> int:
        v: Any = obj
        for a in x.attrs:
            v = DERIVED[a](v) if a in DERIVED and not hasattr(v, a) else getattr(v, a)
        for i in x.index:
            if i >= len(v):
                return 0  # unused neighbour slot
            v = v[i]
        if x.real:
            return self.b.bits(v)
        return int(v) & 0xFFFFFFFF


@dataclass(frozen=True)
class WireLayout:
    """The codecs of one build: parameters and inputs go out, outputs then state come back."""

    params: Codec
    inputs: Codec
    outputs: Codec
    state: Codec

    @property
    def result_size(self) -> int:
        return self.outputs.size + self.state.size

    def digest(self) -> int:
        """32-bit hash of the backend and the layout, checked against the firmware's hello."""
        text = f"{self.params.b.name}|" + "|".join(
            f"{c.struct.name}:{c.real_bytes}:"
            + ",".join(x.path + ("r" if x.real else "i") for x in c.scalars)
            for c in (self.params, self.inputs, self.outputs, self.state)
        )
        return int.from_bytes(hashlib.sha256(text.encode()).digest()[:4], "little")


def wire_layout(b: Backend, max_neighbours: int) -> WireLayout:
    return WireLayout(
        Codec(b, structs.PARAMS, max_neighbours),
        Codec(b, structs.INPUTS, max_neighbours),
        Codec(b, structs.OUTPUTS, max_neighbours),
        Codec(b, structs.STATE, max_neighbours),
    )


def check_matches_reference(params: RobotParams, inputs: RobotInputs) -> None:
    """The C structs describe the Python dataclasses (same fields, same order)."""
    for obj, s in ((params, structs.PARAMS), (inputs, structs.INPUTS)):
        py = [f.name for f in fields(obj)]
        c = [f.name for f in s.fields if f.name not in DERIVED]
        if py != c:
            raise RuntimeError(f"{s.name} fields {c} differ from {type(obj).__name__} {py}: regenerate the C")
        for f in fields(obj):
            v = getattr(obj, f.name)
            if is_dataclass(v):
                sub = NESTED[next(g.ctype for g in s.fields if g.name == f.name)]
                if [g.name for g in fields(v)] != [g.name for g in sub.fields]:
                    raise RuntimeError(f"{sub.name} fields differ from {type(v).__name__}: regenerate the C")
