"""E2E protection of a command frame (AUTOSAR profile 1 style).

CRC-8 SAE J1850 (polynomial 0x1D, initial value 0xFF, final XOR 0xFF, no reflection; check value
of "123456789" = 0x4B) over the data id, two bytes little-endian, then bytes 1..7 of the frame;
the CRC sits in byte 0.  The data id is the frame's CAN id, so a frame addressed to another robot
or another message fails the check.  The alive counter is 4 bits; see ``counter_delta``.
"""

from __future__ import annotations

from busr.protocol.spec import COUNTER_MODULO

CRC8_POLY = 0x1D
CRC8_INIT = 0xFF
CRC8_XOR = 0xFF


def _table() -> tuple[int, ...]:
    out = []
    for byte in range(256):
        c = byte
        for _ in range(8):
            c = ((c << 1) ^ CRC8_POLY) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        out.append(c)
    return tuple(out)


CRC8_TABLE = _table()


def crc8(data: bytes, crc: int = CRC8_INIT) -> int:
    """CRC-8 SAE J1850 of ``data`` (without the final XOR when chaining: use ``crc8_final``)."""
    for byte in data:
        crc = CRC8_TABLE[crc ^ byte]
    return crc


def crc8_sae_j1850(data: bytes) -> int:
    """The complete CRC-8 SAE J1850 (with the final XOR)."""
    return crc8(data) ^ CRC8_XOR


def frame_crc(can_id: int, data: bytes) -> int:
    """The E2E CRC of an 8-byte frame: data id (CAN id, LE) + bytes 1..7."""
    return crc8(bytes((can_id & 0xFF, (can_id >> 8) & 0xFF)) + bytes(data[1:8])) ^ CRC8_XOR


def counter_delta(new: int, last: int) -> int:
    """(new - last) modulo the counter range: 0 repeated, 1 next, 2.. lost steps in between."""
    return (new - last) % COUNTER_MODULO
