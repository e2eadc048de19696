"""The guards that let EVA bound the float trig ratios and the ADRC states change no bit: each
equals the plain computation it replaces, special values included (docs/proof.md)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from busr.control import adrc, trig
from busr.numeric.backends import Backend, make_backend
from busr.numeric.constants import constants

FLOATS = ("f32", "f64")


def _specials(b: Backend) -> list:
    """Zeros, subnormals, around ratio_split and 1, large, the largest, inf and NaN (as |x|)."""
    k = constants(b)
    tiny = float(np.finfo(np.float32 if b.name == "f32" else np.float64).smallest_subnormal)
    big = float(np.finfo(np.float32 if b.name == "f32" else np.float64).max)
    split = b.to_float(k.ratio_split)
    raw = [0.0, tiny, 3 * tiny, split / 3, split, split * 1.5, 0.1, 0.5, 1.0, 3.0, 1316.0, 2.6e7]
    raw += [big / 2, big, math.inf, math.nan]
    return [b.const(x) for x in raw]


def _same(b: Backend, u, v) -> bool:  # noqa: ANN001 (backend values)
    nan_u, nan_v = b.to_float(u) != b.to_float(u), b.to_float(v) != b.to_float(v)
    return (nan_u and nan_v) or (not nan_u and not nan_v and b.bits(u) == b.bits(v))


@pytest.mark.parametrize("name", FLOATS)
def test_unit_ratio_is_the_quotient(name: str) -> None:
    b = make_backend(name)
    with b.quiet():
        for num, den in itertools.product(_specials(b), repeat=2):
            if b.le(num, den) or b.to_float(num) != b.to_float(num) or b.to_float(den) != b.to_float(den):
                if b.eq(den, constants(b).zero):
                    continue  # hypot and atan2 never divide by 0 (handled before)
                assert _same(b, trig._unit_ratio(b, num, den), b.div(num, den)), (num, den)


@pytest.mark.parametrize("name", FLOATS)
def test_octant_ratio_is_the_quotient_off_the_origin(name: str) -> None:
    b = make_backend(name)
    z = constants(b).zero
    with b.quiet():
        for ax, ay in itertools.product(_specials(b), repeat=2):
            if b.eq(ax, z) and b.eq(ay, z):
                continue  # the origin: atan2 returns 0 before the ratio
            swap = b.gt(ay, ax)
            plain = b.div(b.select(swap, ax, ay), b.select(swap, ay, ax))
            assert _same(b, trig._octant_ratio(b, ax, ay, swap), plain), (ax, ay)


@pytest.mark.parametrize("name", FLOATS)
def test_adrc_bound_keeps_every_value_inside_it_and_nan(name: str) -> None:
    b = make_backend(name)
    limit = constants(b).adrc_state_limit
    for x in (0.0, -0.0, 1e-30, -1316.0, 999999.9, 1e6, -1e6):
        v = b.const(x)
        assert b.bits(adrc._bounded(b, v)) == b.bits(v)
    assert b.to_float(adrc._bounded(b, b.const(math.nan))) != b.to_float(adrc._bounded(b, b.const(math.nan)))
    assert b.bits(adrc._bounded(b, b.const(math.inf))) == b.bits(limit)
    assert b.bits(adrc._bounded(b, b.const(-3e6))) == b.bits(b.neg(limit))
