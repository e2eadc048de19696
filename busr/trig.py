"""Trigonometric kernels written with backend ops only (no libm transcendentals).

sin/cos: Cody-Waite reduction by pi/2, Taylor polynomials on |r| <= pi/4, quadrant swap.
atan2:   octant reduction to t in [0, 1], t -> (t-1)/(t+1) above tan(pi/8), Taylor series.
hypot:   max * sqrt(1 + (min/max)^2), so no intermediate square can overflow the format.

Polynomial lengths follow the backend's precision (``busr.constants``); the generated C is
printed from these functions.  Accuracy: docs/numerics.md.
"""

from __future__ import annotations

from busr.constants import constants
from busr.numeric import Backend, Value
from busr.record import block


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
    k = constants(b)
    swap = b.gt(ay, ax)
    t = b.div(b.select(swap, ax, ay), b.select(swap, ay, ax))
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
        q = b.div(b.min(ax, ay), larger)
        return b.mul(larger, b.sqrt(b.add(k.one, b.mul(q, q))))

    length = b.cond(b.eq(larger, k.zero), lambda: k.zero, scaled)
    return length
