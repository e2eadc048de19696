"""The generated C encoder gives the Python encoder's bytes, for every message and any input."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from busr.protocol import codec, spec
from sil.protocol_c import c_decode, c_encode

SETTINGS = settings(max_examples=400, deadline=None)


def _value(s: spec.Signal) -> st.SearchStrategy:
    if s.role != spec.VALUE:
        top = 2**64 - 1 if s.wide else 2**32 - 1  # what the C field holds
        near = st.integers(s.raw_min - 2, min(s.raw_max + 2, top)).filter(lambda x: x >= 0)
        return st.integers(0, top) | near
    lo, hi, lsb = s.physical(s.raw_min), s.physical(s.raw_max), s.scale
    edges = [lo, hi, 0.0, -0.0, lo - lsb / 2, hi + lsb / 2, 0.5 * lsb, -0.5 * lsb, 2.5 * lsb, math.pi / 6]
    return st.one_of(
        st.floats(allow_nan=True, allow_infinity=True),
        st.floats(lo - 3 * lsb, hi + 3 * lsb),
        st.integers(s.raw_min - 3, s.raw_max + 3).map(lambda k: (k + 0.5) * lsb),  # exact ties
        st.sampled_from(edges),
    )


def _values(m: spec.Message) -> st.SearchStrategy:
    return st.fixed_dictionaries({s.name: _value(s) for s in m.values})


def _bits(x: float | int) -> int | float:
    return struct.unpack("<Q", struct.pack("<d", x))[0] if isinstance(x, float) else x


@pytest.mark.parametrize("msg", spec.MESSAGES, ids=lambda m: m.name)
@SETTINGS
@given(data=st.data(), robot=st.integers(0, spec.MAX_ROBOT), counter=st.integers(0, 255))
def test_c_encoder_bytes_equal_python_encoder_bytes(msg, data, robot, counter):
    values = data.draw(_values(msg))
    py = codec.encode(msg, values, robot, counter)
    c = c_encode(msg, values, robot, counter)
    assert c.data == py.data
    assert c.clipped == py.clipped


@pytest.mark.parametrize("msg", spec.MESSAGES, ids=lambda m: m.name)
@SETTINGS
@given(frame=st.binary(min_size=8, max_size=8))
def test_c_decoder_gives_the_python_decoder_values_bit_for_bit(msg, frame):
    py = codec.decode(msg, frame)
    c = c_decode(msg, frame)
    assert {k: _bits(v) for k, v in c.items()} == {k: _bits(py[k]) for k in c}
    used = (int.from_bytes(frame, "little") & msg.used_mask).to_bytes(8, "little")
    assert codec.pack(msg, codec.unpack(msg, frame)) == used  # pack inverts unpack (reserved bits 0)


@pytest.mark.parametrize("msg", [spec.THRUST, spec.SERVO], ids=lambda m: m.name)
@SETTINGS
@given(data=st.data())
def test_in_range_values_survive_the_round_trip_within_half_an_lsb(msg, data):
    values = {s.name: data.draw(st.floats(s.physical(s.raw_min), s.physical(s.raw_max))) for s in msg.values}
    enc = codec.encode(msg, values, 1, 0)
    assert enc.clipped == 0
    dec = codec.decode(msg, enc.data)
    for s in msg.values:
        assert abs(dec[s.name] - values[s.name]) <= s.scale / 2 * (1 + 1e-9)


def test_out_of_range_and_nan_are_clipped_to_the_range_and_reported():
    enc = codec.encode(
        spec.THRUST, {"thrust_1": 129.0, "thrust_2": -1.0, "thrust_3": math.nan, "thrust_4": 1.0}, 1
    )
    dec = codec.decode(spec.THRUST, enc.data)
    assert enc.clipped == 0b0111
    assert (dec["thrust_1"], dec["thrust_2"], dec["thrust_3"]) == (pytest.approx(3.8), 0.0, 0.0)
    enc = codec.encode(
        spec.SERVO, {"servo_1": math.pi / 6, "servo_2": -math.pi / 6, "servo_3": 1.0, "servo_4": -math.inf}, 1
    )
    assert enc.clipped == 0b1100  # +-pi/6 itself is in range
    assert codec.decode(spec.SERVO, enc.data)["servo_3"] == pytest.approx(0.5236)
