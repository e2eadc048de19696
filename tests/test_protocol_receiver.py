"""The firmware-side receiver: C and Python take the same decision for every frame, and both reject
(and count) corrupted, stale, replayed, truncated, out-of-range and mismatched frames; silence
zeroes the thrust within the timeout; an emergency stop latches until an explicit reset."""

from __future__ import annotations

import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from busr.protocol import codec, spec
from busr.protocol.e2e import frame_crc
from busr.protocol.receiver import (
    ACCEPTED,
    IGNORED,
    REJ_CRC,
    REJ_LENGTH,
    REJ_PAIR,
    REJ_RANGE,
    REJ_REPEATED,
    REJ_STALE,
    RESULT_NAMES,
    U32,
    Receiver,
    RxConfig,
)
from sil.protocol_c import CReceiver

ROBOT = 2
H = spec.CONTROL_PERIOD_US


class Both:
    """The Python reference and the generated C receiver in lockstep: every decision, output and
    state field must be equal after every call."""

    def __init__(self, cfg: RxConfig | None = None) -> None:
        cfg = cfg or RxConfig(ROBOT)
        self.py = Receiver(cfg)
        self.c = CReceiver(cfg)

    def frame(self, now: int, can_id: int, data: bytes) -> int:
        r = self.py.frame(now, can_id, data)
        assert self.c.frame(now, can_id, data) == r, f"C and Python disagree on {can_id:03X} {data.hex()}"
        self._same()
        return r

    def poll(self, now: int) -> int:
        live = self.py.poll(now)
        assert self.c.poll(now) == live
        self._same()
        return live

    def status(self) -> dict:
        data = self.py.status()
        assert self.c.status() == data
        self._same()
        assert codec.crc_ok(spec.STATUS, self.py.cfg.robot, data)
        return codec.decode(spec.STATUS, data)

    def output(self) -> tuple[list[float], list[float]]:
        out = self.py.output()
        assert self.c.output() == out
        return out

    def _same(self) -> None:
        assert self.c.state == self.py.state

    @property
    def state(self):
        return self.py.state


def raw_frame(msg: spec.Message, robot: int, counter: int, raw: dict[str, int], crc: bool = True) -> bytes:
    """A frame from raw codes (so out-of-range codes can carry a valid CRC)."""
    data = bytearray(codec.pack(msg, {"counter": counter, **raw}))
    if crc:
        data[0] = frame_crc(msg.can_id(robot), data)
    return bytes(data)


def thrust(counter: int, f=(1.0, 2.0, 0.5, 3.8), robot: int = ROBOT) -> tuple[int, bytes]:
    d = codec.encode(
        spec.THRUST,
        dict(zip(("thrust_1", "thrust_2", "thrust_3", "thrust_4"), f, strict=True)),
        robot,
        counter,
    )
    return spec.THRUST.can_id(robot), d.data


def servo(counter: int, chi=(0.1, -0.2, 0.3, -0.5), robot: int = ROBOT) -> tuple[int, bytes]:
    d = codec.encode(
        spec.SERVO, dict(zip(("servo_1", "servo_2", "servo_3", "servo_4"), chi, strict=True)), robot, counter
    )
    return spec.SERVO.can_id(robot), d.data


def estop(action: int, robot: int = ROBOT, counter: int = 0) -> tuple[int, bytes]:
    return spec.ESTOP.can_id(robot), codec.encode(spec.ESTOP, {"action": action}, robot, counter).data


def send_pair(rx: Both, now: int, counter: int, f=(1.0, 2.0, 0.5, 3.8), chi=(0.1, -0.2, 0.3, -0.5)) -> None:
    assert rx.frame(now, *thrust(counter, f)) == ACCEPTED
    assert rx.frame(now, *servo(counter, chi)) == ACCEPTED


def flip(data: bytes, bit: int) -> bytes:
    b = bytearray(data)
    b[bit // 8] ^= 1 << (bit % 8)
    return bytes(b)


# ------------------------------------------------------------------------ equivalence under random input

FRAME_KINDS = (
    "pair",
    "thrust",
    "servo",
    "stop",
    "reset",
    "broadcast",
    "foreign",
    "raw",
    "replay",
    "poll",
    "status",
)


@st.composite
def operations(draw):
    kind = draw(st.sampled_from(FRAME_KINDS))
    dt = draw(
        st.sampled_from([0, H, H, H, 2 * H, 5 * H - 1, 5 * H, 5 * H + 1, 13 * H]) | st.integers(0, 2**32 - 1)
    )
    dc = draw(st.sampled_from([0, 1, 1, 1, 2, 3, 4, 8, 15]))
    in_range = draw(st.booleans() | st.just(True))
    raws = {}
    for msg in (spec.THRUST, spec.SERVO):
        for s in msg.values:
            lo, hi = (s.raw_min, s.raw_max) if in_range else (s.field_min, s.field_max)
            raws[s.name] = draw(st.integers(lo, hi))
    bit = draw(st.integers(0, 63)) if draw(st.integers(0, 7)) == 0 else None  # corrupt 1 op in 8
    length = draw(st.integers(0, 9)) if draw(st.integers(0, 7)) == 0 else None
    blob = draw(st.binary(min_size=0, max_size=10))
    raw_id = draw(st.sampled_from([0x100 + ROBOT, 0x110 + ROBOT, 0x010, 0x010 + ROBOT, 0x700 + ROBOT, 0x7FF]))
    return kind, dt, dc, raws, bit, length, blob, raw_id


def _mangle(data: bytes, bit: int | None, length: int | None, blob: bytes) -> bytes:
    if bit is not None and bit < 8 * len(data):
        data = flip(data, bit)
    if length is not None:
        data = (data + blob)[:length]
    return data


@settings(max_examples=300, deadline=None)
@given(
    ops=st.lists(operations(), min_size=1, max_size=60),
    start=st.integers(0, 2**32 - 1),
    max_delta=st.integers(1, 15),
    timeout=st.sampled_from([H, 5 * H, 2**32 - 1]) | st.integers(1, 10**6),
)
def test_c_receiver_decisions_equal_python_on_random_sequences(ops, start, max_delta, timeout):
    rx = Both(RxConfig(ROBOT, timeout, max_delta))
    now, counter, last = start, 0, []
    for kind, dt, dc, raws, bit, length, blob, raw_id in ops:
        now = (now + dt) & 0xFFFFFFFF
        counter = (counter + dc) % 16
        t_raw = {k: v for k, v in raws.items() if k.startswith("thrust")}
        s_raw = {k: v for k, v in raws.items() if k.startswith("servo")}
        frames = []
        if kind in ("pair", "thrust"):
            frames.append((spec.THRUST.can_id(ROBOT), raw_frame(spec.THRUST, ROBOT, counter, t_raw)))
        if kind in ("pair", "servo"):
            frames.append((spec.SERVO.can_id(ROBOT), raw_frame(spec.SERVO, ROBOT, counter, s_raw)))
        if kind in ("stop", "reset", "broadcast"):
            robot = 0 if kind == "broadcast" else ROBOT
            action = spec.ESTOP_RESET if kind == "reset" else spec.ESTOP_STOP
            frames.append(estop(action, robot, counter))
        if kind == "foreign":
            frames.append(thrust(counter, robot=ROBOT % spec.MAX_ROBOT + 1))
        if kind == "raw":
            frames.append((raw_id, blob))
        if kind == "replay":
            frames = last
        last = frames or last
        for can_id, data in frames:
            rx.frame(now, can_id, _mangle(data, bit, length, blob))
        if kind == "poll":
            rx.poll(now)
        if kind == "status":
            rx.status()
        rx.output()


@pytest.mark.slow
def test_c_and_python_agree_on_100k_seeded_plain_mode_calls():
    """Seeded random traffic in plain mode (pairs with random in- and out-of-range codes, lone thrust
    and servo frames, counter jumps of 0..15, STOP/RESET with any counter, broadcast stops, foreign
    and junk frames, corrupted bits and lengths, replays of any earlier frame, time steps up to the
    32-bit wrap, polls, status frames) on varied configurations: C and Python equal after every call."""
    rng = random.Random(2024)
    calls = 0
    while calls < 100_000:
        timeout = rng.choice((H, 5 * H, 13 * H, 2**32 - 1, rng.randint(1, 10**6)))
        rx = Both(RxConfig(ROBOT, timeout, rng.randint(1, 15)))
        now, counter, history = rng.getrandbits(32), rng.randrange(16), []
        for _ in range(rng.randint(50, 400)):
            now = (
                now + rng.choice((0, 1, H, H, H, 2 * H, 5 * H - 1, 5 * H, 5 * H + 1, rng.getrandbits(32)))
            ) & U32
            counter = (counter + rng.choice((0, 1, 1, 1, 1, 2, 3, rng.randrange(16)))) % 16
            raws = {
                s.name: rng.randint(s.raw_min, s.raw_max)
                if rng.random() < 0.95
                else rng.randint(s.field_min, s.field_max)
                for msg in (spec.THRUST, spec.SERVO)
                for s in msg.values
            }
            kind = rng.random()
            if kind < 0.5:
                frames = [
                    (
                        spec.THRUST.can_id(ROBOT),
                        raw_frame(
                            spec.THRUST,
                            ROBOT,
                            counter,
                            {k: v for k, v in raws.items() if k.startswith("thrust")},
                        ),
                    ),
                    (
                        spec.SERVO.can_id(ROBOT),
                        raw_frame(
                            spec.SERVO,
                            ROBOT,
                            counter,
                            {k: v for k, v in raws.items() if k.startswith("servo")},
                        ),
                    ),
                ]
                frames = frames[: rng.choice((2, 2, 2, 1))] if rng.random() < 0.9 else frames[1:]
            elif kind < 0.6 and history:
                frames = [rng.choice(history) for _ in range(rng.randint(1, 3))]
            elif kind < 0.7:
                action = rng.choice((spec.ESTOP_STOP, spec.ESTOP_RESET, spec.ESTOP_RESET))
                frames = [
                    estop(action, rng.choice((ROBOT, ROBOT, 0)), rng.choice((counter, rng.randrange(16))))
                ]
            elif kind < 0.75:
                frames = [
                    (
                        rng.choice((0x100 + ROBOT, 0x110 + ROBOT, 0x010, 0x7FF)),
                        rng.randbytes(rng.randint(0, 9)),
                    )
                ]
            elif kind < 0.8:
                frames = [thrust(counter, robot=ROBOT % spec.MAX_ROBOT + 1)]
            else:
                frames = []
            for can_id, data in frames:
                if rng.random() < 0.05:
                    data = flip(data, rng.randrange(8 * len(data))) if data else data
                if rng.random() < 0.03:
                    data = (data + rng.randbytes(2))[: rng.randint(0, 9)]
                rx.frame(now, can_id, data)
                calls += 1
            history = (history + frames)[-100:]
            if rng.random() < 0.3:
                rx.poll(now)
                calls += 1
            if rng.random() < 0.1:
                rx.status()
                calls += 1
            rx.output()
    assert calls >= 100_000


@pytest.mark.parametrize("kind", ["thrust", "servo", "estop", "broadcast"])
def test_every_single_bit_flip_of_a_valid_frame_is_rejected_by_both(kind):
    frames = {
        "thrust": thrust(3),
        "servo": servo(3),
        "estop": estop(spec.ESTOP_STOP),
        "broadcast": estop(spec.ESTOP_STOP, robot=0),
    }
    can_id, good = frames[kind]
    rx = Both()
    if kind == "servo":
        assert rx.frame(0, *thrust(3)) == ACCEPTED  # the servo frame has its thrust half waiting
    for bit in range(64):
        assert rx.frame(0, can_id, flip(good, bit)) == REJ_CRC, f"bit {bit}"
    assert rx.state.count[REJ_CRC] == 64
    assert rx.frame(0, can_id, good) == ACCEPTED  # the flips left the receiver undisturbed


@settings(max_examples=400, deadline=None)
@given(
    junk=st.lists(
        st.tuples(
            st.sampled_from([0x100 + ROBOT, 0x110 + ROBOT, 0x010 + ROBOT, 0x010, 0x700 + ROBOT, 0x101, 0x0]),
            st.binary(min_size=8, max_size=8) | st.binary(min_size=0, max_size=12),
            st.booleans(),
        ),
        min_size=1,
        max_size=30,
    )
)
def test_c_receiver_decisions_equal_python_on_random_byte_strings(junk):
    rx = Both()
    for k, (can_id, data, fix_crc) in enumerate(junk):
        if fix_crc and len(data) == 8:  # valid CRC on random content: reaches the range/sequence checks
            data = bytes([frame_crc(can_id, data)]) + data[1:]
        rx.frame(k * H, can_id, data)
        rx.output()


# ------------------------------------------------------------------------------------- fault tests


def test_valid_pairs_drive_the_output_with_the_quantised_values():
    rx = Both()
    assert rx.output() == ([0.0] * 4, [0.0] * 4)  # nothing before the first pair
    send_pair(rx, 0, 7, f=(1.00012, 2.0, 0.5, 3.8), chi=(0.10007, -0.2, 0.3, -0.5))
    f, chi = rx.output()
    assert f == pytest.approx([1.0, 2.0, 0.5, 3.8], abs=1e-12)
    assert chi == pytest.approx([0.1, -0.2, 0.3, -0.5], abs=1e-12)
    assert rx.state.wd_state == spec.WD_ACTIVE and rx.state.applied == 1


def test_corrupted_frames_are_rejected_and_counted_and_change_nothing():
    rx = Both()
    send_pair(rx, 0, 1)
    before = rx.output()
    can_id, data = thrust(2, f=(0.0, 0.0, 0.0, 0.0))
    assert rx.frame(H, can_id, flip(data, 30)) == REJ_CRC
    assert rx.frame(H, can_id, bytes([data[0] ^ 0xFF]) + data[1:]) == REJ_CRC
    assert rx.output() == before
    status = rx.status()
    assert status["rej_crc"] == 2 and status["fault"] & spec.FAULT_REJECTED


def test_replayed_and_stale_frames_are_rejected():
    rx = Both()
    send_pair(rx, 0, 5)
    assert rx.frame(H, *thrust(5)) == REJ_REPEATED  # the same step again
    assert rx.frame(H, *servo(5)) == REJ_REPEATED
    assert rx.frame(H, *thrust(2)) == REJ_STALE  # an older step (counter 3 behind)
    assert rx.frame(H, *thrust(5 + spec.DEFAULT_MAX_DELTA + 1)) == REJ_STALE  # too far ahead
    send_pair(rx, H, 6)
    send_pair(rx, 2 * H, 6 + spec.DEFAULT_MAX_DELTA)  # up to max_delta - 1 lost steps are fine
    assert rx.status()["rej_counter"] == 4


def test_truncated_and_overlong_frames_are_rejected():
    rx = Both()
    can_id, data = thrust(0)
    for n in range(8):
        assert rx.frame(0, can_id, data[:n]) == REJ_LENGTH
    assert rx.frame(0, can_id, data + b"\0") == REJ_LENGTH
    assert rx.status()["rej_length"] == 9


def test_out_of_range_values_with_a_valid_crc_are_rejected():
    rx = Both()
    ok_t = {f"thrust_{i}": 100 for i in range(1, 5)}
    ok_s = {f"servo_{i}": 0 for i in range(1, 5)}
    bad = [
        (spec.THRUST, {**ok_t, "thrust_3": spec.THRUST.values[0].raw_max + 1}),  # 3.8005 N
        (spec.THRUST, {**ok_t, "thrust_1": spec.THRUST.values[0].field_max}),
        (spec.SERVO, {**ok_s, "servo_2": spec.SERVO.values[0].raw_min - 1}),  # beyond -pi/6
        (spec.SERVO, {**ok_s, "servo_4": spec.SERVO.values[0].raw_max + 1}),
        (spec.ESTOP, {"action": 3}),
        (spec.ESTOP, {"action": 0}),
    ]
    for msg, raw in bad:
        assert rx.frame(0, msg.can_id(ROBOT), raw_frame(msg, ROBOT, 1, raw)) == REJ_RANGE, raw
    reserved = bytearray(raw_frame(spec.SYNC, ROBOT, 1, {}))  # AUTH_SYNC bits 12..15 are reserved
    reserved[1] |= 0x80
    reserved[0] = frame_crc(spec.SYNC.can_id(ROBOT), reserved)
    keyed = Both(RxConfig(ROBOT, key=bytes(16)))
    assert keyed.frame(0, spec.SYNC.can_id(ROBOT), bytes(reserved)) == REJ_RANGE  # reserved bits set
    assert rx.status()["rej_range"] == 6
    assert rx.state.estop == 0


def test_a_mismatched_pair_is_rejected_and_never_mixes_two_steps():
    rx = Both()
    send_pair(rx, 0, 1, f=(1.0, 1.0, 1.0, 1.0), chi=(0.0, 0.0, 0.0, 0.0))
    assert rx.frame(H, *thrust(2, f=(2.0, 2.0, 2.0, 2.0))) == ACCEPTED  # step 2 opens
    assert rx.frame(H, *servo(3, chi=(0.5, 0.5, 0.5, 0.5))) == REJ_PAIR  # servo of another step
    assert rx.output() == ([1.0] * 4, [0.0] * 4)  # still step 1, whole
    assert rx.frame(H, *servo(2, chi=(0.2, 0.2, 0.2, 0.2))) == ACCEPTED  # step 2's own servo
    assert rx.output() == ([2.0] * 4, [pytest.approx(0.2)] * 4)
    assert rx.frame(2 * H, *servo(9)) == REJ_PAIR  # a servo frame with no thrust frame
    assert rx.status()["rej_pair"] == 2


def test_a_thrust_frame_whose_servo_frame_is_lost_is_dropped_not_applied():
    rx = Both()
    send_pair(rx, 0, 1)
    assert rx.frame(H, *thrust(2, f=(0.0, 0.0, 0.0, 0.0))) == ACCEPTED  # its servo frame never comes
    send_pair(rx, 2 * H, 3, f=(3.0, 3.0, 3.0, 3.0))
    assert rx.output()[0] == [3.0] * 4
    assert rx.state.dropped == 1 and rx.status()["fault"] & spec.FAULT_DROPPED


@pytest.mark.parametrize("periods", [1, 2, 5])
def test_silence_zeroes_the_thrust_within_the_timeout(periods):
    rx = Both(RxConfig(ROBOT, timeout_us=periods * H))
    send_pair(rx, 10 * H, 4)
    for k in range(periods):
        assert rx.poll((10 + k) * H) == 1 and rx.output()[0] != [0.0] * 4
    assert rx.poll((10 + periods) * H) == 0  # exactly at the timeout
    assert rx.output() == ([0.0] * 4, [0.0] * 4)
    st_ = rx.status()
    assert st_["wd_state"] == spec.WD_EXPIRED and st_["fault"] & spec.FAULT_TIMEOUT
    assert rx.state.timeouts == 1
    send_pair(rx, 40 * H, 11)  # a new sender resynchronises: any counter after a timeout
    assert rx.poll(40 * H) == 1


def test_the_default_watchdog_is_five_control_periods():
    rx = Both()
    send_pair(rx, 0, 0)
    assert rx.poll(5 * H - 1) == 1
    assert rx.poll(5 * H) == 0


def test_an_emergency_stop_latches_until_an_explicit_reset():
    rx = Both()
    send_pair(rx, 0, 0)
    assert rx.frame(H, *estop(spec.ESTOP_STOP)) == ACCEPTED
    assert rx.output() == ([0.0] * 4, [0.0] * 4)
    for k in range(1, 20):  # commands keep coming and are valid, the thrust stays zero
        send_pair(rx, k * H, k % 16)
        assert rx.poll(k * H) == 0 and rx.output()[0] == [0.0] * 4
    assert rx.frame(20 * H, *estop(spec.ESTOP_STOP)) == ACCEPTED  # a repeated stop still stops
    assert rx.status()["fault"] & spec.FAULT_ESTOP
    assert rx.frame(21 * H, *estop(spec.ESTOP_RESET, counter=1)) == ACCEPTED
    assert rx.output()[0] == [0.0] * 4 and rx.state.wd_state == spec.WD_WAITING  # re-armed, not yet live
    send_pair(rx, 22 * H, 9)
    assert rx.poll(22 * H) == 1 and rx.output()[0] == [1.0, 2.0, 0.5, pytest.approx(3.8)]
    assert not rx.status()["fault"] & spec.FAULT_ESTOP


def test_the_broadcast_emergency_stop_stops_every_robot_and_others_frames_are_ignored():
    nodes = {r: Both(RxConfig(r)) for r in (1, 2, 3)}
    for r, rx in nodes.items():
        assert rx.frame(0, *thrust(0, robot=r)) == ACCEPTED
        assert rx.frame(0, *servo(0, robot=r)) == ACCEPTED
        other = r % 3 + 1
        assert rx.frame(0, *thrust(1, robot=other)) == IGNORED  # not addressed to it: not a reject
        assert rx.state.count[IGNORED] == 1 and rx.status()["fault"] == 0
    for rx in nodes.values():
        assert rx.frame(H, *estop(spec.ESTOP_STOP, robot=0)) == ACCEPTED
        assert rx.output()[0] == [0.0] * 4


def test_reject_counters_in_the_status_frame_saturate_at_255():
    rx = Both()
    can_id, data = thrust(0)
    for k in range(300):
        rx.frame(k, can_id, flip(data, k % 64))
    assert rx.state.count[REJ_CRC] == 300
    assert rx.status()["rej_crc"] == 255


def test_result_names_match_the_c_enum():
    lib = CReceiver(RxConfig(1)).lib
    for i, name in enumerate(RESULT_NAMES):
        assert getattr(lib, f"BUSR_RX_{name}") == i


# ------------------------------------------------------------------ e-stop: RESET counter vs the STOP's


def test_a_late_duplicate_of_an_earlier_reset_does_not_release_a_newer_stop():
    rx = Both()
    send_pair(rx, 0, 0)
    assert rx.frame(H, *estop(spec.ESTOP_STOP, counter=5)) == ACCEPTED  # latches
    assert rx.state.estop == 1 and rx.state.stop_counter == 5
    assert rx.frame(2 * H, *estop(spec.ESTOP_RESET, counter=6)) == ACCEPTED  # releases
    assert rx.state.estop == 0
    assert rx.frame(3 * H, *estop(spec.ESTOP_STOP, counter=7)) == ACCEPTED  # a new stop latches
    assert rx.state.estop == 1 and rx.state.stop_counter == 7
    before = rx.state.count[REJ_STALE]
    assert rx.frame(4 * H, *estop(spec.ESTOP_RESET, counter=6)) == REJ_STALE  # the late copy: d = 15
    assert rx.state.estop == 1 and rx.state.stop_counter == 7  # still latched, record unchanged
    assert rx.state.count[REJ_STALE] == before + 1
    send_pair(rx, 5 * H, 1)  # valid commands keep the thrust zero while latched
    assert rx.poll(5 * H) == 0 and rx.output() == ([0.0] * 4, [0.0] * 4)
    status = rx.status()
    assert status["fault"] & spec.FAULT_ESTOP and status["fault"] & spec.FAULT_REJECTED
    assert status["rej_counter"] == 1
    assert rx.frame(6 * H, *estop(spec.ESTOP_RESET, counter=8)) == ACCEPTED  # a fresh RESET releases
    assert rx.state.estop == 0 and rx.state.wd_state == spec.WD_WAITING
    send_pair(rx, 7 * H, 2)
    assert rx.poll(7 * H) == 1 and rx.output()[0] == [1.0, 2.0, 0.5, pytest.approx(3.8)]


def test_a_reset_when_not_latched_is_refused_and_changes_nothing_else():
    rx = Both()
    send_pair(rx, 0, 0)
    assert rx.frame(H, *estop(spec.ESTOP_RESET, counter=1)) == REJ_REPEATED  # never stopped
    assert rx.poll(H) == 1 and rx.state.applied == 1  # the output stays live
    assert rx.frame(2 * H, *estop(spec.ESTOP_STOP, counter=3)) == ACCEPTED
    assert rx.frame(2 * H, *estop(spec.ESTOP_RESET, counter=4)) == ACCEPTED
    assert rx.frame(2 * H, *estop(spec.ESTOP_RESET, counter=4)) == REJ_REPEATED  # its duplicate
    assert rx.state.estop == 0 and rx.state.stop_counter == 3
    assert rx.state.count[REJ_REPEATED] == 2


@pytest.mark.parametrize("max_delta", [1, spec.DEFAULT_MAX_DELTA, 15])
@pytest.mark.parametrize("stop_counter", [0, 7, 15])
def test_a_reset_releases_exactly_for_a_counter_1_to_max_delta_after_the_stops(max_delta, stop_counter):
    for d in range(16):
        rx = Both(RxConfig(ROBOT, max_delta=max_delta))
        assert rx.frame(0, *estop(spec.ESTOP_STOP, counter=stop_counter)) == ACCEPTED
        r = rx.frame(H, *estop(spec.ESTOP_RESET, counter=(stop_counter + d) % 16))
        if 1 <= d <= max_delta:
            assert r == ACCEPTED and rx.state.estop == 0, d
        else:
            assert r == (REJ_REPEATED if d == 0 else REJ_STALE), d
            assert rx.state.estop == 1 and rx.state.stop_counter == stop_counter, d


@pytest.mark.parametrize("latched_with", [None, 0, 5, 15])
def test_a_stop_always_stops_whatever_its_counter_and_refreshes_the_record(latched_with):
    for c in range(16):
        rx = Both()
        send_pair(rx, 0, 0)
        if latched_with is not None:
            assert rx.frame(0, *estop(spec.ESTOP_STOP, counter=latched_with)) == ACCEPTED
        assert rx.frame(H, *estop(spec.ESTOP_STOP, counter=c)) == ACCEPTED  # also a repeat (c equal)
        assert rx.state.estop == 1 and rx.state.stop_counter == c
        assert rx.frame(H, *estop(spec.ESTOP_STOP, robot=0, counter=c)) == ACCEPTED  # broadcast, same c
        assert rx.poll(H) == 0 and rx.output() == ([0.0] * 4, [0.0] * 4)
        if latched_with is not None:  # the refreshed record decides, not the first STOP's counter
            old_next = (latched_with + 1) % 16
            if not 1 <= (old_next - c) % 16 <= spec.DEFAULT_MAX_DELTA:
                assert rx.frame(H, *estop(spec.ESTOP_RESET, counter=old_next)) in (REJ_REPEATED, REJ_STALE)
                assert rx.state.estop == 1
        assert rx.frame(H, *estop(spec.ESTOP_RESET, counter=(c + 1) % 16)) == ACCEPTED
        assert rx.state.estop == 0


def test_the_broadcast_and_own_estop_ids_share_the_stop_counter():
    rx = Both()
    assert rx.frame(0, *estop(spec.ESTOP_STOP, robot=0, counter=9)) == ACCEPTED  # broadcast STOP
    assert rx.frame(H, *estop(spec.ESTOP_RESET, counter=9)) == REJ_REPEATED  # own id, same counter
    assert rx.frame(H, *estop(spec.ESTOP_RESET, robot=0, counter=2)) == REJ_STALE
    assert rx.frame(H, *estop(spec.ESTOP_RESET, counter=10)) == ACCEPTED
    assert rx.state.estop == 0


ESTOP_OPS = st.lists(
    st.tuples(
        st.sampled_from([spec.ESTOP_STOP, spec.ESTOP_RESET]),
        st.sampled_from([0, ROBOT]),
        st.integers(0, 15),
        st.booleans(),  # replay one of the frames sent before instead
        st.integers(0, 200),
    ),
    min_size=1,
    max_size=40,
)


@settings(max_examples=300, deadline=None)
@given(ops=ESTOP_OPS, max_delta=st.integers(1, 15))
def test_estop_sequences_with_replays_equal_python_and_c_and_follow_the_counter_rule(ops, max_delta):
    """Random STOP/RESET traffic with duplicates and replays: C equals Python, and the latch only
    ever opens on a RESET with a counter 1..max_delta after the recorded STOP counter."""
    rx = Both(RxConfig(ROBOT, max_delta=max_delta))
    sent: list[tuple[int, bytes]] = []
    for k, (action, robot, counter, replay, pick) in enumerate(ops):
        frame = sent[pick % len(sent)] if replay and sent else estop(action, robot, counter)
        sent.append(frame)
        was, recorded = rx.state.estop, rx.state.stop_counter
        r = rx.frame(k * H, *frame)
        c, act = frame[1][1] & 0xF, frame[1][1] >> 4
        if act == spec.ESTOP_STOP:
            assert r == ACCEPTED and rx.state.estop == 1 and rx.state.stop_counter == c
        else:
            d = (c - recorded) % 16
            opens = bool(was) and 1 <= d <= max_delta
            assert r == (ACCEPTED if opens else REJ_STALE if was and d > max_delta else REJ_REPEATED)
            assert rx.state.estop == (0 if opens else was) and rx.state.stop_counter == recorded
