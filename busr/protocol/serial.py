"""Serial transport of the same payloads: COBS framing with a CRC-16, 0x00 as the delimiter.

Packet before COBS: CAN id (2 bytes LE), the n data bytes (0..8), CRC-16/CCITT-FALSE (polynomial
0x1021, initial value 0xFFFF, no reflection, no final XOR; check value of "123456789" = 0x29B1)
over id + data, 2 bytes LE.  On the wire: 0x00, COBS(packet), 0x00 (the leading delimiter ends
any partial packet left on the line, so a truncated packet never swallows the next one).  The
deframer takes one byte at a time, resynchronises on every 0x00, and reports COBS, length and CRC
errors; garbage, truncated, over-long and concatenated input is handled.  Its output (id, data)
goes to the same receiver as a CAN frame, which checks length, E2E CRC, range and sequence.

Mirrors the generated C deframer (``busr_serial_*``) decision for decision.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

from busr.protocol.spec import DLC

MAX_PACKET = 2 + DLC + 2  # decoded
MAX_ENCODED = MAX_PACKET + 1  # COBS adds one byte per 254
MAX_WIRE = MAX_ENCODED + 2  # with both delimiters

SER_NONE = 0  # byte consumed, no packet ended
SER_FRAME = 1  # a valid packet ended: (can_id, data)
SER_COBS = 2
SER_LENGTH = 3  # too short, or too long for the buffer
SER_CRC = 4
SER_NAMES = ("NONE", "FRAME", "COBS", "LENGTH", "CRC")


def crc16_ccitt(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE."""
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def cobs_encode(data: bytes) -> bytes:
    """COBS encoding (no delimiter)."""
    out = bytearray([0])
    code_at, code = 0, 1
    for b in data:
        if b == 0:
            out[code_at] = code
            code_at, code = len(out), 1
            out.append(0)
        else:
            out.append(b)
            code += 1
            if code == 0xFF:
                out[code_at] = code
                code_at, code = len(out), 1
                out.append(0)
    out[code_at] = code
    return bytes(out)


def cobs_decode(enc: bytes) -> bytes | None:
    """Strict COBS decoding; None if a group runs past the end or a byte is 0."""
    out = bytearray()
    i, n = 0, len(enc)
    while i < n:
        code = enc[i]
        if code == 0 or i + code > n:
            return None
        block = enc[i + 1 : i + code]
        if 0 in block:
            return None
        out += block
        i += code
        if i < n and code < 0xFF:
            out.append(0)
    return bytes(out)


def frame_packet(can_id: int, data: bytes) -> bytes:
    """The bytes to write for one frame: 0x00 + COBS(id, data, crc16) + 0x00."""
    if len(data) > DLC:
        raise ValueError(f"data: {len(data)} bytes, at most {DLC}")
    body = bytes((can_id & 0xFF, (can_id >> 8) & 0xFF)) + bytes(data)
    crc = crc16_ccitt(body)
    return b"\x00" + cobs_encode(body + bytes((crc & 0xFF, crc >> 8))) + b"\x00"


@dataclass
class Deframer:
    """Byte-at-a-time deframer (mirror of ``busr_serial_deframer_t``)."""

    buf: bytearray = field(default_factory=bytearray)
    overflow: int = 0
    count: list[int] = field(default_factory=lambda: [0] * len(SER_NAMES))  # per result except NONE
    can_id: int = 0
    data: bytes = b""

    def feed(self, byte: int) -> int:
        """One byte; on SER_FRAME the packet is in ``can_id`` and ``data``."""
        if byte != 0:
            if not self.overflow:
                if len(self.buf) == MAX_ENCODED:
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
        dec = cobs_decode(enc)
        if dec is None:
            return self._result(SER_COBS)
        if not 4 <= len(dec) <= MAX_PACKET:
            return self._result(SER_LENGTH)
        if crc16_ccitt(dec[:-2]) != dec[-2] | (dec[-1] << 8):
            return self._result(SER_CRC)
        self.can_id = dec[0] | (dec[1] << 8)
        self.data = dec[2:-2]
        return self._result(SER_FRAME)

    def _result(self, r: int) -> int:
        if self.count[r] < 0xFFFFFFFF:
            self.count[r] += 1
        return r

    def feed_all(self, stream: Iterable[int]) -> list[tuple[int, int, bytes]]:
        """(result, can_id, data) for every byte that ended a packet (NONE results left out)."""
        out = []
        for b in stream:
            r = self.feed(b)
            if r != SER_NONE:
                out.append((r, self.can_id, self.data) if r == SER_FRAME else (r, 0, b""))
        return out
