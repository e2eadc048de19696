"""Controller constants, computed once per backend in that backend's type.

The generated C receives each of these as an exact literal (hex float or raw integer), so the
C compiler never converts decimal text.  ``constants(b)`` is the single place they come from.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from fractions import Fraction
from functools import cache

from busr.numeric.backends import Backend, Value, make_backend

ADRC_STATE_LIMIT = 1.0e6
"""|x| bound of the float ADRC states: far beyond any reachable value (docs/numerics.md's range
analysis finds at most 1,316 in any op of any shipped scenario), the state invariant that
docs/proof.md proves."""

# pi/2 to 50 digits: the Cody-Waite low part must not inherit float64's error in pi
HALF_PI_50 = Fraction("1.5707963267948966192313216916397514420985846996876")


def _terms_needed(bound: float, first_power: int, step: int, coeff, precision_bits: int) -> int:
    """Polynomial terms until the next term's magnitude at ``bound`` is below 2**-(p+2)."""
    tol = 2.0 ** -(precision_bits + 2)
    n = 0
    while True:
        power = first_power + step * n
        if abs(coeff(n)) * bound**power < tol:
            return max(n, 1)
        n += 1


@dataclass(frozen=True)
class Constants:
    """Named constants of one backend.  Lists are polynomial coefficients, highest last."""

    zero: Value
    one: Value
    two: Value
    half: Value
    quarter: Value
    sqrt2_over_4: Value  # eq. 13: the sqrt(2)/4 thrust offset factor
    inv_sqrt2: Value  # eq. 11: 1/sqrt(2) in B_X
    pi: Value
    half_pi: Value
    quarter_pi: Value
    two_over_pi: Value
    half_pi_hi: Value  # Cody-Waite split of pi/2: k * half_pi_hi is exact for |k| < 2**10
    half_pi_lo: Value
    tan_pi_8: Value  # atan argument reduction threshold
    ratio_split: Value  # floats: 2**-64 (f32), 2**-512 (f64): where trig._unit_ratio splits its divisor
    adrc_state_limit: Value  # |x| bound of the ADRC states (adrc._bounded; docs/proof.md)
    adrc_state_low: Value  # -adrc_state_limit (a constant: no op result of that size)
    sin_coeffs: tuple[Value, ...]  # -1/3!, 1/5!, ... (Taylor, on |r| <= pi/4)
    cos_coeffs: tuple[Value, ...]  # -1/2!, 1/4!, ...
    atan_coeffs: tuple[Value, ...]  # -1/3, 1/5, ... (Taylor, on |t| <= tan(pi/8))

    def items(self) -> list[tuple[str, Value | tuple[Value, ...]]]:
        """(name, value) in declaration order, for code generation."""
        return [(f.name, getattr(self, f.name)) for f in fields(self)]


def _cody_waite_hi(x: float, precision_bits: int) -> float:
    keep = max(precision_bits - 11, 1)
    exponent = math.frexp(x)[1]
    scale = 2.0 ** (keep - exponent)
    return math.floor(x * scale) / scale


def _build(b: Backend) -> Constants:
    p = b.precision_bits
    reduced = math.pi / 4 * (1 + 2.0**-10)  # a little beyond pi/4: rounding of the reduction
    n_sin = _terms_needed(reduced, 3, 2, lambda n: 1 / math.factorial(3 + 2 * n), p)
    n_cos = _terms_needed(reduced, 2, 2, lambda n: 1 / math.factorial(2 + 2 * n), p)
    tan_pi_8 = math.tan(math.pi / 8)
    n_atan = _terms_needed(tan_pi_8 * (1 + 2.0**-10), 3, 2, lambda n: 1 / (3 + 2 * n), p)
    hi = math.pi / 2 if b.kind == "fixed" else _cody_waite_hi(math.pi / 2, p)
    hi_c = b.const(hi)
    lo = float(HALF_PI_50 - Fraction(b.to_float(hi_c)))  # exact pi/2 - hi, rounded once
    c = b.const
    return Constants(
        zero=c(0.0),
        one=c(1.0),
        two=c(2.0),
        half=c(0.5),
        quarter=c(0.25),
        sqrt2_over_4=c(math.sqrt(2.0) / 4.0),
        inv_sqrt2=c(1.0 / math.sqrt(2.0)),
        pi=c(math.pi),
        half_pi=c(math.pi / 2),
        quarter_pi=c(math.pi / 4),
        two_over_pi=c(2.0 / math.pi),
        half_pi_hi=hi_c,
        half_pi_lo=c(lo),
        tan_pi_8=c(tan_pi_8),
        ratio_split=c(0.0 if b.kind == "fixed" else 2.0 ** {32: -64, 64: -512}[b.bits_width]),
        adrc_state_limit=c(ADRC_STATE_LIMIT),
        adrc_state_low=c(-ADRC_STATE_LIMIT),
        sin_coeffs=tuple(c((-1) ** (n + 1) / math.factorial(3 + 2 * n)) for n in range(n_sin)),
        cos_coeffs=tuple(c((-1) ** (n + 1) / math.factorial(2 + 2 * n)) for n in range(n_cos)),
        atan_coeffs=tuple(c((-1) ** (n + 1) / (3 + 2 * n)) for n in range(n_atan)),
    )


@cache
def _constants_by_name(name: str) -> Constants:
    return _build(make_backend(name))


def constants(b: Backend) -> Constants:
    """The constants of backend ``b`` (cached per backend name; a recording backend asks its
    sink, so the C printer sees them as named literals)."""
    if b.recording is not None:
        return b.recording.sink.constants(b.recording)
    return _constants_by_name(b.name)
