"""Exact C literals of backend values: hex floats for IEEE types, raw integers for fixed point.

The C compiler never converts decimal text: a hex-float literal denotes one binary value
exactly, and every value printed here is representable in the target type, so the literal
is that value bit for bit.
"""

from __future__ import annotations

import math

from busr.numeric.backends import INT32_MAX, INT32_MIN, Backend, Value


def hex_float(x: float) -> str:
    """``x`` as the shortest exact C hex-float text (no suffix), e.g. ``0x1.921fb6p+1``."""
    if not math.isfinite(x):
        raise ValueError(f"no C literal for non-finite {x!r}")
    text = x.hex()  # [-]0xH.HHHHp[+-]E, the mantissa padded with zeros
    sign = "-" if text.startswith("-") else ""
    mantissa, exponent = text.lstrip("-")[2:].split("p")
    whole, _, frac = mantissa.partition(".")
    frac = frac.rstrip("0")
    return f"{sign}0x{whole}{'.' + frac if frac else ''}p{exponent}"


def c_literal(b: Backend, v: Value) -> str:
    """The exact C literal of value ``v`` of backend ``b``, parenthesised when negative."""
    if b.kind == "fixed":
        raw = int(v)
        if raw == INT32_MAX:
            return "INT32_MAX"
        if raw == INT32_MIN:
            return "INT32_MIN"
        return f"INT32_C({raw})" if raw >= 0 else f"(-INT32_C({-raw}))"
    x = b.to_float(v)
    if b.bits(b.const(x)) != b.bits(v):
        raise ValueError(f"{x!r} is not a value of {b.name}")
    text = hex_float(x) + ("f" if b.bits_width == 32 else "")
    return f"({text})" if text.startswith("-") else text


def real_literal(b: Backend, x: float) -> str:
    """The literal of the real number ``x`` rounded once to backend ``b``."""
    return c_literal(b, b.const(x))
