"""The CRCs and COBS of the protocol, Python and generated C, bit for bit against two
well-kept libraries: ``crccheck`` (CRC-8 SAE J1850, CRC-16/CCITT-FALSE) and ``cobs``.

Random inputs from a fixed seed: lengths 0..600 (the COBS group boundaries 253..255 and 508..510
among them), zero-heavy and uniform bytes.  The Python side's COBS is the ``cobs`` package
itself; its CRCs stay table-driven loops of its own (``crccheck`` is 7-11x slower in the stream's
hot loop), so here ``crccheck`` is their oracle."""

from __future__ import annotations

import random

import pytest
from cobs import cobs
from crccheck.crc import Crc8SaeJ1850, Crc16CcittFalse

from busr.protocol.e2e import crc8_sae_j1850, frame_crc
from busr.protocol.serial import check_frame, cobs_decode, cobs_encode, crc16_ccitt, encode_frame
from sil.protocol_build import load
from sil.protocol_c import CFrameDeframer, c_encode_frame

SEED = 20260321
CASES = 3000


def _inputs(n: int = CASES) -> list[bytes]:
    rng = random.Random(SEED)
    lengths = [0, 1, 2, 253, 254, 255, 256, 508, 509, 510, 600]
    out = []
    for k in range(n):
        size = lengths[k] if k < len(lengths) else rng.choice([rng.randrange(0, 16), rng.randrange(0, 600)])
        zeros = rng.random() < 0.5
        out.append(bytes(0 if zeros and rng.random() < 0.3 else rng.randrange(256) for _ in range(size)))
    return out


INPUTS = _inputs()


def test_the_check_values() -> None:
    assert crc8_sae_j1850(b"123456789") == Crc8SaeJ1850.calc(b"123456789") == 0x4B
    assert crc16_ccitt(b"123456789") == Crc16CcittFalse.calc(b"123456789") == 0x29B1


def test_python_crcs_match_crccheck() -> None:
    for data in INPUTS:
        assert crc8_sae_j1850(data) == Crc8SaeJ1850.calc(data), data.hex()
        assert crc16_ccitt(data) == Crc16CcittFalse.calc(data), data.hex()


def test_python_cobs_round_trips_and_is_the_cobs_package() -> None:
    for data in INPUTS:
        enc = cobs_encode(data)
        assert enc == cobs.encode(data) and 0 not in enc
        assert cobs_decode(enc) == data


@pytest.fixture(scope="module")
def c_lib(host_compiler):
    return load()


def test_generated_c_crcs_match_crccheck(c_lib) -> None:
    ffi, lib = c_lib.ffi, c_lib.lib
    rng = random.Random(SEED + 1)
    for data in INPUTS:
        assert lib.busr_crc16_ccitt(ffi.from_buffer(data or b"\0"), len(data)) == Crc16CcittFalse.calc(data)
    for _ in range(CASES):
        can_id = rng.randrange(0x800)
        frame = bytes(rng.randrange(256) for _ in range(8))
        want = Crc8SaeJ1850.calc(bytes((can_id & 0xFF, can_id >> 8)) + frame[1:])
        assert lib.busr_e2e_crc(can_id, ffi.from_buffer(frame)) == want == frame_crc(can_id, frame)


def test_generated_c_framing_is_cobs_of_the_payload_and_its_crc(c_lib) -> None:
    """C encode = cobs.encode(payload + CRC-16 LE) + 0x00; the C deframer takes the library's
    frames back to the payload (every non-empty one); Python agrees with both."""
    for data in INPUTS:
        crc = Crc16CcittFalse.calc(data)
        wire = cobs.encode(data + bytes((crc & 0xFF, crc >> 8))) + b"\x00"
        assert c_encode_frame(data) == wire == encode_frame(data), data.hex()
        assert cobs.decode(wire[:-1])[:-2] == data
        if not data:
            continue  # a frame carries at least one byte besides its CRC (SER_LENGTH otherwise)
        assert check_frame(wire[:-1]) == (1, data)
        rx = CFrameDeframer(len(wire))
        results = [rx.feed(b) for b in wire]
        assert results[-1] == 1 and set(results[:-1]) <= {0} and rx.payload == data, data.hex()
