"""Trig kernels (busr.control.trig): accuracy of sincos / atan2 / hypot against libm, per backend.

Each kernel is compared with math.* evaluated at the *backend-rounded* input (the kernel cannot
know more than that), so the bound measures the kernel alone.  Bounds, measured / allowed:

    f64   sincos abs 2.2e-16 / 2**-51 (4 units of 2**-53, the rounding of results in [0.5, 1))
          atan2  abs 4.4e-16 / 2**-50 (2 ulp of pi: results reach pi, ulp(pi) = 2**-51)
          hypot  rel 2.8e-16 / 4 * 2**-53 (five rounded ops; first-order analysis gives ~3.3 units)
    f32   sincos abs 8.4e-8  / 4 * 2**-24
          atan2  abs 2.7e-7  / 2**-21 (2 ulp of pi in binary32)
          hypot  rel 1.3e-7  / 4 * 2**-24
    q19   sincos abs 1.7 LSB / 4 LSB, atan2 abs 2.2 LSB / 4 LSB (LSB = 2**-19),
          hypot abs 1.4 LSB (1 + m) / 3 LSB (1 + m): the result is m * sqrt(1 + q^2), so the
          LSB-sized error of the square root is multiplied by m = max(|x|, |y|).
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from busr.control import trig
from busr.numeric.backends import make_backend

BACKENDS = ("f64", "f32", "fixed")
LSB = 2.0**-19

SINCOS_ABS = {"f64": 2.0**-51, "f32": 4 * 2.0**-24, "fixed": 4 * LSB}
ATAN2_ABS = {"f64": 2.0**-50, "f32": 2.0**-21, "fixed": 4 * LSB}


def hypot_tolerance(name: str, exact: float) -> float:
    # floats: relative bound plus one subnormal spacing (results below the smallest normal number
    # have an absolute resolution of 2**-1074 / 2**-149, whatever the kernel does)
    if name == "f64":
        return 4 * 2.0**-53 * exact + 2.0**-1074
    if name == "f32":
        return 4 * 2.0**-24 * exact + 2.0**-149
    return 3 * LSB * (1.0 + exact)


def angle_error(a: float, ref: float) -> float:
    e = abs(a - ref)
    return min(e, abs(e - 2 * math.pi))


QUADRANT_POINTS = sorted(
    {k * math.pi / 4 + d for k in range(-5, 6) for d in (-1e-7, -1e-12, 0.0, 1e-12, 1e-7)}
    | {math.pi, -math.pi, math.nextafter(math.pi, 0.0), math.nextafter(-math.pi, 0.0), 4.0, -4.0}
)
GRID = [-4.0 + 8.0 * i / 2000 for i in range(2001)] + QUADRANT_POINTS


@pytest.mark.parametrize("name", BACKENDS)
def test_sincos_accuracy_on_grid(name):
    b = make_backend(name)
    worst = 0.0
    for x in GRID:
        xb = b.from_input(x)
        xr = b.to_float(xb)
        s, c = trig.sincos(b, xb)
        worst = max(worst, abs(b.to_float(s) - math.sin(xr)), abs(b.to_float(c) - math.cos(xr)))
    assert worst <= SINCOS_ABS[name], f"{name}: max abs error {worst:.3g}"


@pytest.mark.parametrize("name", ["f64", "f32"])
def test_sincos_accuracy_over_documented_range(name):
    """trig.sincos accepts |x| < 2**9.  With a Cody-Waite split of pi/2 (hi exact in q * hi,
    lo = pi/2 - hi to full precision) the reduction error stays far below the polynomial's, so
    the same bound as on [-4, 4] applies.  (Fixed point is not tested here: its pi/2 has only
    19 fractional bits and nothing larger than the yaw limit reaches it.)"""
    b = make_backend(name)
    worst = 0.0
    for i in range(-2000, 2001):
        x = 511.0 * i / 2000
        xb = b.from_input(x)
        xr = b.to_float(xb)
        s, c = trig.sincos(b, xb)
        worst = max(worst, abs(b.to_float(s) - math.sin(xr)), abs(b.to_float(c) - math.cos(xr)))
    assert worst <= SINCOS_ABS[name], f"{name}: max abs error {worst:.3g}"


@pytest.mark.parametrize("name", BACKENDS)
def test_sincos_exact_quadrant_values(name):
    b = make_backend(name)
    tol = SINCOS_ABS[name]
    for x, (s_ref, c_ref) in (
        (0.0, (0.0, 1.0)),
        (math.pi / 2, (1.0, 0.0)),
        (-math.pi / 2, (-1.0, 0.0)),
        (math.pi, (0.0, -1.0)),
        (-math.pi, (0.0, -1.0)),
    ):
        s, c = trig.sincos(b, b.const(x))
        assert abs(b.to_float(s) - s_ref) <= tol + abs(x - b.to_float(b.const(x)))
        assert abs(b.to_float(c) - c_ref) <= tol + abs(x - b.to_float(b.const(x)))
    s, c = trig.sincos(b, b.const(0.0))
    assert b.bits(s) == b.bits(b.const(0.0)) and b.bits(c) == b.bits(b.const(1.0))


@pytest.mark.parametrize("name", BACKENDS)
@settings(deadline=None, max_examples=300)
@given(x=st.floats(min_value=-4.0, max_value=4.0))
def test_sincos_accuracy_random(name, x):
    b = make_backend(name)
    xb = b.from_input(x)
    xr = b.to_float(xb)
    s, c = trig.sincos(b, xb)
    assert abs(b.to_float(s) - math.sin(xr)) <= SINCOS_ABS[name]
    assert abs(b.to_float(c) - math.cos(xr)) <= SINCOS_ABS[name]


def _atan2_points() -> list[tuple[float, float]]:
    pts = []
    for r in (1e-3, 0.1, 1.0, 3.7, 50.0):
        for i in range(721):
            th = -math.pi + 2 * math.pi * i / 720
            pts.append((r * math.sin(th), r * math.cos(th)))
    axes = (0.0, 1.0, -1.0, 2.5, -2.5, 1e-3, -1e-3)
    pts += [(y, x) for y in axes for x in axes if (y, x) != (0.0, 0.0)]
    # octant boundaries |y| = |x| and |y| = tan(pi/8) |x| (the kernel's reduction thresholds)
    t8 = math.tan(math.pi / 8)
    for sx in (1.0, -1.0):
        for sy in (1.0, -1.0):
            pts += [(sy * 1.0, sx * 1.0), (sy * t8, sx * 1.0), (sy * 1.0, sx * t8)]
            pts += [(sy * math.nextafter(t8, 1.0), sx * 1.0), (sy * math.nextafter(t8, 0.0), sx * 1.0)]
    return pts


@pytest.mark.parametrize("name", BACKENDS)
def test_atan2_accuracy_on_grid(name):
    b = make_backend(name)
    worst = 0.0
    for y, x in _atan2_points():
        yb, xb = b.from_input(y), b.from_input(x)
        yr, xr = b.to_float(yb), b.to_float(xb)
        if yr == 0.0 and xr == 0.0:
            continue
        a = b.to_float(trig.atan2(b, yb, xb))
        assert -math.pi - ATAN2_ABS[name] <= a <= math.pi + ATAN2_ABS[name]
        worst = max(worst, angle_error(a, math.atan2(yr, xr)))
    assert worst <= ATAN2_ABS[name], f"{name}: max abs error {worst:.3g}"


@pytest.mark.parametrize("name", BACKENDS)
def test_atan2_axes_and_origin(name):
    b = make_backend(name)
    tol = ATAN2_ABS[name]
    zero = b.const(0.0)
    assert b.bits(trig.atan2(b, zero, zero)) == b.bits(zero)  # atan2(0, 0) = 0: the neutral servo
    for y, x, ref in (
        (1.0, 0.0, math.pi / 2),
        (-1.0, 0.0, -math.pi / 2),
        (0.0, 1.0, 0.0),
        (0.0, -1.0, math.pi),
        (1.0, 1.0, math.pi / 4),
        (-1.0, -1.0, -3 * math.pi / 4),
        (1.0, -1.0, 3 * math.pi / 4),
        (-1.0, 1.0, -math.pi / 4),
    ):
        a = b.to_float(trig.atan2(b, b.const(y), b.const(x)))
        assert abs(a - ref) <= tol, (y, x, a)


def test_atan2_signed_zeros_f64():
    b = make_backend("f64")
    assert trig.atan2(b, 0.0, 0.0) == 0.0
    assert trig.atan2(b, -0.0, -0.0) == 0.0
    assert trig.atan2(b, -0.0, 2.0) == 0.0
    # math.atan2(-0.0, -1.0) = -pi; the kernel tests y < 0 and so gives +pi for y = -0.0: the same
    # direction (both are the angle of the negative x axis), so only |a| = pi is required.
    assert abs(abs(trig.atan2(b, -0.0, -1.0)) - math.pi) <= ATAN2_ABS["f64"]


@pytest.mark.parametrize("name", BACKENDS)
@settings(deadline=None, max_examples=300)
@given(
    y=st.floats(min_value=-100.0, max_value=100.0),
    x=st.floats(min_value=-100.0, max_value=100.0),
)
def test_atan2_accuracy_random(name, y, x):
    b = make_backend(name)
    yb, xb = b.from_input(y), b.from_input(x)
    yr, xr = b.to_float(yb), b.to_float(xb)
    a = b.to_float(trig.atan2(b, yb, xb))
    ref = 0.0 if (yr == 0.0 and xr == 0.0) else math.atan2(yr, xr)
    assert angle_error(a, ref) <= ATAN2_ABS[name]


@pytest.mark.parametrize("name", BACKENDS)
def test_hypot_accuracy_on_grid(name):
    b = make_backend(name)
    for y, x in [*_atan2_points(), (0.0, 0.0), (3.0, 4.0), (-3.0, -4.0), (0.0, -7.5), (1000.0, 1e-3)]:
        yb, xb = b.from_input(y), b.from_input(x)
        yr, xr = b.to_float(yb), b.to_float(xb)
        exact = math.hypot(xr, yr)
        h = b.to_float(trig.hypot(b, xb, yb))
        assert abs(h - exact) <= hypot_tolerance(name, exact), (name, x, y, h, exact)


@pytest.mark.parametrize("name", BACKENDS)
def test_hypot_exact_cases(name):
    b = make_backend(name)
    assert b.bits(trig.hypot(b, b.const(0.0), b.const(0.0))) == b.bits(b.const(0.0))
    assert b.bits(trig.hypot(b, b.const(-2.5), b.const(0.0))) == b.bits(b.const(2.5))
    assert b.bits(trig.hypot(b, b.const(3.0), b.const(4.0))) == b.bits(b.const(5.0))


def test_hypot_fixed_large_values_do_not_overflow():
    # 2000^2 is far outside Q12.19 (|x| < 4096): the scaled form must still give 2000 sqrt(2)
    b = make_backend("fixed")
    h = b.to_float(trig.hypot(b, b.const(2000.0), b.const(-2000.0)))
    assert abs(h - 2000.0 * math.sqrt(2.0)) <= hypot_tolerance("fixed", 2000.0 * math.sqrt(2.0))
    assert b.saturations == 0


@pytest.mark.parametrize("name", BACKENDS)
@settings(deadline=None, max_examples=300)
@given(
    y=st.floats(min_value=-100.0, max_value=100.0),
    x=st.floats(min_value=-100.0, max_value=100.0),
)
def test_hypot_accuracy_random(name, y, x):
    b = make_backend(name)
    yb, xb = b.from_input(y), b.from_input(x)
    exact = math.hypot(b.to_float(xb), b.to_float(yb))
    h = b.to_float(trig.hypot(b, xb, yb))
    assert abs(h - exact) <= hypot_tolerance(name, exact)


@pytest.mark.parametrize("name", BACKENDS)
@settings(deadline=None, max_examples=300)
@given(
    x=st.one_of(st.floats(min_value=-100.0, max_value=100.0), st.sampled_from([0.0, -0.0, 1e-30, -1e-45])),
    y=st.one_of(st.floats(min_value=-100.0, max_value=100.0), st.sampled_from([0.0, -0.0, 1e-30, -1e-45])),
)
def test_polar_is_hypot_and_atan2_bit_for_bit(name, x, y):
    b = make_backend(name)
    xb, yb = b.from_input(x), b.from_input(y)
    length, angle = trig.polar(b, xb, yb)
    assert b.bits(length) == b.bits(trig.hypot(b, xb, yb))
    assert b.bits(angle) == b.bits(trig.atan2(b, yb, xb))


@pytest.mark.parametrize("name", [n for n in BACKENDS if n != "fixed"])
def test_polar_edges_match_hypot_and_atan2(name):
    """Infinities and the smallest values as hypot and atan2 give them; a NaN argument gives a
    NaN angle, as atan2 does (so the step's finiteness check refuses it either way)."""
    b = make_backend(name)
    inf, nan = b.const(math.inf), b.const(math.nan)
    tiny = b.const(2.0**-140 if b.bits_width == 32 else 2.0**-1070)
    one, zero = b.const(1.0), b.const(0.0)
    with b.quiet():  # inf / inf: the step runs its blocks so too (IEEE results, no warnings)
        for x, y in [(inf, one), (b.const(-1.0), inf), (inf, inf), (tiny, tiny), (tiny, zero)]:
            length, angle = trig.polar(b, x, y)
            assert b.bits(length) == b.bits(trig.hypot(b, x, y))
            assert b.bits(angle) == b.bits(trig.atan2(b, y, x))
        for x, y in [(nan, one), (nan, zero), (one, nan), (zero, nan)]:
            angle = b.to_float(trig.polar(b, x, y)[1])
            assert math.isnan(angle) and math.isnan(b.to_float(trig.atan2(b, y, x)))
