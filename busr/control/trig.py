"""Trigonometric kernels written with backend ops only (no libm transcendentals).

sin/cos: Cody-Waite reduction by pi/2, Taylor polynomials on |r| <= pi/4, quadrant swap.
atan2:   octant reduction to t in [0, 1], t -> (t-1)/(t+1) above tan(pi/8), Taylor series.
hypot:   max * sqrt(1 + (min/max)^2), so no intermediate square can overflow the format.
polar:   hypot and atan2 of one point with the one quotient both take (the allocation's).

Polynomial lengths follow the backend's precision (``busr.numeric.constants``); the generated C is
printed from these functions.  Accuracy: docs/numerics.md.
"""

from __future__ import annotations

from busr.numeric.backends import Backend, Value
from busr.numeric.constants import constants
from busr.numeric.record import block


def _horner(b: Backend, z: Value, coeffs: tuple[Value, ...]) -> Value:
    """c0 + z*(c1 + z*(c2 + ...)), innermost first."""
    acc = coeffs[-1]
    for c in reversed(coeffs[:-1]):
        acc = b.add(c, b.mul(z, acc))
    return acc


@block
def sincos(b: Backend, x: Value) -> tuple[Value, Value]:
    """sincos: Cody-Waite reduction x = q pi/2 + r, Taylor polynomials in r, quadrant swap.

    The caller keeps |x| below 2**9 (inputs are range-checked)."""
    k = constants(b)
    q = b.round_to_int(b.mul(x, k.two_over_pi))
    r = b.sub(b.sub(x, b.mul_int(k.half_pi_hi, q)), b.mul_int(k.half_pi_lo, q))
    z = b.mul(r, r)
    s = b.add(r, b.mul(b.mul(r, z), _horner(b, z, k.sin_coeffs)))
    c = b.add(k.one, b.mul(z, _horner(b, z, k.cos_coeffs)))
    # quadrant q & 3 = 0: (s, c), 1: (c, -s), 2: (-s, -c), 3: (-c, s)
    odd = b.itest(q, 1)
    sin_mag = b.select(odd, c, s)
    cos_mag = b.select(odd, s, c)
    sin_x = b.select(b.itest(q, 2), b.neg(sin_mag), sin_mag)
    cos_x = b.select(b.itest(b.iadd(q, 1), 2), b.neg(cos_mag), cos_mag)
    return sin_x, cos_x


def _unit_ratio(b: Backend, _num: Value, _den: Value) -> Value:
    """num / den for 0 <= num <= den, den > 0, or NaN: at most 1.  Floats: written so that a
    non-relational analysis (Frama-C EVA, docs/proof.md) bounds it too, without changing a bit:
    the quotient is taken on either side of ``ratio_split`` (so each side's divisor is bounded
    away from 0), below it with the numerator first bounded by the divisor (``min(den, num)`` is
    num, NaN included), and bounded by 1 (``min(1, q)`` is q, NaN included).  (Underscores: the
    C names the values after the caller's variables.)"""
    if b.kind == "fixed":
        return b.div(_num, _den)
    k = constants(b)
    return b.cond(
        b.ge(_den, k.ratio_split),
        lambda: b.min(k.one, b.div(_num, _den)),
        lambda: b.min(k.one, b.div(b.min(_den, _num), _den)),
    )


def _octant_ratio(b: Backend, ax: Value, ay: Value, swap: bool) -> Value:
    """(swap ? ax : ay) / (swap ? ay : ax), in [0, 1] off the origin.  Floats: each quotient a
    ``_unit_ratio`` with its divisor's sign visible; not swapped with ax not > 0 is ax NaN, or
    ax = 0 with ay NaN (the origin is handled before), where min(ax, ay) + ax is a NaN as the
    quotient is (and, to an analysis that does not know the origin is excluded, 0)."""
    if b.kind == "fixed":
        return b.div(b.select(swap, ax, ay), b.select(swap, ay, ax))
    k = constants(b)
    return b.cond(
        swap,
        lambda: _unit_ratio(b, ax, ay),
        lambda: b.cond(b.gt(ax, k.zero), lambda: _unit_ratio(b, ay, ax), lambda: b.add(b.min(ax, ay), ax)),
    )


@block
def atan2(b: Backend, y: Value, x: Value) -> Value:
    """atan2: octant reduction to t in [0, 1], t -> (t - 1)/(t + 1) above tan(pi/8), Taylor series.

    Result in [-pi, pi]; atan2(0, 0) = 0 (the neutral servo angle)."""
    k = constants(b)
    ax = b.abs(x)
    ay = b.abs(y)
    at_origin = b.land(b.eq(ax, k.zero), b.eq(ay, k.zero))
    angle = b.cond(at_origin, lambda: k.zero, lambda: _atan2_off_origin(b, y, x, ax, ay))
    return angle


def _atan2_off_origin(b: Backend, y: Value, x: Value, ax: Value, ay: Value) -> Value:
    swap = b.gt(ay, ax)
    return _angle_of_ratio(b, y, x, swap, _octant_ratio(b, ax, ay, swap))


def _angle_of_ratio(b: Backend, y: Value, x: Value, swap: bool, t: Value) -> Value:
    """atan2(y, x) off the origin from the octant ratio t = (swap ? |x| / |y| : |y| / |x|)."""
    k = constants(b)
    t, offset = b.cond(
        b.gt(t, k.tan_pi_8),
        lambda: (b.div(b.sub(t, k.one), b.add(t, k.one)), k.quarter_pi),
        lambda: (t, k.zero),
    )
    z = b.mul(t, t)
    a = b.add(offset, b.add(t, b.mul(b.mul(t, z), _horner(b, z, k.atan_coeffs))))
    a = b.select(swap, b.sub(k.half_pi, a), a)
    a = b.select(b.lt(x, k.zero), b.sub(k.pi, a), a)
    return b.select(b.lt(y, k.zero), b.neg(a), a)


@block
def hypot(b: Backend, x: Value, y: Value) -> Value:
    """hypot: max |.| * sqrt(1 + (min/max)^2), so no intermediate square can overflow the format."""
    k = constants(b)
    ax = b.abs(x)
    ay = b.abs(y)
    larger = b.max(ax, ay)

    def scaled() -> Value:
        smaller = b.min(ax, ay)
        q = _unit_ratio(b, smaller, larger)
        return b.mul(larger, b.sqrt(b.add(k.one, b.mul(q, q))))

    length = b.cond(b.eq(larger, k.zero), lambda: k.zero, scaled)
    return length


@block
def polar(b: Backend, x: Value, y: Value) -> tuple[Value, Value]:
    """(hypot(x, y), atan2(y, x)) with the one quotient both take: atan2's octant ratio t is
    hypot's min/max off the origin, so hypot's length is max * sqrt(1 + t^2), bit for bit
    (every value is a number; with a NaN argument the angle is NaN in both forms)."""
    k = constants(b)
    ax = b.abs(x)
    ay = b.abs(y)
    at_origin = b.land(b.eq(ax, k.zero), b.eq(ay, k.zero))

    def off_origin() -> tuple[Value, Value]:
        swap = b.gt(ay, ax)
        t = _octant_ratio(b, ax, ay, swap)
        length = b.mul(b.max(ax, ay), b.sqrt(b.add(k.one, b.mul(t, t))))
        angle = _angle_of_ratio(b, y, x, swap, t)
        return length, angle

    length, angle = b.cond(at_origin, lambda: (k.zero, k.zero), off_origin)
    return length, angle
