"""Python codec of the protocol: quantise, pack, protect (E2E) and decode frames.

The generated C codec (``codegen/protocol_gen.py``) implements the same operations in the same
order, so both give the same bytes for the same inputs (``tests/test_protocol_codec.py``).

Quantisation of a physical value v of a signal: q = (v - offset) / scale in float64; NaN gives the
signal's safe code (physical 0 clamped to the range); otherwise round half away from zero and
saturate to the signal's range, reporting the saturation as "clipped".
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from busr.protocol.e2e import frame_crc
from busr.protocol.spec import CRC, DLC, MAC, VALUE, Message, Signal


@dataclass(frozen=True)
class Encoded:
    data: bytes  # the 8 data bytes
    clipped: int  # bit i: the i-th user signal (Message.values) was saturated to its range


def quantise(s: Signal, v: float) -> tuple[int, bool]:
    """(raw code, clipped) of a physical value."""
    q = (float(v) - s.offset) / s.scale
    lo, hi = s.raw_min, s.raw_max
    if q != q:  # NaN
        return s.safe_raw, True
    if q < lo - 1.0:
        return lo, True
    if q > hi + 1.0:
        return hi, True
    r = int(abs(q) + 0.5)
    if q < 0.0:
        r = -r
    if r < lo:
        return lo, True
    if r > hi:
        return hi, True
    return r, False


def clamp_int(s: Signal, v: int) -> tuple[int, bool]:
    """(raw, clipped) of an integer signal value."""
    if v < s.raw_min:
        return s.raw_min, True
    if v > s.raw_max:
        return s.raw_max, True
    return int(v), False


def pack(msg: Message, raw: Mapping[str, int]) -> bytes:
    """The 8 bytes holding the raw signal values (missing signals are 0)."""
    u = 0
    for s in msg.signals:
        u |= (int(raw.get(s.name, 0)) & s.mask) << s.start
    return u.to_bytes(DLC, "little")


def unpack(msg: Message, data: bytes) -> dict[str, int]:
    """Raw signal values of an 8-byte frame (signed signals sign-extended)."""
    u = int.from_bytes(bytes(data[:DLC]), "little")
    return {s.name: raw_field(s, u) for s in msg.signals}


def raw_field(s: Signal, u: int) -> int:
    r = (u >> s.start) & s.mask
    if s.signed and r >> (s.length - 1):
        r -= 1 << s.length
    return r


def encode(msg: Message, values: Mapping[str, float | int], robot: int, counter: int = 0) -> Encoded:
    """An E2E-protected frame of ``msg`` for ``robot`` with alive counter ``counter`` (a MAC field
    left out is 0)."""
    raw: dict[str, int] = {"counter": counter & 0xF}
    clipped = 0
    for i, s in enumerate(msg.values):
        v = values.get(s.name, 0) if s.role == MAC else values[s.name]  # no MAC: plain E2E mode
        r, c = quantise(s, v) if s.role == VALUE else clamp_int(s, int(v))
        raw[s.name] = r
        clipped |= int(c) << i
    data = bytearray(pack(msg, raw))
    data[0] = frame_crc(msg.can_id(robot), data)
    return Encoded(bytes(data), clipped)


def decode(msg: Message, data: bytes) -> dict[str, float | int]:
    """Signal values of a frame: physical (float64) for quantities, integers for the rest."""
    raw = unpack(msg, data)
    return {s.name: (s.physical(raw[s.name]) if s.role == VALUE else raw[s.name]) for s in msg.signals}


def crc_ok(msg: Message, robot: int, data: bytes) -> bool:
    """Whether an 8-byte frame passes the E2E CRC check."""
    crc = next(s for s in msg.signals if s.role == CRC)
    return len(data) == DLC and raw_field(crc, data[0]) == frame_crc(msg.can_id(robot), data)
