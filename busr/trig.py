"""Trigonometric kernels written with backend ops only (no libm transcendentals).

sin/cos: Cody-Waite reduction by pi/2, Taylor polynomials on |r| <= pi/4, quadrant swap.
atan2:   octant reduction to t in [0, 1], t -> (t-1)/(t+1) above tan(pi/8), Taylor series.
hypot:   max * sqrt(1 + (min/max)^2), so no intermediate square can overflow the format.

Polynomial lengths follow the backend's precision (``busr.constants``); the generated C
mirrors these functions line by line.  Accuracy: docs/numerics.md.
"""

from __future__ import annotations

from busr.constants import constants
from busr.numeric import Backend, Value


def _horner(b: Backend, z: Value, coeffs: tuple[Value, ...]) -> Value:
    """c0 + z*(c1 + z*(c2 + ...)), innermost first."""
    acc = coeffs[-1]
    for c in reversed(coeffs[:-1]):
        acc = b.add(c, b.mul(z, acc))
    return acc


def sincos(b: Backend, x: Value) -> tuple[Value, Value]:
    """(sin x, cos x).  The caller keeps |x| below 2**9 (inputs are range-checked)."""
    k = constants(b)
    q = b.round_to_int(b.mul(x, k.two_over_pi))
    r = b.sub(b.sub(x, b.mul_int(k.half_pi_hi, q)), b.mul_int(k.half_pi_lo, q))
    z = b.mul(r, r)
    s = b.add(r, b.mul(b.mul(r, z), _horner(b, z, k.sin_coeffs)))
    c = b.add(k.one, b.mul(z, _horner(b, z, k.cos_coeffs)))
    quadrant = q & 3
    if quadrant == 0:
        return s, c
    if quadrant == 1:
        return c, b.neg(s)
    if quadrant == 2:
        return b.neg(s), b.neg(c)
    return b.neg(c), s


def atan2(b: Backend, y: Value, x: Value) -> Value:
    """atan2(y, x) in [-pi, pi]; atan2(0, 0) = 0 (the neutral servo angle)."""
    k = constants(b)
    ax = b.abs(x)
    ay = b.abs(y)
    if b.eq(ax, k.zero) and b.eq(ay, k.zero):
        return k.zero
    swap = b.gt(ay, ax)
    t = b.div(ax, ay) if swap else b.div(ay, ax)
    offset = k.zero
    if b.gt(t, k.tan_pi_8):
        t = b.div(b.sub(t, k.one), b.add(t, k.one))
        offset = k.quarter_pi
    z = b.mul(t, t)
    a = b.add(offset, b.add(t, b.mul(b.mul(t, z), _horner(b, z, k.atan_coeffs))))
    if swap:
        a = b.sub(k.half_pi, a)
    if b.lt(x, k.zero):
        a = b.sub(k.pi, a)
    if b.lt(y, k.zero):
        a = b.neg(a)
    return a


def hypot(b: Backend, x: Value, y: Value) -> Value:
    """sqrt(x^2 + y^2) without forming x^2 + y^2 (fixed point would overflow)."""
    k = constants(b)
    ax = b.abs(x)
    ay = b.abs(y)
    m = b.max(ax, ay)
    if b.eq(m, k.zero):
        return k.zero
    q = b.div(b.min(ax, ay), m)
    return b.mul(m, b.sqrt(b.add(k.one, b.mul(q, q))))
