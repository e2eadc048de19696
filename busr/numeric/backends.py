"""Numeric backends: the only place where arithmetic semantics live.

Every controller block computes through one of these backends, op by op, in the order the
generated C does.  The C side gets the same ops from a generated header (``codegen``), so a
block written once against this interface is bit-exact in Python and in C.

Backends
--------
``F64``   IEEE binary64 (Python floats), IEEE results for x/0 and sqrt(<0).
``F32``   IEEE binary32 (numpy float32 scalars): every op rounds to float32.
``Fixed`` Q(31-F).F: int32 raw values with ``frac_bits`` fractional bits; add/sub/mul
          saturate, mul rounds to nearest (ties up), div truncates toward zero, sqrt floors.

``make_backend("f64" | "f32" | "fixed" | "qF")`` builds one by name.
"""

from __future__ import annotations

import contextlib
import math
import operator
import struct
import sys
from collections.abc import Iterator
from typing import Any

import numpy as np

DEFAULT_FIXED_FRAC_BITS = 19
"""Default ``fixed`` format: Q12.19 (range +-4096, LSB 1.9e-6), from the range analysis of
docs/numerics.md (worst shipped case: 1316 in the LESO, ideal actuators, 2x margin)."""

INT32_MIN = -(1 << 31)
INT32_MAX = (1 << 31) - 1

Value = Any  # float (F64), np.float32 (F32) or int (Fixed raw)

_D = struct.Struct("<d")
_Q = struct.Struct("<Q")


class Backend:
    """The numeric interface every controller block is written against.

    Values are opaque to the blocks: they are created only by ``const``/``from_input``/
    ``from_int`` and combined only through the ops below.  Comparisons return ``bool``.
    """

    name: str
    kind: str  # "float" or "fixed"
    c_type: str  # the C type of a value
    bits_width: int  # width of a value's raw bit pattern
    precision_bits: int  # significant bits: sets polynomial lengths of the trig kernels

    # --- construction / conversion -------------------------------------------------
    def const(self, x: float) -> Value:
        """A constant: the real number ``x`` rounded once to this type (nearest)."""
        raise NotImplementedError

    def from_input(self, x: float) -> Value:
        """The one shared conversion of a float64 plant/sensor value to this type."""
        raise NotImplementedError

    def from_int(self, k: int) -> Value:
        """A small integer as a value (exact)."""
        raise NotImplementedError

    def to_float(self, v: Value) -> float:
        """The exact real value of ``v`` as a Python float."""
        raise NotImplementedError

    def bits(self, v: Value) -> int:
        """The raw bit pattern of ``v`` as an unsigned integer (what SIL compares)."""
        raise NotImplementedError

    def from_bits(self, raw: int) -> Value:
        """Inverse of ``bits``."""
        raise NotImplementedError

    # --- ops (all return values of this type) --------------------------------------
    def add(self, a: Value, b: Value) -> Value: ...
    def sub(self, a: Value, b: Value) -> Value: ...
    def mul(self, a: Value, b: Value) -> Value: ...
    def div(self, a: Value, b: Value) -> Value: ...
    def neg(self, a: Value) -> Value: ...
    def abs(self, a: Value) -> Value: ...
    def sqrt(self, a: Value) -> Value: ...
    def mul_int(self, a: Value, k: int) -> Value: ...
    def round_to_int(self, a: Value) -> int:
        """Round half away from zero to a C ``int32_t`` (caller keeps |a| < 2**30)."""
        ...

    def min(self, a: Value, b: Value) -> Value:
        """``a if a < b else b`` (so ties and NaN give ``b``, as in the C)."""
        return a if self.lt(a, b) else b

    def max(self, a: Value, b: Value) -> Value:
        """``a if a > b else b``."""
        return a if self.gt(a, b) else b

    def clamp(self, a: Value, lo: Value, hi: Value) -> Value:
        """``min(max(a, lo), hi)``."""
        return self.min(self.max(a, lo), hi)

    # comparisons: IEEE semantics for floats (any comparison with NaN is False)
    lt = staticmethod(operator.lt)
    le = staticmethod(operator.le)
    gt = staticmethod(operator.gt)
    ge = staticmethod(operator.ge)
    eq = staticmethod(operator.eq)

    def is_finite_within(self, a: Value, limit: Value) -> bool:
        """``|a| <= limit``: False for NaN and infinities, so one check guards both."""
        return self.le(self.abs(a), limit)

    # --- truth values and small integers (C int / int32_t) ---------------------------
    @staticmethod
    def land(p: Any, q: Any) -> bool:
        """``p && q`` on truth values (both are always evaluated: they are pure)."""
        return bool(p) and bool(q)

    @staticmethod
    def lor(p: Any, q: Any) -> bool:
        return bool(p) or bool(q)

    @staticmethod
    def lnot(p: Any) -> bool:
        return not p

    @staticmethod
    def iand(a: int, k: int) -> int:
        """``a & k`` on C int32 (two's complement, as Python's ``&``)."""
        return a & k

    @staticmethod
    def ior(a: int, k: int) -> int:
        return a | k

    @staticmethod
    def iadd(a: int, k: int) -> int:
        """``a + k`` on C int32 (callers keep it far from overflow)."""
        return a + k

    @staticmethod
    def ieq(a: int, k: int) -> bool:
        return a == k

    @staticmethod
    def itest(a: int, mask: int) -> bool:
        """``(a & mask) != 0``."""
        return (a & mask) != 0

    # --- choices and loops: written once, evaluated by every backend -------------------
    @staticmethod
    def select(p: Any, a: Any, b: Any) -> Any:
        """``p ? a : b`` (both sides are computed: keep them cheap and non-saturating)."""
        return a if p else b

    @staticmethod
    def cond(p: Any, then: Any, other: Any) -> Any:
        """Structured conditional ``if (p) {then} else {other}``: ``then`` and ``other`` are
        functions of no argument returning values of the same shape."""
        return then() if p else other()

    @staticmethod
    def fori(n: int, body: Any, init: Any) -> Any:
        """``for (j = 0; j < n; ++j) carry = body(j, carry)``; returns the carry."""
        for j in range(n):
            init = body(j, init)
        return init

    @staticmethod
    def map_slots(n: int, fn: Any) -> list[Any]:
        """``out[j] = fn(j)`` for the n used neighbour slots (a loop over slots in C)."""
        return [fn(j) for j in range(n)]

    recording: Any = None
    """The ``busr.numeric.record.Recorder`` when this backend records (None on the scalar backends)."""

    def quiet(self) -> contextlib.AbstractContextManager[None]:
        """Context in which IEEE exceptional results (inf, nan) are produced silently."""
        return contextlib.nullcontext()

    def __repr__(self) -> str:
        return f"<backend {self.name}>"


class F64(Backend):
    """IEEE binary64 on Python floats."""

    name = "f64"
    kind = "float"
    c_type = "double"
    bits_width = 64
    precision_bits = 53

    add = staticmethod(operator.add)
    sub = staticmethod(operator.sub)
    mul = staticmethod(operator.mul)
    neg = staticmethod(operator.neg)
    abs = staticmethod(math.fabs)

    def const(self, x: float) -> float:
        return float(x)

    def from_input(self, x: float) -> float:
        return float(x)

    def from_int(self, k: int) -> float:
        return float(k)

    def to_float(self, v: float) -> float:
        return float(v)

    def bits(self, v: float) -> int:
        return _Q.unpack(_D.pack(v))[0]

    def from_bits(self, raw: int) -> float:
        return _D.unpack(_Q.pack(raw))[0]

    @staticmethod
    def div(a: float, b: float) -> float:
        try:
            return a / b
        except ZeroDivisionError:
            if a != a or a == 0.0:
                return math.nan
            return math.copysign(math.inf, a) * math.copysign(1.0, b)

    @staticmethod
    def sqrt(a: float) -> float:
        return math.sqrt(a) if a >= 0.0 else (a if a != a else math.nan)

    @staticmethod
    def mul_int(a: float, k: int) -> float:
        return a * float(k)

    @staticmethod
    def round_to_int(a: float) -> int:
        return int(math.fabs(a) + 0.5) * (-1 if a < 0.0 else 1)


class F32(Backend):
    """IEEE binary32 on numpy float32 scalars: each op is one correctly rounded float32 op."""

    name = "f32"
    kind = "float"
    c_type = "float"
    bits_width = 32
    precision_bits = 24

    add = staticmethod(operator.add)
    sub = staticmethod(operator.sub)
    mul = staticmethod(operator.mul)
    div = staticmethod(operator.truediv)
    neg = staticmethod(operator.neg)
    abs = staticmethod(np.abs)
    sqrt = staticmethod(np.sqrt)

    _half = np.float32(0.5)

    def const(self, x: float) -> np.float32:
        with np.errstate(over="ignore"):
            return np.float32(x)

    def from_input(self, x: float) -> np.float32:
        return self.const(x)

    def from_int(self, k: int) -> np.float32:
        return np.float32(k)

    def to_float(self, v: np.float32) -> float:
        return float(v)

    def bits(self, v: np.float32) -> int:
        return int(np.float32(v).view(np.uint32))

    def from_bits(self, raw: int) -> np.float32:
        return np.uint32(raw).view(np.float32)

    @staticmethod
    def mul_int(a: np.float32, k: int) -> np.float32:
        return a * np.float32(k)

    def round_to_int(self, a: np.float32) -> int:
        return int(np.abs(a) + self._half) * (-1 if a < 0 else 1)

    def quiet(self) -> contextlib.AbstractContextManager[Any]:
        return np.errstate(all="ignore")


def _sat32(x: int) -> int:
    return INT32_MAX if x > INT32_MAX else (INT32_MIN if x < INT32_MIN else x)


class Fixed(Backend):
    """Signed Q(31-F).F fixed point on int32 raw values (Python ints in range).

    Semantics (mirrored exactly by the generated C, which does them in int64):
    add/sub/neg/abs/mul_int saturate to int32; mul = round-to-nearest (ties toward +inf) of
    the int64 product shifted right by F, saturated; div = (a * 2**F) / b truncated toward
    zero and saturated, x/0 = +-max (0/0 = 0); sqrt = floor(sqrt(a * 2**F)), negative -> 0.
    ``saturations`` counts how often a result was clipped and ``first_saturation`` names the
    function whose op clipped first (diagnostics, Python only).
    """

    kind = "fixed"
    c_type = "int32_t"
    bits_width = 32

    def __init__(self, frac_bits: int = DEFAULT_FIXED_FRAC_BITS) -> None:
        if not 4 <= frac_bits <= 28:
            raise ValueError(f"fixed-point fractional bits must be 4..28, got {frac_bits}")
        self.frac_bits = frac_bits
        self.name = f"q{frac_bits}"
        self.precision_bits = frac_bits
        self.one = 1 << frac_bits
        self.half = 1 << (frac_bits - 1)
        self.max_real = INT32_MAX / self.one
        self.lsb = 1.0 / self.one
        self.saturations = 0
        self.first_saturation: str | None = None

    def _clipped(self) -> None:
        self.saturations += 1
        if self.first_saturation is None:
            self.first_saturation = sys._getframe(3).f_code.co_name

    def _sat(self, x: int) -> int:
        if x > INT32_MAX:
            self._clipped()
            return INT32_MAX
        if x < INT32_MIN:
            self._clipped()
            return INT32_MIN
        return x

    def const(self, x: float) -> int:
        if x != x:
            raise ValueError("NaN constant in fixed point")
        scaled = x * self.one
        if not -(2.0**31) <= scaled < 2.0**31:  # also catches inf, before floor() would overflow
            return INT32_MAX if x > 0 else INT32_MIN
        return _sat32(math.floor(scaled + 0.5))

    def from_input(self, x: float) -> int:
        """Round to nearest and saturate; NaN maps to INT32_MAX so range checks flag it."""
        if x != x:
            return INT32_MAX
        return self.const(x)

    def from_int(self, k: int) -> int:
        return self._sat(k * self.one)

    def to_float(self, v: int) -> float:
        return v / self.one

    def bits(self, v: int) -> int:
        return v & 0xFFFFFFFF

    def from_bits(self, raw: int) -> int:
        raw &= 0xFFFFFFFF
        return raw - (1 << 32) if raw & 0x80000000 else raw

    def add(self, a: int, b: int) -> int:
        return self._sat(a + b)

    def sub(self, a: int, b: int) -> int:
        return self._sat(a - b)

    def neg(self, a: int) -> int:
        return self._sat(-a)

    def abs(self, a: int) -> int:
        return self._sat(-a) if a < 0 else a

    def mul(self, a: int, b: int) -> int:
        return self._sat((a * b + self.half) >> self.frac_bits)

    def mul_int(self, a: int, k: int) -> int:
        return self._sat(a * k)

    def div(self, a: int, b: int) -> int:
        if b == 0:
            if a == 0:
                return 0
            self.saturations += 1
            if self.first_saturation is None:
                self.first_saturation = sys._getframe(1).f_code.co_name
            return INT32_MAX if a > 0 else INT32_MIN
        n = a * self.one
        q = abs(n) // abs(b)  # C99 division truncates toward zero
        return self._sat(q if (n >= 0) == (b > 0) else -q)

    def sqrt(self, a: int) -> int:
        return math.isqrt(a * self.one) if a > 0 else 0

    def round_to_int(self, a: int) -> int:
        m = (abs(a) + self.half) >> self.frac_bits
        return -m if a < 0 else m


def make_backend(name: str) -> Backend:
    """A backend by name: ``f64``, ``f32``, ``fixed`` (the default Q format) or ``qF``."""
    key = name.strip().lower()
    if key == "f64":
        return F64()
    if key == "f32":
        return F32()
    if key == "fixed":
        return Fixed(DEFAULT_FIXED_FRAC_BITS)
    if key.startswith("q") and key[1:].isdigit():
        return Fixed(int(key[1:]))
    raise ValueError(f"unknown numeric backend {name!r}: use f64, f32, fixed or qF (e.g. q16)")


@contextlib.contextmanager
def quiet(b: Backend) -> Iterator[None]:
    """``with quiet(b):`` around a batch of steps (float32 overflow gives inf silently)."""
    with b.quiet():
        yield
