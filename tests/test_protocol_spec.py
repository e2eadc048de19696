"""The protocol spec is consistent: frames fit classic CAN, ranges and resolutions are as required."""

from __future__ import annotations

import math

from busr.protocol import e2e, serial, spec


def test_every_message_fits_one_classic_can_frame_without_overlap():
    for m in spec.MESSAGES:
        used = 0
        for s in m.signals:
            assert s.start >= 0 and s.start + s.length <= 64, (m.name, s.name)
            bits = s.mask << s.start
            assert used & bits == 0, f"{m.name}.{s.name} overlaps another signal"
            used |= bits


def test_every_frame_is_e2e_protected_crc_in_byte_0_counter_in_bits_8_to_11():
    for m in spec.MESSAGES:
        crc, counter = m.signal("crc"), m.signal("counter")
        assert (crc.start, crc.length, crc.role) == (0, 8, spec.CRC)
        assert (counter.start, counter.length, counter.role) == (8, 4, spec.COUNTER)


def test_thrust_and_angle_ranges_and_at_least_12_bits_of_resolution():
    for s in spec.THRUST.values:
        assert s.physical(s.raw_min) == 0.0
        assert math.isclose(s.physical(s.raw_max), 3.8)
        assert s.range_bits >= 12
        assert s.field_max > s.raw_max  # codes above the range exist, so the receiver can reject them
    for s in spec.SERVO.values:
        lsb = s.scale
        assert -math.pi / 6 - lsb < s.physical(s.raw_min) <= -math.pi / 6  # +-pi/6 within one LSB
        assert math.pi / 6 <= s.physical(s.raw_max) < math.pi / 6 + lsb
        assert s.range_bits >= 12
        assert s.field_max > s.raw_max and s.field_min < s.raw_min


def test_ids_are_unique_and_the_emergency_stop_has_the_highest_priority():
    ids = [m.can_id(r) for m in spec.MESSAGES for r in range(spec.MAX_ROBOT + 1)]
    assert len(ids) == len(set(ids))
    assert all(i <= 0x7FF for i in ids)  # 11-bit standard ids
    top = max(spec.ESTOP.can_id(r) for r in range(spec.MAX_ROBOT + 1))
    others = [m.can_id(r) for m in spec.MESSAGES if m is not spec.ESTOP for r in range(spec.MAX_ROBOT + 1)]
    assert top < min(others)  # lowest id wins arbitration
    for can_id in ids:
        m, r = spec.message_for_id(can_id)
        assert m.can_id(r) == can_id


def test_enumerations_are_contiguous_so_the_range_check_is_exact():
    for m in spec.MESSAGES:
        for s in m.signals:
            if s.role == spec.ENUM:
                assert sorted(s.choices) == list(range(min(s.choices), max(s.choices) + 1))


def test_crc_check_values():
    assert e2e.crc8_sae_j1850(b"123456789") == 0x4B  # CRC-8/SAE-J1850
    assert serial.crc16_ccitt(b"123456789") == 0x29B1  # CRC-16/CCITT-FALSE
