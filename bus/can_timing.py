"""Frame times on a classic CAN bus: the bits a CAN 2.0A data frame takes on the wire with the
stuff bits its content really needs (ISO 11898-1: after five equal bits, from SOF to the end of
the CRC), its fixed tail and the 3-bit intermission.  Used for the bus-load figures
(benchmarks/auth_cost.py) and the bus model (bus.rx_model)."""

from __future__ import annotations

TAIL_BITS = 1 + 2 + 7  # CRC delimiter, ACK slot + delimiter, end of frame
IFS_BITS = 3  # intermission
WORST_FRAME_BITS = 135  # 8 data bytes, every possible stuff bit, intermission included
MIN_FRAME_BITS = 47  # 0 data bytes, no stuff bit, intermission included


def can_crc15(bits: list[int]) -> int:
    crc = 0
    for b in bits:
        top = ((crc >> 14) & 1) ^ b
        crc = (crc << 1) & 0x7FFF
        if top:
            crc ^= 0x4599
    return crc


def frame_bits(can_id: int, data: bytes) -> int:
    """Bits a classic CAN 2.0A data frame takes on the wire, with its real stuff bits and the
    3-bit intermission."""
    bits = [0]  # SOF
    bits += [(can_id >> (10 - i)) & 1 for i in range(11)] + [0, 0, 0]  # id, RTR, IDE, r0
    bits += [(len(data) >> (3 - i)) & 1 for i in range(4)]
    for byte in data:
        bits += [(byte >> (7 - i)) & 1 for i in range(8)]
    crc = can_crc15(bits)
    bits += [(crc >> (14 - i)) & 1 for i in range(15)]
    stuffed, run, last = 0, 0, None
    for b in bits:  # a stuff bit after five equal bits; it counts in the next run
        run = run + 1 if b == last else 1
        last = b
        if run == 5:
            stuffed += 1
            last, run = 1 - b, 1
    return len(bits) + stuffed + TAIL_BITS + IFS_BITS
