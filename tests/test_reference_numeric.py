"""Numeric backends (busr.numeric.backends): the arithmetic semantics every block and the generated C share.

Bit-level claims are checked on raw bits (Backend.bits), never with isclose.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from busr.numeric.backends import (
    DEFAULT_FIXED_FRAC_BITS,
    F32,
    F64,
    INT32_MAX,
    INT32_MIN,
    Fixed,
    make_backend,
)

F = DEFAULT_FIXED_FRAC_BITS  # q19: raw = real * 2**19
ONE = 1 << F
int32s = st.integers(min_value=INT32_MIN, max_value=INT32_MAX)
f32_values = st.floats(width=32, allow_nan=False, allow_infinity=False)


def sat(x: int) -> int:
    """int32 saturation, by hand."""
    return max(INT32_MIN, min(INT32_MAX, x))


def trunc_div(n: int, d: int) -> int:
    """C99 integer division (truncation toward zero), by hand with exact rationals."""
    q = Fraction(n, d)
    return math.floor(q) if q >= 0 else math.ceil(q)


# ----------------------------------------------------------------------------------------
# make_backend


@pytest.mark.parametrize(
    ("name", "cls", "backend_name"),
    [
        ("f64", F64, "f64"),
        ("F64", F64, "f64"),
        (" f32 ", F32, "f32"),
        ("fixed", Fixed, f"q{DEFAULT_FIXED_FRAC_BITS}"),
        ("q16", Fixed, "q16"),
        ("Q24", Fixed, "q24"),
    ],
)
def test_make_backend_names(name, cls, backend_name):
    b = make_backend(name)
    assert type(b) is cls
    assert b.name == backend_name


def test_make_backend_fixed_formats():
    assert make_backend("fixed").frac_bits == 19
    b = make_backend("q16")
    assert b.frac_bits == 16
    assert b.lsb == 2.0**-16
    assert b.max_real == (2**31 - 1) / 2**16


@pytest.mark.parametrize("name", ["double", "float", "", "q", "qx", "f16", "fixed32"])
def test_make_backend_bad_name(name):
    with pytest.raises(ValueError, match="unknown numeric backend"):
        make_backend(name)


@pytest.mark.parametrize("name", ["q3", "q29", "q0"])
def test_make_backend_fixed_out_of_range(name):
    with pytest.raises(ValueError, match="fractional bits must be 4..28"):
        make_backend(name)


# ----------------------------------------------------------------------------------------
# bits / from_bits round trips


@settings(deadline=None, max_examples=300)
@given(st.integers(min_value=0, max_value=2**64 - 1))
def test_f64_bits_round_trip_from_raw(raw):
    b = F64()
    assert b.bits(b.from_bits(raw)) == raw  # NaN payloads included


@settings(deadline=None, max_examples=300)
@given(st.floats(allow_nan=False))
def test_f64_bits_round_trip_from_value(x):
    b = F64()
    raw = b.bits(x)
    assert 0 <= raw < 2**64
    y = b.from_bits(raw)
    assert b.bits(y) == raw and y == x


@settings(deadline=None, max_examples=300)
@given(st.integers(min_value=0, max_value=2**32 - 1))
def test_f32_bits_round_trip_from_raw(raw):
    b = F32()
    v = b.from_bits(raw)
    assert isinstance(v, np.float32)
    assert b.bits(v) == raw


@settings(deadline=None, max_examples=300)
@given(st.integers(min_value=0, max_value=2**32 - 1))
def test_fixed_bits_round_trip_from_raw(raw):
    b = Fixed()
    v = b.from_bits(raw)
    assert INT32_MIN <= v <= INT32_MAX
    assert b.bits(v) == raw


@settings(deadline=None, max_examples=300)
@given(int32s)
def test_fixed_bits_round_trip_from_value(v):
    b = Fixed()
    assert b.from_bits(b.bits(v)) == v
    assert b.bits(v) == v % 2**32  # two's complement


def test_known_bit_patterns():
    assert F64().bits(1.0) == 0x3FF0000000000000
    assert F64().bits(-0.0) == 0x8000000000000000
    assert F32().bits(F32().const(1.0)) == 0x3F800000
    assert F32().bits(F32().const(-2.5)) == 0xC0200000
    assert Fixed().bits(Fixed().const(-1.0)) == (2**32 - ONE)
    assert Fixed().bits(Fixed().const(1.0)) == ONE


# ----------------------------------------------------------------------------------------
# F64: IEEE binary64 incl. the exceptional results


def test_f64_division_by_zero_is_ieee():
    b = F64()
    assert b.div(1.0, 0.0) == math.inf
    assert b.div(-1.0, 0.0) == -math.inf
    assert b.div(1.0, -0.0) == -math.inf
    assert b.div(-2.0, -0.0) == math.inf
    assert math.isnan(b.div(0.0, 0.0))
    assert math.isnan(b.div(math.nan, 0.0))


def test_f64_sqrt():
    b = F64()
    assert b.sqrt(2.0) == math.sqrt(2.0)
    assert math.isnan(b.sqrt(-1.0))
    assert b.bits(b.sqrt(-0.0)) == b.bits(-0.0)  # IEEE: sqrt(-0) = -0
    assert b.sqrt(math.inf) == math.inf


@pytest.mark.parametrize(
    ("x", "expected"),
    [(0.0, 0), (0.4, 0), (0.5, 1), (1.5, 2), (2.5, 3), (-0.5, -1), (-2.5, -3), (-2.4999, -2), (7.6, 8)],
)
def test_float_round_to_int_half_away_from_zero(x, expected):
    assert F64().round_to_int(x) == expected
    b = F32()
    assert b.round_to_int(b.const(x)) == expected


def test_min_max_tie_and_nan_semantics():
    # documented: min = a if a < b else b, so ties and NaN give b (as the C does)
    b = F64()
    assert b.bits(b.min(0.0, -0.0)) == b.bits(-0.0)
    assert b.bits(b.max(-0.0, 0.0)) == b.bits(0.0)
    assert math.isnan(b.min(1.0, math.nan))
    assert b.min(math.nan, 1.0) == 1.0
    assert b.clamp(math.nan, -1.0, 2.0) == -1.0  # max(NaN, lo) -> lo
    assert b.clamp(5.0, -1.0, 2.0) == 2.0
    assert b.clamp(-5.0, -1.0, 2.0) == -1.0
    assert not b.is_finite_within(math.nan, 10.0)
    assert not b.is_finite_within(math.inf, 10.0)
    assert not b.is_finite_within(-10.5, 10.0)
    assert b.is_finite_within(-10.0, 10.0)


# ----------------------------------------------------------------------------------------
# F32: one correctly rounded binary32 op at a time


def _np32_bits(x: np.float32) -> int:
    return int(np.asarray(x, dtype=np.float32).view(np.uint32))


@settings(deadline=None, max_examples=300)
@given(f32_values, f32_values)
def test_f32_each_op_is_one_float32_op(a, c):
    b = F32()
    x, y = np.float32(a), np.float32(c)
    with np.errstate(all="ignore"), b.quiet():
        for op, ref in (
            (b.add, x + y),
            (b.sub, x - y),
            (b.mul, x * y),
            (b.div, x / y),
        ):
            out = op(b.const(a), b.const(c))
            assert isinstance(out, np.float32)
            assert b.bits(out) == _np32_bits(ref)
        assert b.bits(b.neg(b.const(a))) == _np32_bits(-x)
        assert b.bits(b.abs(b.const(a))) == _np32_bits(np.abs(x))
        assert b.bits(b.sqrt(b.abs(b.const(a)))) == _np32_bits(np.sqrt(np.abs(x)))


@settings(deadline=None, max_examples=300)
@given(f32_values, f32_values, f32_values, f32_values)
def test_f32_chain_rounds_after_every_op(a, c, d, e):
    """(a * c + d) / e - a, op by op: equal to numpy float32 evaluated one op at a time."""
    b = F32()
    with np.errstate(all="ignore"), b.quiet():
        got = b.sub(b.div(b.add(b.mul(b.const(a), b.const(c)), b.const(d)), b.const(e)), b.const(a))
        t = np.float32(a) * np.float32(c)
        t = t + np.float32(d)
        t = t / np.float32(e)
        t = t - np.float32(a)
    assert b.bits(got) == _np32_bits(t)


def test_f32_is_not_rounded_once_at_the_end():
    # (1 + 2**-24) + 2**-24: float32 rounds 1 + 2**-24 to 1 (tie to even), then again to 1;
    # the float64 sum 1 + 2**-23 rounded once would be 1 + 2**-23.
    b = F32()
    tiny = b.const(2.0**-24)
    got = b.add(b.add(b.const(1.0), tiny), tiny)
    assert b.bits(got) == 0x3F800000
    assert b.bits(b.const(1.0 + 2.0**-24 + 2.0**-24)) == 0x3F800001


def test_f32_const_rounds_to_nearest():
    b = F32()
    assert b.bits(b.const(0.1)) == 0x3DCCCCCD  # 0.1f
    assert b.bits(b.const(1e39)) == 0x7F800000  # overflow -> inf, silently
    assert b.bits(b.from_input(-1e39)) == 0xFF800000


def test_f32_exceptional_results():
    b = F32()
    with b.quiet():
        assert b.div(b.const(1.0), b.const(0.0)) == np.inf
        assert b.div(b.const(-1.0), b.const(0.0)) == -np.inf
        assert np.isnan(b.div(b.const(0.0), b.const(0.0)))
        assert np.isnan(b.sqrt(b.const(-1.0)))


# ----------------------------------------------------------------------------------------
# Fixed point Q12.19, semantics exactly as documented in numeric.py


def test_fixed_format_constants():
    b = Fixed()
    assert b.frac_bits == 19 and b.name == "q19"
    assert b.one == ONE
    assert b.lsb == 2.0**-19
    assert b.max_real == INT32_MAX / 2**19
    with pytest.raises(ValueError):
        Fixed(3)
    with pytest.raises(ValueError):
        Fixed(29)
    assert Fixed(4).one == 16 and Fixed(28).one == 2**28


def test_fixed_const_rounds_to_nearest_ties_up():
    b = Fixed()
    assert b.const(1.0) == ONE
    assert b.const(-1.25) == -(ONE + ONE // 4)
    assert b.const(0.5 * 2.0**-19) == 1  # a tie rounds toward +inf
    assert b.const(-0.5 * 2.0**-19) == 0
    assert b.const(-1.5 * 2.0**-19) == -1
    assert b.const(0.3 * 2.0**-19) == 0
    assert b.const(0.7 * 2.0**-19) == 1
    assert b.const(math.inf) == INT32_MAX
    assert b.const(-math.inf) == INT32_MIN
    assert b.const(4096.0) == INT32_MAX  # just out of range: saturates
    assert b.const(-4096.0) == INT32_MIN  # exactly -2**31
    with pytest.raises(ValueError):
        b.const(math.nan)


def test_fixed_from_input_nan_maps_to_max():
    b = Fixed()
    assert b.from_input(math.nan) == INT32_MAX
    assert b.from_input(math.inf) == INT32_MAX
    assert b.from_input(-math.inf) == INT32_MIN
    assert b.from_input(1e6) == INT32_MAX
    assert b.from_input(-1e6) == INT32_MIN


@pytest.mark.parametrize("x", [1e303, -1.7976931348623157e308])
def test_fixed_from_input_saturates_huge_finite_values(x):
    """Documented: "Round to nearest and saturate".  A finite float whose product with 2**F
    overflows float64 must saturate like any other out-of-range value (the sensors feed plant
    values through from_input; a diverging plant must give a fault, not an exception)."""
    b = Fixed()
    assert b.from_input(x) == (INT32_MAX if x > 0 else INT32_MIN)


def test_fixed_add_sub_saturate_at_both_ends():
    b = Fixed()
    assert b.add(INT32_MAX, 1) == INT32_MAX
    assert b.add(INT32_MIN, -1) == INT32_MIN
    assert b.sub(INT32_MIN, 1) == INT32_MIN
    assert b.sub(INT32_MAX, -1) == INT32_MAX
    assert b.neg(INT32_MIN) == INT32_MAX
    assert b.abs(INT32_MIN) == INT32_MAX
    assert b.abs(-5) == 5
    assert b.mul_int(b.const(1000.0), 5) == INT32_MAX
    assert b.mul_int(b.const(-1000.0), 5) == INT32_MIN
    assert b.mul_int(b.const(-1.5), 3) == b.const(-4.5)
    assert b.from_int(4096) == INT32_MAX
    assert b.from_int(-4096) == INT32_MIN
    assert b.from_int(-7) == -7 * ONE


def test_fixed_saturation_counter_names_the_caller():
    b = Fixed()
    assert b.saturations == 0 and b.first_saturation is None

    def some_block():
        return b.add(INT32_MAX, INT32_MAX)

    assert some_block() == INT32_MAX
    assert b.saturations == 1
    assert b.first_saturation == "some_block"
    b.sub(INT32_MIN, 5)
    b.div(3, 0)
    assert b.saturations == 3
    assert b.first_saturation == "some_block"


def test_fixed_mul_rounds_to_nearest_ties_toward_plus_inf():
    b = Fixed()
    half = ONE // 2  # 0.5
    quarter = ONE // 4
    # raw * 0.5: the exact product in LSBs is raw / 2; by hand floor(x + 1/2)
    assert b.mul(1, half) == 1  # 0.5 LSB -> 1
    assert b.mul(-1, half) == 0  # -0.5 LSB -> 0 (toward +inf)
    assert b.mul(3, half) == 2  # 1.5 -> 2
    assert b.mul(-3, half) == -1  # -1.5 -> -1
    assert b.mul(1, quarter) == 0  # 0.25 -> 0
    assert b.mul(-3, quarter) == -1  # -0.75 -> -1
    assert b.mul(b.const(1.5), b.const(-2.0)) == b.const(-3.0)
    assert b.mul(b.const(3000.0), b.const(2.0)) == INT32_MAX
    assert b.mul(b.const(-3000.0), b.const(2.0)) == INT32_MIN
    assert b.mul(b.const(-3000.0), b.const(-2.0)) == INT32_MAX


@settings(deadline=None, max_examples=500)
@given(int32s, int32s)
def test_fixed_mul_matches_definition(x, y):
    b = Fixed()
    exact = Fraction(x * y, ONE)
    assert b.mul(x, y) == sat(math.floor(exact + Fraction(1, 2)))


def test_fixed_div_truncates_toward_zero():
    b = Fixed()
    three = b.const(3.0)
    # 1/3 in LSBs = 2**19 / 3 = 174762.67: truncation gives 174762 for both signs
    assert b.div(b.const(1.0), three) == 174762
    assert b.div(b.const(-1.0), three) == -174762  # floor would give -174763
    assert b.div(b.const(1.0), b.const(-3.0)) == -174762
    assert b.div(b.const(-1.0), b.const(-3.0)) == 174762
    assert b.div(-1, three) == 0  # -1/3 LSB -> 0, not -1
    assert b.div(b.const(3.0), b.const(-1.5)) == b.const(-2.0)


def test_fixed_div_by_zero_and_saturation():
    b = Fixed()
    assert b.div(5, 0) == INT32_MAX
    assert b.div(-5, 0) == INT32_MIN
    assert b.div(0, 0) == 0
    assert b.div(b.const(4000.0), b.const(0.25)) == INT32_MAX
    assert b.div(b.const(-4000.0), b.const(0.25)) == INT32_MIN
    assert b.div(b.const(4000.0), b.const(-0.25)) == INT32_MIN


@settings(deadline=None, max_examples=500)
@given(int32s, int32s)
def test_fixed_div_matches_definition(x, y):
    b = Fixed()
    by_zero = 0 if x == 0 else (INT32_MAX if x > 0 else INT32_MIN)  # x/0 = +-max, 0/0 = 0
    expected = by_zero if y == 0 else sat(trunc_div(x * ONE, y))
    assert b.div(x, y) == expected


def test_fixed_sqrt_floors():
    b = Fixed()
    # sqrt(2) * 2**19 = 741455.2...: floor
    assert b.sqrt(b.const(2.0)) == math.floor(math.sqrt(2.0) * 2**19) == 741455
    assert b.sqrt(b.const(4.0)) == b.const(2.0)
    assert b.sqrt(1) == 724  # sqrt(2**-19) * 2**19 = sqrt(2**19) = 724.08
    assert b.sqrt(0) == 0
    assert b.sqrt(-5) == 0  # negative -> 0
    assert b.sqrt(INT32_MIN) == 0


@settings(deadline=None, max_examples=500)
@given(st.integers(min_value=1, max_value=INT32_MAX))
def test_fixed_sqrt_is_floor_of_exact_root(x):
    r = Fixed().sqrt(x)
    # r = floor(sqrt(x * 2**F))  <=>  r^2 <= x 2^F < (r + 1)^2
    assert r * r <= x * ONE < (r + 1) * (r + 1)
    assert 0 < r <= INT32_MAX


@pytest.mark.parametrize(
    ("x", "expected"),
    [(2.5, 3), (-2.5, -3), (2.4, 2), (-2.4, -2), (0.5, 1), (-0.5, -1), (0.0, 0), (1000.75, 1001)],
)
def test_fixed_round_to_int_half_away_from_zero(x, expected):
    b = Fixed()
    assert b.round_to_int(b.const(x)) == expected


def test_fixed_round_to_int_just_below_half():
    b = Fixed()
    assert b.round_to_int(b.const(2.5) - 1) == 2
    assert b.round_to_int(b.const(-2.5) + 1) == -2
    assert b.round_to_int(b.const(0.5) - 1) == 0


@settings(deadline=None, max_examples=500)
@given(int32s, int32s)
def test_fixed_add_sub_match_definition(x, y):
    b = Fixed()
    assert b.add(x, y) == sat(x + y)
    assert b.sub(x, y) == sat(x - y)
    assert b.to_float(x) == x / 2**19


def test_fixed_comparisons_and_clamp():
    b = Fixed()
    assert b.min(3, 5) == 3 and b.max(3, 5) == 5
    assert b.clamp(b.const(7.0), b.const(-1.0), b.const(2.0)) == b.const(2.0)
    assert b.is_finite_within(b.from_input(math.nan), b.const(1000.0)) is False
