"""COBS + CRC-16 framing of byte streams: the protocol's serial transport and the PIL link.

A frame is COBS(payload + CRC-16/CCITT-FALSE LE) + 0x00 (polynomial 0x1021, initial value 0xFFFF,
no reflection, no final XOR; check value of "123456789" = 0x29B1).  The deframer takes one byte at
a time, resynchronises on every 0x00, and reports COBS, length and CRC errors; garbage, truncated,
over-long and concatenated input is handled.  ``check_frame`` is the one decision on a frame's COBS
bytes; ``FrameDeframer`` (any payload length, the PIL link and the firmware's request frames) and
``Deframer`` (the protocol's packets) are built on it.

Protocol packet before COBS: CAN id (2 bytes LE), the n data bytes (0..8), the CRC over id + data.
On the wire: 0x00, COBS(packet + CRC), 0x00 (the leading delimiter ends any partial packet left on
the line, so a truncated packet never swallows the next one).  Its output (id, data) goes to the
same receiver as a CAN frame, which checks length, E2E CRC, range and sequence.

Mirrors the generated C framing (``busr_frame_*``, ``busr_serial_*``) decision for decision.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

from cobs import cobs as _cobs

from busr.protocol.spec import DLC

CRC_BYTES = 2
MIN_PACKET = 2 + CRC_BYTES  # decoded: a CAN id and the CRC, no data
MAX_PACKET = 2 + DLC + CRC_BYTES


def encoded_size(n: int) -> int:
    """Longest COBS encoding of ``n`` bytes (no delimiter): one code byte per started 254."""
    return n + n // 254 + 1


MAX_ENCODED = encoded_size(MAX_PACKET)
MAX_WIRE = MAX_ENCODED + 2  # with both delimiters

SER_NONE = 0  # byte consumed, no packet ended
SER_FRAME = 1  # a valid packet ended: (can_id, data)
SER_COBS = 2
SER_LENGTH = 3  # too short, or too long for the buffer
SER_CRC = 4
SER_NAMES = ("NONE", "FRAME", "COBS", "LENGTH", "CRC")


def _crc16_table() -> tuple[int, ...]:
    table = []
    for b in range(256):
        c = b << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x1021) & 0xFFFF if c & 0x8000 else (c << 1) & 0xFFFF
        table.append(c)
    return tuple(table)


CRC16_TABLE = _crc16_table()


def crc16_ccitt(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE, a byte at a time from a table: the serial stream's hot loop.  Checked
    bit for bit against ``crccheck`` (``Crc16CcittFalse``) in the tests; ``crccheck`` itself runs
    as slow as a bitwise loop, about 7x slower than this table, so it is the oracle, not
    the implementation."""
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ CRC16_TABLE[(crc >> 8) ^ byte]
    return crc


def cobs_encode(data: bytes) -> bytes:
    """COBS encoding (no delimiter): the ``cobs`` package (its C extension)."""
    return _cobs.encode(bytes(data))


def cobs_decode(enc: bytes) -> bytes | None:
    """Strict COBS decoding; None if a group runs past the end or a byte is 0 (``cobs`` package:
    it refuses exactly those)."""
    try:
        return _cobs.decode(bytes(enc))
    except _cobs.DecodeError:
        return None


def encode_frame(payload: bytes, lead: bool = False) -> bytes:
    """COBS(payload + CRC-16 LE) + 0x00, with a leading 0x00 too when ``lead``."""
    crc = crc16_ccitt(payload)
    body = cobs_encode(bytes(payload) + bytes((crc & 0xFF, crc >> 8))) + b"\x00"
    return b"\x00" + body if lead else body


def check_frame(enc: bytes, min_len: int = CRC_BYTES + 1, max_len: int | None = None) -> tuple[int, bytes]:
    """(result, payload) of one frame's COBS bytes (no delimiter): SER_FRAME with the payload,
    else SER_COBS, SER_LENGTH (decoded length, CRC included, outside min_len..max_len) or SER_CRC."""
    dec = cobs_decode(enc)
    if dec is None:
        return SER_COBS, b""
    if len(dec) < min_len or (max_len is not None and len(dec) > max_len):
        return SER_LENGTH, b""
    if crc16_ccitt(dec[:-CRC_BYTES]) != dec[-2] | (dec[-1] << 8):
        return SER_CRC, b""
    return SER_FRAME, dec[:-CRC_BYTES]


class FramingError(ValueError):
    """A frame that is not valid COBS, too short, or fails its CRC."""


def decode_frame(enc: bytes) -> bytes:
    """Payload of one frame's COBS bytes (without the 0x00), CRC checked; raises FramingError."""
    r, payload = check_frame(enc)
    if r != SER_FRAME:
        raise FramingError(f"bad frame: {SER_NAMES[r]}")
    return payload


def frame_packet(can_id: int, data: bytes) -> bytes:
    """The bytes to write for one protocol frame: 0x00 + COBS(id, data, crc16) + 0x00."""
    if len(data) > DLC:
        raise ValueError(f"data: {len(data)} bytes, at most {DLC}")
    return encode_frame(bytes((can_id & 0xFF, (can_id >> 8) & 0xFF)) + bytes(data), lead=True)


@dataclass
class FrameDeframer:
    """Byte-at-a-time deframer of frames up to ``cap`` COBS bytes (mirror of ``busr_frame_rx_t``)."""

    cap: int
    min_len: int = CRC_BYTES + 1  # decoded bytes, CRC included: one payload byte at least
    max_len: int | None = None
    buf: bytearray = field(default_factory=bytearray)
    overflow: int = 0
    count: list[int] = field(default_factory=lambda: [0] * len(SER_NAMES))  # per result except NONE
    payload: bytes = b""

    def feed(self, byte: int) -> int:
        """One byte; on SER_FRAME the frame's payload is in ``payload``."""
        if byte != 0:
            if not self.overflow:
                if len(self.buf) == self.cap:
                    self.overflow = 1
                else:
                    self.buf.append(byte)
            return SER_NONE
        enc, over = bytes(self.buf), self.overflow
        self.buf.clear()
        self.overflow = 0
        if over:
            return self._result(SER_LENGTH)
        if not enc:
            return SER_NONE
        r, self.payload = check_frame(enc, self.min_len, self.max_len)
        return self._result(r)

    def _result(self, r: int) -> int:
        if self.count[r] < 0xFFFFFFFF:
            self.count[r] += 1
        return r


@dataclass
class Deframer(FrameDeframer):
    """The protocol's packets (mirror of ``busr_serial_deframer_t``): on SER_FRAME the packet is in
    ``can_id`` and ``data``."""

    cap: int = MAX_ENCODED
    min_len: int = MIN_PACKET
    max_len: int | None = MAX_PACKET
    can_id: int = 0
    data: bytes = b""

    def feed(self, byte: int) -> int:
        r = super().feed(byte)
        if r == SER_FRAME:
            self.can_id = self.payload[0] | (self.payload[1] << 8)
            self.data = self.payload[2:]
        return r

    def feed_all(self, stream: Iterable[int]) -> list[tuple[int, int, bytes]]:
        """(result, can_id, data) for every byte that ended a packet (NONE results left out)."""
        out = []
        for b in stream:
            r = self.feed(b)
            if r != SER_NONE:
                out.append((r, self.can_id, self.data) if r == SER_FRAME else (r, 0, b""))
        return out
