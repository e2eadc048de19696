"""Struct-model values over lanes: stacking per-robot values into one batch value and back.

A batch value of a struct-model dataclass (``RobotParams``, ``RobotState``, ...) is the same
dataclass whose leaves are numpy arrays with one element per lane, or scalars where every lane
holds the same bits.  Neighbour-slot sequences (``neighbour_weight``, ``neighbour_pos``, ...)
of different lengths are padded with zeros to the longest; the counts (``n_neighbours``)
keep the lanes from using the padding.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np

from busr.numeric.batch import Batch
from busr.numeric.structs import REAL, describe, is_cstruct

INT_MASK = 0xFFFFFFFF


def _real_dtype(b: Batch) -> Any:
    return {"double": np.float64, "float": np.float32, "int32_t": np.int64}[b.c_type]


def _leaf(b: Batch, values: Sequence[Any], real: bool) -> Any:
    first = values[0]
    if isinstance(first, bool | np.bool_):
        arr = np.array(values, dtype=bool)
        return bool(first) if arr.all() or not arr.any() else arr
    if real:
        arr = np.array(values, dtype=_real_dtype(b))
        bits = b.bits(arr)
        return first if np.all(bits == bits[0]) else arr
    arr = np.array([int(v) for v in values], dtype=np.int64)
    return int(first) if np.all(arr == arr[0]) else arr


def _zeros_like(x: Any) -> Any:
    if isinstance(x, list | tuple):
        return type(x)(_zeros_like(v) for v in x)
    return type(x)(0)


def _stack(b: Batch, items: Sequence[Any], real: bool) -> Any:
    first = items[0]
    if is_cstruct(first):
        s = describe(type(first))
        kw = {}
        for f in s.fields:
            kw[f.name] = _stack(
                b, [getattr(x, f.name) for x in items], f.ctype == REAL or f.nested is not None
            )
        return type(first)(**kw)
    if isinstance(first, list | tuple):
        longest = max(len(x) for x in items)
        if longest == 0:
            return type(first)()
        pad = None
        if any(len(x) != longest for x in items):
            pad = _zeros_like(next(x for x in items if len(x))[0])
        cols = [[x[k] if k < len(x) else pad for x in items] for k in range(longest)]
        return type(first)(_stack(b, col, real) for col in cols)
    return _leaf(b, items, real)


def stack(b: Batch, items: Sequence[Any]) -> Any:
    """One batch value from per-lane struct-model values (or lists of them)."""
    if not items:
        raise ValueError("stack of no lanes")
    return _stack(b, items, True)


def take(tree: Any, keep: np.ndarray) -> Any:
    """The lanes ``keep`` (indices) of a batch value; scalars stay."""
    if dataclasses.is_dataclass(tree) and not isinstance(tree, type):
        return type(tree)(**{f.name: take(getattr(tree, f.name), keep) for f in dataclasses.fields(tree)})
    if isinstance(tree, list | tuple):
        return type(tree)(take(x, keep) for x in tree)
    if isinstance(tree, np.ndarray) and tree.ndim:
        return tree[keep]
    return tree


def lane(tree: Any, i: int, b: Batch) -> Any:
    """Lane ``i`` of a batch value as scalar values of ``b.inner`` (what a scalar run holds)."""
    if dataclasses.is_dataclass(tree) and not isinstance(tree, type):
        return type(tree)(**{f.name: lane(getattr(tree, f.name), i, b) for f in dataclasses.fields(tree)})
    if isinstance(tree, list | tuple):
        return type(tree)(lane(x, i, b) for x in tree)
    v = tree[i] if isinstance(tree, np.ndarray) and tree.ndim else tree
    if isinstance(v, bool | np.bool_):
        return bool(v)
    if isinstance(v, np.integer | int):
        return int(v)
    return b.inner.from_bits(int(b.bits(v)))


def columns(b: Batch, obj: Any, lanes: int) -> np.ndarray:
    """(lanes, scalars) uint64 raw bits of a batch struct, scalars in ``named_fields`` order
    (reals as the backend's bit patterns, integers as 32-bit two's complement)."""
    cols: list[np.ndarray] = []
    s = describe(type(obj))
    for f in s.fields:
        v = getattr(obj, f.name)
        leaves = v if isinstance(v, list | tuple) else [v]
        for x in leaves:
            if f.ctype == REAL:
                bits = np.asarray(b.bits(x), dtype=np.uint64)
            else:
                bits = (np.asarray(x, dtype=np.int64) & INT_MASK).astype(np.uint64)
            cols.append(np.broadcast_to(bits, (lanes,)))
    return np.stack(cols, axis=1)


def reals(b: Batch, v: Any, lanes: int) -> np.ndarray:
    """(lanes,) float64: the exact values of a batch real."""
    return np.broadcast_to(np.asarray(b.to_float(v), dtype=np.float64), (lanes,))
