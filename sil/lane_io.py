"""The fleet's lane glue in C: numpy columns into and out of arrays of controller structs.

A batch step holds each scalar of a struct (``pos[0]``, ``thrust[2]``, ...) as one column, an
array with one value per lane (or one value for every lane).  ``StructColumns`` knows where
each scalar sits in the C struct of one build (offsets from cffi, via ``sil.layout``), and one
call of the helper ``sil/c/lane_io.c`` writes every column into the struct array
(``scatter``) or compares every column with it as raw bits, counting per lane (``compare``):
one pass per column in C instead of one strided numpy assignment per scalar and field.

A column's values must already have their field's type: float32 or float64 for a real field
of that type, bool, int32 or int64 for an int32 field (fixed-point reals and integers: written,
their low 32 bits; compared, the value itself, so one beyond int32 differs).  Python numbers
are converted to the field's type, as a numpy assignment would; an array of another type is a
``TypeError`` (a type leak in the reference).
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import cache
from importlib import resources
from types import ModuleType
from typing import Any

import numpy as np

from busr.numeric.structs import MAXN, Struct
from codegen.targets import TARGETS
from sil.cmodule import cached_module
from sil.layout import Layout, Scalar, scalars

_KIND = {np.dtype(bool): 0, np.dtype(np.int32): 1, np.dtype(np.int64): 2, np.dtype(np.float32): 3,
         np.dtype(np.float64): 4}  # fmt: skip
_ACCEPTS = {np.dtype(np.float32): (np.dtype(np.float32),), np.dtype(np.float64): (np.dtype(np.float64),),
            np.dtype(np.int32): (np.dtype(bool), np.dtype(np.int32), np.dtype(np.int64))}  # fmt: skip
_SOURCES = ("lane_io.h", "lane_io.c")
_CDEF = """
typedef struct { const void *src; ptrdiff_t stride; int src_kind; size_t offset; } sil_column;
void sil_scatter(size_t lanes, void *structs, size_t size, const sil_column *columns, size_t count);
int64_t sil_compare(size_t lanes, const void *structs, size_t size, const sil_column *columns,
                    size_t count, int64_t *per_lane);
"""


@cache
def module() -> ModuleType:
    """The helper's cffi module (built once, cached by content like the controller builds)."""
    files = {name: (resources.files("sil") / "c" / name).read_text(encoding="utf-8") for name in _SOURCES}
    _key, _path, mod = cached_module(
        "_busr_sil_lane_io", files, ["lane_io.c"], _CDEF, '#include "lane_io.h"', TARGETS["host"].flags, "sil"
    )
    return mod


class StructColumns:
    """The scalars of struct ``s`` (C type ``cname`` of a build's ``layout``) as columns."""

    def __init__(self, layout: Layout, cname: str, s: Struct, slots: int | None = None) -> None:
        """``slots``: neighbour slots that hold values (the rest keep what they held); default
        every slot of the build."""
        self.mod = module()
        self.dtype = layout.dtype(cname)
        self.cname = cname
        slots = layout.max_neighbours if slots is None else slots
        self.scalars: list[Scalar] = [
            x for x in scalars(s, layout.max_neighbours) if not _in_unused_slot(x, s, slots)
        ]
        placed = [self._field(x) for x in self.scalars]
        self.field_dtypes = [dt for _, dt in placed]
        self._columns = self.mod.ffi.new("sil_column[]", max(1, len(self.scalars)))
        for k, (offset, _) in enumerate(placed):
            self._columns[k].offset = offset

    def _field(self, x: Scalar) -> tuple[int, np.dtype]:
        """Byte offset and element type of scalar ``x`` in the struct."""
        dt, offset = self.dtype, 0
        for a in x.attrs:
            sub, off = dt.fields[a][:2]
            offset += off
            dt = sub
        base = dt.base
        if x.index:
            flat = int(np.ravel_multi_index(x.index, dt.shape))
            offset += flat * base.itemsize
        return offset, base

    def values(self, obj: Any) -> list[Any]:
        """The value of every scalar of dataclass ``obj``, in column order."""
        out = []
        for x in self.scalars:
            v: Any = obj
            for a in x.attrs:
                v = getattr(v, a)
            for i in x.index:
                v = v[i]
            out.append(v)
        return out

    def _bind(self, values: Sequence[Any], lanes: int) -> list[Any]:
        """Fill the column table with ``values``; returns what must stay alive for the call."""
        ffi = self.mod.ffi
        keep = []
        for k, (v, fdt) in enumerate(zip(values, self.field_dtypes, strict=True)):
            if isinstance(v, np.ndarray) and v.ndim == 1:
                if v.shape[0] != lanes:
                    raise ValueError(f"{self.scalars[k].name}: {v.shape[0]} values for {lanes} lanes")
                if v.dtype not in _ACCEPTS[fdt]:
                    raise self._type_error(k, fdt, v)
                stride = v.strides[0]
            else:
                v = np.asarray(v)
                if v.dtype not in _ACCEPTS[fdt]:
                    if v.ndim or v.dtype.kind not in "biuf":
                        raise self._type_error(k, fdt, v)
                    v = np.asarray(v.item(), dtype=fdt)  # a Python number: the field's type, as numpy would
                v = v.reshape(1)
                stride = 0
            col = self._columns[k]
            if v.flags.c_contiguous:
                buf = ffi.from_buffer(v)
                col.src = buf
                keep.append(buf)
            else:
                col.src = ffi.cast("void *", v.__array_interface__["data"][0])
                keep.append(v)
            col.stride = stride
            col.src_kind = _KIND[v.dtype]
        return keep

    def _type_error(self, k: int, field: np.dtype, v: np.ndarray) -> TypeError:
        return TypeError(f"{self.cname}.{self.scalars[k].name} is {field}, the value is {v.dtype} {v.shape}")

    def scatter(self, structs: np.ndarray, obj: Any) -> None:
        """Write every scalar of dataclass ``obj`` into the struct array ``structs``."""
        self._check(structs)
        n = len(structs)
        keep = self._bind(self.values(obj), n)
        ffi = self.mod.ffi
        self.mod.lib.sil_scatter(
            n, ffi.from_buffer(structs), self.dtype.itemsize, self._columns, len(self.scalars)
        )
        del keep

    def compare(self, structs: np.ndarray, obj: Any, per_lane: np.ndarray) -> int:
        """Add to ``per_lane`` (int64, one per struct) how many scalars of ``obj`` differ from
        ``structs`` as raw bits; returns the total."""
        self._check(structs)
        n = len(structs)
        if per_lane.dtype != np.int64 or per_lane.shape != (n,) or not per_lane.flags.c_contiguous:
            raise TypeError("per_lane must be a contiguous int64 array of one count per struct")
        keep = self._bind(self.values(obj), n)
        ffi = self.mod.ffi
        total = self.mod.lib.sil_compare(
            n, ffi.from_buffer(structs), self.dtype.itemsize, self._columns, len(self.scalars),
            ffi.cast("int64_t *", ffi.from_buffer(per_lane)),
        )  # fmt: skip
        del keep
        return int(total)

    def _check(self, structs: np.ndarray) -> None:
        if structs.dtype != self.dtype or not structs.flags.c_contiguous:
            raise TypeError(f"not a contiguous array of {self.cname}")


def _in_unused_slot(x: Scalar, s: Struct, slots: int) -> bool:
    """Whether scalar ``x`` is a neighbour slot at or beyond ``slots``."""
    f = next(f for f in s.fields if f.name == x.attrs[0])
    return bool(f.dims) and f.dims[0] == MAXN and len(x.attrs) == 1 and x.index[0] >= slots
