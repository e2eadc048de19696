"""Batch backends: the reference blocks evaluated over numpy arrays, one lane per robot.

``Batch(inner)`` computes exactly what the scalar backend ``inner`` (``F64``, ``F32``,
``Fixed``) computes, element by element, for many robots at once (one run or many).  A value
is a numpy array with one element per lane, or a scalar when every lane holds the same value
(a uniform parameter, a constant): numpy broadcasts it.  Only elementwise numpy operations
touch controller values, in the reference's order; never a reduction whose order could
differ from the C loop (``any``/``all`` on truth values and ``max`` on neighbour counts decide
which code runs, they compute no value).

Choices and loops (``busr.numeric.backends.Backend``):

- ``cond(p, then, other)``: a scalar ``p`` runs one side.  A per-lane ``p`` runs only ``then``
  when every active lane takes it (only ``other`` when none does), else both sides, each with
  its lanes as the *active* mask, merged leaf by leaf with ``np.where`` (pytrees: lists,
  tuples, the struct-model dataclasses).
- ``fori(n, body, carry)``: runs to the largest count, keeping ``where(j < n, new, carry)``.
- ``map_slots(n, fn)``: every slot up to the largest count (unused slots hold padding).

Fixed point counts saturations only in active lanes: ``saturations`` is the total (what the
scalar backend would count running the lanes one by one), ``lane_saturations`` the count per
lane, and ``first_saturation`` names the function of the first clipped op in the order a
scalar run of the lanes meets it (step ``tick`` first, then lane, then op), which is why the
caller sets ``tick`` to the step number.
"""

from __future__ import annotations

import contextlib
import dataclasses
import sys
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from busr.numeric.backends import F32, F64, INT32_MAX, INT32_MIN, Backend, Fixed, Value

_max = np.maximum.reduce  # the ufunc reductions themselves: ndarray.max/min add a Python layer
_min = np.minimum.reduce
_count = np.count_nonzero  # one C pass, faster on truth values than any/all


def _some(p: Any) -> bool:
    return _count(p) > 0 if getattr(p, "ndim", 0) else bool(p)


def _every(p: Any) -> bool:
    return _count(p) == p.size if getattr(p, "ndim", 0) else bool(p)


def _how_many(p: Any) -> tuple[bool, bool]:
    """(some, every) element of p true, counted once."""
    if not getattr(p, "ndim", 0):
        return bool(p), bool(p)
    n = _count(p)
    return n > 0, n == p.size


def _negated_where(sign: Any, v: Any) -> Any:
    """int64 ``v`` where ``sign`` is 0, ``-v`` where it is -1 (two's complement: (v ^ -1) + 1),
    without a select."""
    return np.subtract(np.bitwise_xor(v, sign), sign)


def merge(p: Any, a: Any, b: Any) -> Any:
    """``where(p, a, b)`` leaf by leaf over a pytree (lists, tuples, struct-model dataclasses)."""
    if a is b:
        return a
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        return type(a)(
            **{f.name: merge(p, getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a)}
        )
    if isinstance(a, list | tuple):
        return type(a)(merge(p, x, y) for x, y in zip(a, b, strict=True))
    return np.where(p, a, b)


class Batch(Backend):
    """The scalar backend ``inner`` (F64, F32 or Fixed), lane by lane over numpy arrays."""

    def __init__(self, inner: Backend, lanes: int = 1) -> None:
        if inner.recording is not None or isinstance(inner, Batch):
            raise TypeError(f"a batch backend wraps a scalar backend, not {inner!r}")
        self.inner = inner
        self.name = inner.name
        self.kind = inner.kind
        self.c_type = inner.c_type
        self.bits_width = inner.bits_width
        self.precision_bits = inner.precision_bits
        self.lanes = lanes
        self.active: np.ndarray | None = None  # None: every lane

    # --- lanes -------------------------------------------------------------------------
    @contextlib.contextmanager
    def masked(self, live: np.ndarray) -> Iterator[None]:
        """Ops inside run for the lanes of ``live`` (and of the enclosing mask) only."""
        outer = self.active
        self.active = live if outer is None else (outer & live)
        try:
            yield
        finally:
            self.active = outer

    def _all_active(self, p: np.ndarray) -> tuple[bool, bool]:
        """(some active lane has p, every active lane has p)."""
        act = self.active
        if act is None:
            return _how_many(p)
        n = _count(p & act)  # p's active lanes, a subset of the active ones
        return n > 0, n == _count(act)

    def cond(self, p: Any, then: Callable[[], Any], other: Callable[[], Any]) -> Any:
        if not isinstance(p, np.ndarray) or p.ndim == 0:
            return then() if p else other()
        p = p.astype(bool, copy=False)
        some, every = self._all_active(p)
        if every:
            return then()
        if not some:
            return other()
        with self.masked(p):
            r1 = then()
        with self.masked(~p):
            r2 = other()
        return merge(p, r1, r2)

    def fori(self, n: Any, body: Callable[[Any, Any], Any], init: Any) -> Any:
        if not isinstance(n, np.ndarray):
            return Backend.fori(int(n), body, init)
        carry = init
        for j in range(int(n.max(initial=0))):
            live = j < n
            if _every(live):
                carry = body(j, carry)
                continue
            with self.masked(live):
                new = body(j, carry)
            carry = merge(live, new, carry)
        return carry

    def map_slots(self, n: Any, fn: Callable[[Any], Any]) -> list[Any]:
        if not isinstance(n, np.ndarray):
            return [fn(j) for j in range(int(n))]
        out = []
        for j in range(int(n.max(initial=0))):
            with self.masked(j < n):
                out.append(fn(j))
        return out

    def select(self, p: Any, a: Any, b: Any) -> Any:
        if not isinstance(p, np.ndarray):
            return a if p else b
        some, every = _how_many(p)
        if every:  # uniform choices are common (np.where on a mixed mask mispredicts)
            return a
        if not some:
            return b
        return np.where(p, a, b)

    # truth values and small integers
    land = staticmethod(np.logical_and)
    lor = staticmethod(np.logical_or)
    lnot = staticmethod(np.logical_not)
    iand = staticmethod(np.bitwise_and)
    ior = staticmethod(np.bitwise_or)
    iadd = staticmethod(np.add)
    ieq = staticmethod(np.equal)

    @staticmethod
    def itest(a: Any, mask: int) -> Any:
        return np.bitwise_and(a, mask) != 0

    lt = staticmethod(np.less)
    le = staticmethod(np.less_equal)
    gt = staticmethod(np.greater)
    ge = staticmethod(np.greater_equal)
    eq = staticmethod(np.equal)

    @staticmethod
    def min(a: Value, b: Value) -> Value:
        # np.minimum is ``a if a < b else b`` (ties give b) except with NaN, which it propagates
        r = np.minimum(a, b)
        if r.dtype.kind == "f" and _some(np.isnan(r)):
            r = np.where(np.less(a, b), a, b)
        return r

    @staticmethod
    def max(a: Value, b: Value) -> Value:
        r = np.maximum(a, b)
        if r.dtype.kind == "f" and _some(np.isnan(r)):
            r = np.where(np.greater(a, b), a, b)
        return r

    def clamp(self, a: Value, lo: Value, hi: Value) -> Value:
        r = np.minimum(np.maximum(a, lo), hi)
        if r.dtype.kind == "f" and _some(np.isnan(r)):  # a NaN anywhere reaches r: the exact way
            r = self.min(self.max(a, lo), hi)
        return r

    def is_finite_within(self, a: Value, limit: Value) -> Any:
        return np.less_equal(self.abs(a), limit)

    def quiet(self) -> contextlib.AbstractContextManager[Any]:
        return np.errstate(all="ignore")

    # --- construction / conversion --------------------------------------------------------
    def const(self, x: float) -> Value:
        return self.inner.const(x)

    def from_int(self, k: int) -> Value:
        return self.inner.from_int(k)

    def __repr__(self) -> str:
        return f"<batch backend {self.name}>"


class BatchFloat(Batch):
    """F64 or F32 over float64 / float32 arrays: numpy's elementwise ops are IEEE ops."""

    def __init__(self, inner: Backend, lanes: int = 1) -> None:
        super().__init__(inner, lanes)
        self.dtype = np.float64 if isinstance(inner, F64) else np.float32
        self.uint = np.uint64 if self.dtype is np.float64 else np.uint32
        self._half = self.dtype(0.5)

    add = staticmethod(np.add)
    sub = staticmethod(np.subtract)
    mul = staticmethod(np.multiply)
    neg = staticmethod(np.negative)
    abs = staticmethod(np.abs)

    def div(self, a: Value, b: Value) -> Value:
        q = np.divide(a, b)
        if self.dtype is np.float64 and not _every(b):
            # F64 (Python floats): x/0 is +-inf as in IEEE, but 0/0 and NaN/0 give math.nan
            undefined = np.equal(b, 0.0) & ~np.greater(np.abs(a), 0.0)
            if _some(undefined):
                q = np.where(undefined, np.nan, q)
        return q

    def sqrt(self, a: Value) -> Value:
        r = np.sqrt(a)
        if self.dtype is np.float64 and _some(np.isnan(r)):
            # F64: a negative argument gives math.nan, a NaN comes back unchanged (bit for bit)
            r = np.where(np.less(a, 0.0), np.nan, r)
            r = np.where(np.isnan(a), a, r)
        return r

    def mul_int(self, a: Value, k: Any) -> Value:
        return np.multiply(a, np.asarray(k).astype(self.dtype))

    def round_to_int(self, a: Value) -> Any:
        # (|a| + 1/2) truncated, with a's sign: a + copysign(1/2, a) is exactly +-(|a| + 1/2)
        # (round to nearest is symmetric), and the int conversion truncates toward zero
        return np.add(a, np.copysign(self._half, a)).astype(np.int64)

    def from_input(self, x: Any) -> Value:
        with np.errstate(over="ignore"):
            return np.asarray(x, dtype=np.float64).astype(self.dtype, copy=False)

    def to_float(self, v: Value) -> Any:
        return np.asarray(v, dtype=np.float64)

    def bits(self, v: Value) -> Any:
        return np.asarray(v, dtype=self.dtype).view(self.uint)

    def from_bits(self, raw: Any) -> Value:
        return np.asarray(raw).astype(self.uint).view(self.dtype)


class BatchFixed(Batch):
    """Fixed point Q(31-F).F: int32 raw values held in int64 arrays, every op as ``Fixed``'s."""

    def __init__(self, inner: Fixed, lanes: int = 1) -> None:
        super().__init__(inner, lanes)
        self.frac_bits = inner.frac_bits
        self.one = inner.one
        self.half = inner.half
        self.max_real = inner.max_real
        self.lsb = inner.lsb
        self.saturations = 0
        self.tick = 0
        self.lane_saturations = np.zeros(lanes, dtype=np.int64)
        self._first_tick = np.full(lanes, -1, dtype=np.int64)
        self._first_site: dict[int, str] = {}

    # --- saturation, counted in the active lanes --------------------------------------------
    def _clipped(self, hit: Any, depth: int) -> None:
        hit = np.broadcast_to(np.asarray(hit, dtype=bool), (self.lanes,))
        if self.active is not None:
            hit = hit & self.active
        if not _some(hit):
            return
        self.lane_saturations += hit
        self.saturations += int(np.count_nonzero(hit))
        new = hit & (self._first_tick < 0)
        if _some(new):
            site = sys._getframe(depth).f_code.co_name
            for lane in np.flatnonzero(new):
                self._first_site[int(lane)] = site
            self._first_tick[new] = self.tick

    def _sat(self, x: Any) -> Any:
        top, bottom = (_max(x, axis=None), _min(x, axis=None)) if getattr(x, "ndim", 0) else (x, x)
        if top > INT32_MAX or bottom < INT32_MIN:
            hi = np.greater(x, INT32_MAX)
            lo = np.less(x, INT32_MIN)
            self._clipped(hi | lo, 3)
            x = np.where(hi, INT32_MAX, np.where(lo, INT32_MIN, x))
        return x

    @property
    def first_saturation(self) -> str | None:
        """The function whose op clipped first (scalar order: step, lane, op)."""
        hit = np.flatnonzero(self._first_tick >= 0)
        if not hit.size:
            return None
        lane = hit[np.lexsort((hit, self._first_tick[hit]))[0]]
        return self._first_site[int(lane)]

    def reset_saturations(self, lanes: int | None = None) -> None:
        self.lanes = self.lanes if lanes is None else lanes
        self.saturations = 0
        self.lane_saturations = np.zeros(self.lanes, dtype=np.int64)
        self._first_tick = np.full(self.lanes, -1, dtype=np.int64)
        self._first_site = {}

    def take_lanes(self, keep: np.ndarray) -> None:
        """Keep the lanes ``keep`` (indices), with their counters."""
        self.lanes = len(keep)
        self.lane_saturations = self.lane_saturations[keep]
        old = self._first_site
        self._first_site = {i: old[int(k)] for i, k in enumerate(keep) if int(k) in old}
        self._first_tick = self._first_tick[keep]

    # --- ops ------------------------------------------------------------------------------
    def add(self, a: Value, b: Value) -> Value:
        return self._sat(np.add(a, b))

    def sub(self, a: Value, b: Value) -> Value:
        return self._sat(np.subtract(a, b))

    def neg(self, a: Value) -> Value:
        return self._sat(np.negative(a))

    def abs(self, a: Value) -> Value:
        return self._sat(np.abs(a))

    def mul(self, a: Value, b: Value) -> Value:
        return self._sat(np.right_shift(np.multiply(a, b) + self.half, self.frac_bits))

    def mul_int(self, a: Value, k: Any) -> Value:
        return self._sat(np.multiply(a, k))

    def div(self, a: Value, b: Value) -> Value:
        a = np.asarray(a, dtype=np.int64)
        b = np.asarray(b, dtype=np.int64)
        zero = b == 0
        some_zero = _some(zero)
        n = a * self.one
        d = np.where(zero, 1, b) if some_zero else b
        q = np.floor_divide(np.abs(n), np.abs(d))  # C99 division truncates toward zero
        q = _negated_where(np.right_shift(np.bitwise_xor(n, d), 63), q)  # the signs differ (0 counts as +)
        if some_zero:
            self._clipped(zero & (a != 0), 2)
            q = np.where(zero, np.where(a > 0, INT32_MAX, np.where(a < 0, INT32_MIN, 0)), q)
        return self._sat(q)

    def sqrt(self, a: Value) -> Value:
        x = np.where(np.greater(a, 0), a, 0).astype(np.int64) * self.one
        r = np.sqrt(x.astype(np.float64)).astype(np.int64)  # within 1 of floor(sqrt(x)) for x < 2**62
        r = r - (r * r > x)
        return r + ((r + 1) * (r + 1) <= x)

    def round_to_int(self, a: Value) -> Any:
        m = np.right_shift(np.abs(a) + self.half, self.frac_bits)
        return _negated_where(np.right_shift(a, 63), m)  # a < 0

    def from_input(self, x: Any) -> Value:
        """As ``Fixed.from_input``: round to nearest, saturate, NaN -> INT32_MAX."""
        x = np.asarray(x, dtype=np.float64)
        with np.errstate(all="ignore"):
            scaled = x * self.one
            r = np.floor(scaled + 0.5)
            if r.size and _min(r, axis=None) >= INT32_MIN and _max(r, axis=None) <= INT32_MAX:
                return r.astype(np.int64)  # every value in range (a NaN fails both tests)
            inside = (scaled >= -(2.0**31)) & (scaled < 2.0**31)
            r = np.where(inside, np.clip(r, INT32_MIN, INT32_MAX), np.where(x > 0, INT32_MAX, INT32_MIN))
            r = np.where(np.isnan(x), INT32_MAX, r)
        return r.astype(np.int64)

    def to_float(self, v: Value) -> Any:
        return np.asarray(v, dtype=np.int64) / self.one

    def bits(self, v: Value) -> Any:
        return (np.asarray(v, dtype=np.int64) & 0xFFFFFFFF).astype(np.uint64)

    def from_bits(self, raw: Any) -> Value:
        r = np.asarray(raw).astype(np.int64) & 0xFFFFFFFF
        return np.where(r & 0x80000000, r - (1 << 32), r)


def make_batch(b: Backend, lanes: int = 1) -> Batch:
    """The batch backend of scalar backend ``b``."""
    if isinstance(b, Fixed):
        return BatchFixed(b, lanes)
    if isinstance(b, F64 | F32):
        return BatchFloat(b, lanes)
    raise TypeError(f"no batch backend for {b!r}")
