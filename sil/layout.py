"""Layouts of the generated C structs, all derived from the one struct model (``busr.numeric.structs``).

- numpy views: a structured dtype laid out exactly as the compiler laid out each struct (field
  offsets and sizes from cffi), so a numpy array *is* an array of C structs: SIL fills inputs
  and parameters with the reference's typed values bit for bit and reads results back as raw
  bit patterns (``Layout``, ``pack``);
- the flat list of scalars of a struct (``scalars``): what the comparator
  names and what the PIL link carries;
- the PIL wire layout (``WireLayout``): every scalar in declaration order as raw little-endian
  bits; ``pil.glue`` emits the C that unpacks and packs the same fields.
"""

from __future__ import annotations

import hashlib
import struct
from dataclasses import dataclass
from itertools import product
from typing import Any

import numpy as np

from busr.control.controller import RobotInputs, RobotOutputs, RobotParams, RobotState
from busr.numeric.backends import Backend
from busr.numeric.structs import MAXN, REAL, Struct, describe, resolved_dims

PARAMS = describe(RobotParams)
STATE = describe(RobotState)
INPUTS = describe(RobotInputs)
OUTPUTS = describe(RobotOutputs)

_NUMPY = {"double": np.float64, "float": np.float32, "int32_t": np.int32, "int": np.int32}
_BITS = {8: np.uint64, 4: np.uint32}
INT_BYTES = 4


@dataclass(frozen=True)
class Scalar:
    """One scalar of a struct, nested structs expanded, e.g. ``alloc.f_max``, ``thrust[2]``."""

    path: str  # C access path below the struct
    attrs: tuple[str, ...]  # attribute chain on the Python object
    index: tuple[int, ...]
    real: bool

    @property
    def name(self) -> str:
        return self.path

    @property
    def field(self) -> str:
        return self.attrs[-1]


def scalars(s: Struct, max_neighbours: int, prefix: str = "", attrs: tuple[str, ...] = ()) -> list[Scalar]:
    """Every scalar of struct ``s`` in declaration order, nested structs expanded."""
    out: list[Scalar] = []
    for f in s.fields:
        if f.nested is not None:
            out += scalars(describe(f.nested), max_neighbours, f"{prefix}{f.name}.", (*attrs, f.name))
            continue
        for ix in product(*(range(d) for d in resolved_dims(f, max_neighbours))):
            suffix = "".join(f"[{i}]" for i in ix)
            out.append(Scalar(f"{prefix}{f.name}{suffix}", (*attrs, f.name), ix, f.ctype == REAL))
    return out


def _value(obj: Any, x: Scalar) -> Any:
    """The scalar ``x`` of dataclass ``obj`` (None for an unused neighbour slot)."""
    v: Any = obj
    for a in x.attrs:
        v = getattr(v, a)
    for i in x.index:
        if i >= len(v):
            return None
        v = v[i]
    return v


def check_fields(s: Struct, obj: Any) -> None:
    """Dataclass ``obj`` is of the struct model's class (so C and Python fields agree)."""
    if type(obj) is not s.cls:
        raise TypeError(f"{s.name} holds {s.cls.__name__}, not {type(obj).__name__}")


class Layout:
    """numpy dtypes of the structs of one cffi build."""

    def __init__(self, ffi: Any, max_neighbours: int) -> None:
        self.ffi = ffi
        self.max_neighbours = max_neighbours
        self._dtypes: dict[tuple[str, bool], np.dtype] = {}

    def dtype(self, cname: str, bits: bool = False) -> np.dtype:
        """The structured dtype of C type ``cname`` (``bits``: unsigned raw patterns instead)."""
        key = (cname, bits)
        if key not in self._dtypes:
            self._dtypes[key] = self._struct(self.ffi.typeof(cname), bits)
        return self._dtypes[key]

    def _struct(self, ctype: Any, bits: bool) -> np.dtype:
        names, formats, offsets = [], [], []
        for name, fld in ctype.fields:
            names.append(name)
            formats.append(self._field(fld.type, bits))
            offsets.append(fld.offset)
        return np.dtype(
            {"names": names, "formats": formats, "offsets": offsets, "itemsize": self.ffi.sizeof(ctype)}
        )

    def _field(self, t: Any, bits: bool) -> Any:
        if t.kind == "primitive":
            base = np.dtype(_NUMPY[t.cname])
            return np.dtype(_BITS[base.itemsize]) if bits else base
        if t.kind == "array":
            shape = []
            while t.kind == "array":
                shape.append(t.length)
                t = t.item
            return (self._field(t, bits), tuple(shape))
        if t.kind == "struct":
            return self._struct(t, bits)
        raise TypeError(f"unsupported C field type {t.cname}")

    def array(self, cname: str, n: int) -> np.ndarray:
        """n zeroed structs of C type ``cname``."""
        return np.zeros(n, dtype=self.dtype(cname))

    def pointer(self, cname: str, arr: np.ndarray) -> Any:
        """A C pointer to the first struct of ``arr`` (the caller keeps ``arr`` alive)."""
        if arr.dtype != self.dtype(cname) or not arr.flags.c_contiguous:
            raise TypeError(f"not a contiguous array of {cname}")
        return self.ffi.cast(f"{cname} *", arr.ctypes.data)

    def bits_view(self, cname: str, arr: np.ndarray) -> np.ndarray:
        """``arr`` seen as raw bit patterns."""
        return arr.view(self.dtype(cname, bits=True))


def pack(arr: np.ndarray, i: int, obj: Any) -> None:
    """Write dataclass ``obj`` (parameters, state or inputs) into struct ``arr[i]``, bit for bit.
    Unused neighbour slots keep what they held (zero in a fresh array)."""
    s = describe(type(obj))
    for f in s.fields:
        v = getattr(obj, f.name)
        if f.nested is not None:
            sub = arr[f.name]
            for g in describe(f.nested).fields:
                w = getattr(v, g.name)
                sub[g.name][i] = int(w) if isinstance(w, bool) else w
        elif f.dims and f.dims[0] == MAXN:
            if len(v):
                arr[f.name][i][: len(v)] = [list(x) if isinstance(x, list | tuple) else x for x in v]
        elif f.dims:
            arr[f.name][i] = list(v)
        else:
            arr[f.name][i] = int(v) if isinstance(v, bool) else v


def real_dtype(b: Backend) -> type:
    """numpy type of one backend value."""
    return {"double": np.float64, "float": np.float32, "int32_t": np.int32}[b.c_type]


def uint_dtype(b: Backend) -> type:
    """numpy type of one backend value's raw bits."""
    return _BITS[np.dtype(real_dtype(b)).itemsize]


class Codec:
    """Raw-bit packing of one struct for one backend (the PIL wire format)."""

    def __init__(self, b: Backend, s: Struct, max_neighbours: int) -> None:
        self.b = b
        self.struct = s
        self.scalars = scalars(s, max_neighbours)
        self.real_bytes = b.bits_width // 8
        real = "Q" if self.real_bytes == 8 else "I"
        self.format = struct.Struct("<" + "".join(real if x.real else "I" for x in self.scalars))
        self.size = self.format.size

    def pack(self, obj: Any) -> bytes:
        """The raw bits of dataclass ``obj`` in wire order (unused neighbour slots are zero)."""
        check_fields(self.struct, obj)
        return self.format.pack(*(self._raw(obj, x) for x in self.scalars))

    def unpack_bits(self, data: bytes | memoryview) -> tuple[int, ...]:
        """Raw bit patterns (unsigned) of every scalar."""
        return self.format.unpack(data)

    def _raw(self, obj: Any, x: Scalar) -> int:
        v = _value(obj, x)
        if v is None:
            return 0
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
        Codec(b, PARAMS, max_neighbours),
        Codec(b, INPUTS, max_neighbours),
        Codec(b, OUTPUTS, max_neighbours),
        Codec(b, STATE, max_neighbours),
    )
