"""Serial transport: COBS + CRC-16 framing survives garbage, truncation and concatenation, and the
generated C deframer takes the Python deframer's decision for every byte."""

from __future__ import annotations

import random

from hypothesis import given, settings
from hypothesis import strategies as st

from busr.protocol import codec, spec
from busr.protocol.receiver import ACCEPTED, Receiver, RxConfig
from busr.protocol.serial import (
    SER_COBS,
    SER_CRC,
    SER_FRAME,
    SER_LENGTH,
    Deframer,
    FrameDeframer,
    decode_frame,
    encode_frame,
    encoded_size,
    frame_packet,
)
from sil.protocol_c import CDeframer, CFrameDeframer, CReceiver, c_encode_frame, c_frame_packet


def _thrust_frame(counter: int) -> tuple[int, bytes]:
    values = {s.name: 0.5 + 0.25 * i for i, s in enumerate(spec.THRUST.values)}
    return spec.THRUST.can_id(1), codec.encode(spec.THRUST, values, 1, counter).data


def test_packets_round_trip_and_concatenated_packets_all_come_out():
    frames = [_thrust_frame(k) for k in range(5)] + [(0x7FF, b""), (0x123, b"\0\0\0"), (0x010, bytes(8))]
    wire = b"".join(frame_packet(i, d) for i, d in frames)
    assert 0 not in wire.replace(b"\0", b"")  # (trivially) and every packet is delimited
    assert Deframer().feed_all(wire) == [(SER_FRAME, i, d) for i, d in frames]


def test_garbage_truncation_and_bit_errors_are_reported_and_the_next_packet_still_arrives():
    good = frame_packet(*_thrust_frame(3))
    rng = random.Random(1)
    garbage = bytes(rng.randrange(1, 256) for _ in range(40))
    corrupt = bytearray(good)
    corrupt[5] ^= 0x10
    wire = garbage + good + good[:7] + good + bytes(corrupt) + good + b"\x05\x00" + good
    results = [r for r, _, _ in Deframer().feed_all(wire)]
    assert results[0] == SER_LENGTH  # 40 bytes without a delimiter: longer than any packet
    assert results[2] in (SER_COBS, SER_LENGTH)  # truncated: its last COBS group is cut short
    assert results[4] == SER_CRC and results[6] == SER_COBS
    assert results[1::2] == [SER_FRAME] * 4  # every good packet after a bad one still arrives


def test_frames_received_over_serial_go_through_the_same_receiver_checks():
    d, rx = Deframer(), Receiver(RxConfig(1))
    t = _thrust_frame(4)
    s_values = {s.name: 0.1 for s in spec.SERVO.values}
    s = (spec.SERVO.can_id(1), codec.encode(spec.SERVO, s_values, 1, 4).data)
    short = (t[0], t[1][:6])  # a well-framed but truncated CAN payload: the receiver rejects its length
    decisions = [
        rx.frame(0, i, data) for _, i, data in d.feed_all(b"".join(frame_packet(*f) for f in (t, s, short)))
    ]
    assert decisions[:2] == [ACCEPTED, ACCEPTED] and decisions[2] != ACCEPTED
    assert rx.output()[0] == [0.5, 0.75, 1.0, 1.25]


@settings(max_examples=300, deadline=None)
@given(frames=st.lists(st.tuples(st.integers(0, 0xFFFF), st.binary(max_size=8)), max_size=6))
def test_c_framing_bytes_equal_python_framing_bytes(frames):
    for can_id, data in frames:
        assert c_frame_packet(can_id, data) == frame_packet(can_id, data)


@st.composite
def _line(draw) -> bytes:
    """A serial line: valid packets, cut, corrupted, glued together, with garbage between."""
    parts = []
    for _ in range(draw(st.integers(0, 8))):
        p = bytearray(frame_packet(draw(st.integers(0, 0x7FF)), draw(st.binary(max_size=8))))
        mode = draw(st.integers(0, 4))
        if mode == 1:
            p = p[: draw(st.integers(0, len(p)))]
        elif mode == 2:
            p[draw(st.integers(0, len(p) - 1))] ^= draw(st.integers(1, 255))
        elif mode == 3:
            p = bytearray(draw(st.binary(max_size=30)))
        parts.append(bytes(p))
    return b"".join(parts)


@settings(max_examples=400, deadline=None)
@given(line=_line() | st.binary(max_size=200))
def test_c_deframer_decisions_equal_python_on_any_byte_stream(line):
    py, c = Deframer(), CDeframer()
    for b in line:
        r = py.feed(b)
        assert c.feed(b) == r
        if r == SER_FRAME:
            assert (c.can_id, c.data) == (py.can_id, py.data)
    assert c.count == py.count


def test_serial_and_c_receiver_together():
    d, rx = CDeframer(), CReceiver(RxConfig(1))
    out = [
        rx.frame(0, i, data) for r, i, data in d.feed_all(frame_packet(*_thrust_frame(0))) if r == SER_FRAME
    ]
    assert out == [ACCEPTED]


def _no_zero(b: bytes) -> bytes:
    return b.replace(b"\0", b"\1")  # long runs without 0x00: COBS groups of 254 bytes


@settings(max_examples=200, deadline=None)
@given(payload=st.binary(min_size=1, max_size=700) | st.binary(min_size=250, max_size=520).map(_no_zero))
def test_long_frames_the_pil_link_uses_encode_alike_in_c_and_python_and_round_trip(payload):
    wire = encode_frame(payload)
    assert c_encode_frame(payload) == wire
    assert len(wire) <= encoded_size(len(payload) + 2) + 1 and wire[-1] == 0 and 0 not in wire[:-1]
    assert decode_frame(wire[:-1]) == payload
    cap = encoded_size(len(payload) + 2)
    py, c = FrameDeframer(cap), CFrameDeframer(cap)
    for b in wire:
        assert c.feed(b) == py.feed(b)
    assert py.payload == c.payload == payload and py.count == c.count


@settings(max_examples=200, deadline=None)
@given(line=st.lists(st.binary(max_size=300).map(encode_frame) | st.binary(max_size=300), max_size=6))
def test_c_frame_deframer_decisions_equal_python_on_any_byte_stream(line):
    py, c = FrameDeframer(200), CFrameDeframer(200)
    for b in b"".join(line):
        r = py.feed(b)
        assert c.feed(b) == r
        if r == SER_FRAME:
            assert c.payload == py.payload
    assert c.count == py.count
