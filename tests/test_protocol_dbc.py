"""The exported DBC file: cantools decodes frames made by the generated C encoder to the same
physical values."""

from __future__ import annotations

import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from busr.cli.dispatch import main
from busr.protocol import codec, spec
from sil.protocol_c import c_encode


@pytest.fixture(scope="module")
def db(tmp_path_factory):
    path = tmp_path_factory.mktemp("dbc") / "busr.dbc"
    assert main(["protocol", "dbc", "--out", str(path)]) == 0
    return cantools.database.load_file(str(path))


def test_the_dbc_has_every_message_of_every_robot_with_the_spec_layout(db):
    assert len(db.messages) == len(spec.MESSAGES) * spec.MAX_ROBOT + 1  # + the broadcast e-stop
    for m in spec.MESSAGES:
        for robot in range(1, spec.MAX_ROBOT + 1):
            dm = db.get_message_by_frame_id(m.can_id(robot))
            assert dm.length == 8 and not dm.is_extended_frame
            for s in m.signals:
                ds = dm.get_signal_by_name(s.name)
                assert (ds.start, ds.length, ds.is_signed, ds.byte_order) == (
                    s.start,
                    s.length,
                    s.signed,
                    "little_endian",
                )
                assert (ds.scale, ds.offset) == (s.scale, s.offset)
                if s.role == spec.VALUE:
                    assert ds.minimum == pytest.approx(s.physical(s.raw_min))
                    assert ds.maximum == pytest.approx(s.physical(s.raw_max))
    assert db.get_message_by_frame_id(spec.ESTOP.can_id(0)).name == "ESTOP_ALL"


def _in_range(s: spec.Signal) -> st.SearchStrategy:
    if s.role == spec.VALUE:
        return st.floats(s.physical(s.raw_min), s.physical(s.raw_max))
    return st.integers(s.raw_min, s.raw_max)


@pytest.mark.parametrize("msg", spec.MESSAGES, ids=lambda m: m.name)
@settings(max_examples=200, deadline=None)
@given(data=st.data(), robot=st.integers(1, spec.MAX_ROBOT), counter=st.integers(0, 15))
def test_cantools_decodes_c_encoded_frames_to_the_same_physical_values(db, msg, data, robot, counter):
    values = data.draw(st.fixed_dictionaries({s.name: _in_range(s) for s in msg.values}))
    frame = c_encode(msg, values, robot, counter).data
    decoded = db.decode_message(msg.can_id(robot), frame, decode_choices=False)
    ours = codec.decode(msg, frame)
    assert decoded["counter"] == counter and decoded["crc"] == frame[0]
    for s in msg.values:
        assert abs(decoded[s.name] - values[s.name]) <= s.scale  # within one LSB of what was sent
        assert decoded[s.name] == pytest.approx(ours[s.name], rel=1e-12, abs=1e-12)


def test_cantools_encodes_what_the_receiver_accepts(db):
    """The other direction: a frame built with cantools from the DBC, plus the E2E CRC."""
    from busr.protocol.e2e import frame_crc
    from busr.protocol.receiver import ACCEPTED, Receiver, RxConfig

    rx = Receiver(RxConfig(4))
    for m, values in (
        (spec.THRUST, {"thrust_1": 1.5, "thrust_2": 0.0, "thrust_3": 3.8, "thrust_4": 2.25}),
        (spec.SERVO, {"servo_1": 0.5236, "servo_2": -0.5236, "servo_3": 0.0, "servo_4": 0.1}),
    ):
        data = bytearray(db.encode_message(m.can_id(4), {"crc": 0, "counter": 9, **values}))
        data[0] = frame_crc(m.can_id(4), data)
        assert rx.frame(0, m.can_id(4), bytes(data)) == ACCEPTED
    assert rx.output()[0] == pytest.approx([1.5, 0.0, 3.8, 2.25])
