"""numpy views of the generated C structs, laid out exactly as the compiler laid them out.

Field offsets and sizes come from cffi (which read them from the compiled module), so a
numpy structured array of ``Layout.dtype(...)`` is an array of the C structs: the runner
fills inputs and parameters with the reference's typed values bit for bit, passes the
array's address to C, and reads results back as raw bit patterns (``bits_view``).
"""

from __future__ import annotations

from dataclasses import dataclass, fields, is_dataclass
from typing import Any

import numpy as np

from busr.controller import RobotInputs, RobotParams, RobotState
from busr.numeric import Backend
from codegen import structs

_NUMPY = {"double": np.float64, "float": np.float32, "int32_t": np.int32, "int": np.int32}
_BITS = {8: np.uint64, 4: np.uint32}


@dataclass(frozen=True)
class FlatField:
    """One scalar of a struct in declaration order, e.g. ``thrust[2]``."""

    name: str
    field: str
    index: tuple[int, ...]
    real: bool


def flat_fields(s: structs.Struct, max_neighbours: int) -> list[FlatField]:
    """Every scalar of struct ``s`` (no nested structs), named like busr.controller.named_fields."""
    out: list[FlatField] = []
    for f in s.fields:
        dims = [max_neighbours if d == structs.MAXN else int(d) for d in f.dims]
        idx = np.ndindex(*dims) if dims else [()]
        for ix in idx:
            suffix = "".join(f"[{i}]" for i in ix)
            out.append(FlatField(f.name + suffix, f.name, tuple(ix), f.ctype == structs.REAL))
    return out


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


def _set(arr: np.ndarray, i: int, name: str, value: Any) -> None:
    arr[name][i] = value


def check_fields(dtype: np.dtype, obj: Any, extra: tuple[str, ...] = ()) -> None:
    """The C struct has exactly the fields of dataclass ``obj`` (plus ``extra``), in order."""
    py = [f.name for f in fields(obj)]
    c = [name for name in dtype.names if name not in extra]
    if c != py:
        raise RuntimeError(
            f"generated C struct fields {c} differ from {type(obj).__name__} fields {py}: regenerate the C"
        )
    for f in fields(obj):
        v = getattr(obj, f.name)
        if is_dataclass(v):
            check_fields(dtype[f.name], v)


def pack_params(arr: np.ndarray, i: int, p: RobotParams) -> None:
    """Write the typed parameters of one robot into struct ``arr[i]`` (values copied as they are)."""
    check_fields(arr.dtype, p, extra=("n_neighbours",))
    for f in fields(p):
        v = getattr(p, f.name)
        if f.name == "neighbour_weight":
            _set(arr, i, "n_neighbours", len(v))
            if v:
                arr["neighbour_weight"][i][: len(v)] = list(v)
        elif f.name == "neighbour_vertex":
            if v:
                arr["neighbour_vertex"][i][: len(v)] = [list(x) for x in v]
        elif is_dataclass(v):
            sub = arr[f.name]
            for g in fields(v):
                w = getattr(v, g.name)
                sub[g.name][i] = int(w) if isinstance(w, bool) else w
        elif isinstance(v, tuple):
            arr[f.name][i] = list(v)
        else:
            _set(arr, i, f.name, v)


def pack_inputs(arr: np.ndarray, i: int, inp: RobotInputs) -> None:
    """Write one robot's typed inputs into struct ``arr[i]``."""
    arr["pos"][i] = inp.pos
    arr["yaw"][i] = inp.yaw
    arr["vel"][i] = inp.vel
    arr["leader_pos"][i] = inp.leader_pos
    arr["leader_vel"][i] = inp.leader_vel
    if inp.neighbour_pos:
        arr["neighbour_pos"][i][: len(inp.neighbour_pos)] = inp.neighbour_pos


def real_dtype(b: Backend) -> type:
    """numpy type of one backend value."""
    return {"double": np.float64, "float": np.float32, "int32_t": np.int32}[b.c_type]


def uint_dtype(b: Backend) -> type:
    """numpy type of one backend value's raw bits."""
    return _BITS[np.dtype(real_dtype(b)).itemsize]


def pack_state(arr: np.ndarray, i: int, s: RobotState) -> None:
    """Write one robot's controller state into struct ``arr[i]``."""
    check_fields(arr.dtype, s)
    for f in fields(s):
        arr[f.name][i] = getattr(s, f.name)
