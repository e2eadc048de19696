"""Authenticated commands: AES-128-CMAC against NIST SP 800-38B and the cryptography package, the
generated C against Python, and the receiver's authenticated mode (replay, forgery, e-stop,
resynchronisation) with C and Python in lockstep."""

from __future__ import annotations

import os
import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_protocol_receiver import ROBOT, Both, estop, flip, servo, thrust

from busr.protocol import codec, secoc, spec
from busr.protocol.e2e import frame_crc
from busr.protocol.receiver import (
    ACCEPTED,
    IGNORED,
    REJ_CRC,
    REJ_DELAYED,
    REJ_FRESH,
    REJ_MAC,
    REJ_NOAUTH,
    RxConfig,
)
from busr.protocol.report import Report, ReportCheck
from sil.protocol_c import c_aes128, c_auth_sign, c_cmac, c_key

H = spec.CONTROL_PERIOD_US
NIST_KEY = bytes.fromhex("2b7e151628aed2a6abf7158809cf4f3c")
NIST_M = bytes.fromhex(
    "6bc1bee22e409f96e93d7e117393172aae2d8a571e03ac9c9eb76fac45af8e51"
    "30c81c46a35ce411e5fbc1191a0a52eff69f2445df4f9b17ad2b417be66c3710"
)
NIST = [  # SP 800-38B, Appendix D.1 (AES-128): message length in bytes -> tag
    (0, "bb1d6929e95937287fa37d129b756746"),
    (16, "070a16b46b4d4144f79bdd9dd04a287c"),
    (40, "dfa66747de9ae63030ca32611497c827"),
    (64, "51f0bebf7e3b9d92fc49741779363cfe"),
]
KEY = bytes(range(16))
OTHER = bytes(range(1, 17))


@pytest.mark.parametrize("n, tag", NIST)
def test_cmac_equals_the_nist_sp800_38b_aes128_examples_in_python_and_c(n, tag):
    assert secoc.aes_cmac(NIST_KEY, NIST_M[:n]).hex() == tag
    assert c_cmac(NIST_KEY, NIST_M[:n]).hex() == tag


def test_c_aes_and_the_cmac_subkeys_equal_the_nist_values():
    assert c_aes128(NIST_KEY, bytes(16)).hex() == "7df76b0c1ab899b33e42f047b91b546f"  # L = AES(K, 0)
    k = c_key(NIST_KEY)
    assert bytes(k.k1).hex() == "fbeed618357133667c85e08f7236a8de"
    assert bytes(k.k2).hex() == "f7ddac306ae266ccf90bc11ee46d513b"
    fips197 = bytes.fromhex("000102030405060708090a0b0c0d0e0f")  # FIPS 197 Appendix C.1
    plain = bytes.fromhex("00112233445566778899aabbccddeeff")
    assert c_aes128(fips197, plain).hex() == "69c4e0d86a7b0430d8cdb78070b4c55a"


@settings(max_examples=400, deadline=None)
@given(key=st.binary(min_size=16, max_size=16), msg=st.binary(max_size=80))
def test_c_cmac_equals_the_cryptography_package_on_random_messages(key, msg):
    assert c_cmac(key, msg) == secoc.aes_cmac(key, msg)


@settings(max_examples=200, deadline=None)
@given(
    key=st.binary(min_size=16, max_size=16),
    nonce=st.integers(0, 2**32 - 1),
    fv=st.integers(1, 2**32 - 1),
    t=st.binary(min_size=8, max_size=8),
    s=st.binary(min_size=8, max_size=8),
    robot=st.integers(1, spec.MAX_ROBOT),
)
def test_c_signs_auth_frames_like_python(key, nonce, fv, t, s, robot):
    assert c_auth_sign(key, robot, nonce, fv, t, s) == secoc.auth_frame(key, robot, nonce, fv, t, s)


# ------------------------------------------------------------------------ the receiver, authenticated


class TimedHost:
    """A HostSession whose messages are sent one control period after the node's last call (the
    host time of ``Node.send``'s default)."""

    def __init__(self, session: secoc.HostSession, node: Node) -> None:
        self.s, self.node = session, node

    def __getattr__(self, name: str):
        return getattr(self.s, name)

    def at(self) -> float:
        return (self.node.t_us + H) / 1e6

    def counter_of_next(self) -> int:
        return self.s.counter_of_next(self.at())

    def auth(self, t: bytes, s: bytes) -> bytes:
        return self.s.auth(t, s, self.at())

    def reset(self) -> bytes:
        return self.s.reset(self.at())


class Node(Both):
    """C and Python receivers in authenticated mode, and a host session speaking to them (its
    clock anchored to the node's tick, as by a believed status report)."""

    def __init__(self, key: bytes = KEY, host_key: bytes | None = None, window: int = secoc.DEFAULT_WINDOW):
        super().__init__(RxConfig(ROBOT, key=key, window=window))
        self.host = TimedHost(secoc.HostSession(host_key or key, ROBOT), self)
        self.t_us = 0  # the host's clock in us (not wrapped); the node's now_us is it modulo 2**32
        self.boot()

    @property
    def now(self) -> int:
        return self.t_us & 0xFFFFFFFF

    def boot(self, nonce: int | None = None) -> None:
        """Power-up (or the firmware's new session after a SYNC): a nonce from the 'RNG'."""
        nonce = int.from_bytes(os.urandom(4), "little") if nonce is None else nonce
        self.poll(self.now)  # the tick is up to date
        self.py.session(nonce)
        self.c.session(nonce)
        self._same()
        self.host.adopt(self.sec_status()["nonce"])
        self.host.clock(self.py.state.tick, self.t_us // H * H / 1e6)

    def reset_mcu(self) -> None:
        """An MCU reset: receivers initialised afresh, then a new nonce."""
        cfg = self.py.cfg
        self.py, self.c = type(self.py)(cfg), type(self.c)(cfg)
        self.boot()

    def sec_status(self) -> dict:
        data = self.py.sec_status()
        assert self.c.sec_status() == data
        assert codec.crc_ok(spec.SEC_STATUS, ROBOT, data)
        return codec.decode(spec.SEC_STATUS, data)

    def step(self, f=(1.0, 2.0, 0.5, 3.8), chi=(0.1, -0.2, 0.3, -0.5)) -> list[tuple[int, bytes]]:
        """The three frames of one authenticated step (not yet sent)."""
        k = self.host.counter_of_next()
        t, s = thrust(k, f), servo(k, chi)
        a = (spec.AUTH.can_id(ROBOT), self.host.auth(t[1], s[1]))
        return [t, s, a]

    def send(self, frames, dt: int = H) -> list[int]:
        self.t_us += dt
        return [self.frame(self.now, i, d) for i, d in frames]


def test_authenticated_pairs_are_applied_and_plain_pairs_never():
    n = Node()
    assert n.send(n.step()) == [ACCEPTED] * 3
    assert n.state.applied == 1 and n.poll(n.now) == 1
    assert n.output()[0] == pytest.approx([1.0, 2.0, 0.5, 3.8], abs=spec.THRUST_SCALE / 2)
    for _ in range(3):
        n.send(n.step()[:2])  # thrust and servo without the AUTH_CMD frame
    assert n.state.applied == 1 and n.state.unauth == 1  # the oldest waiting step made room
    n.send([], dt=6 * H)
    n.poll(n.now)  # the two others aged out
    assert n.state.applied == 1 and n.state.unauth == 3 and not any(n.state.slot_valid)
    assert n.sec_status()["rej_noauth"] == 3


def test_a_recorded_pair_replayed_after_a_timeout_or_a_reset_never_applies():
    n = Node()
    log = []
    for _ in range(10):
        log.append(n.step())
        assert n.send(log[-1])[2] == ACCEPTED
    n.send([], dt=10 * H)
    assert n.poll(n.now) == 0  # the watchdog expired: a plain receiver would now take any counter
    for frames in log:
        assert n.send(frames)[2] == REJ_FRESH  # counters at or below the last accepted one
    n.reset_mcu()  # a new nonce
    for frames in log:  # the new session starts at the current tick (and the old nonce's MACs fail)
        assert n.send(frames) == [ACCEPTED, ACCEPTED, REJ_FRESH]
    assert n.state.applied == 0 and n.poll(n.now) == 0  # counted since the reset
    assert n.send(n.step())[2] == ACCEPTED  # the host follows the new nonce


def test_forged_frames_are_rejected():
    n = Node()
    frames = n.step()
    (ti, td), s, (ai, ad) = frames
    forged_mac = codec.encode(
        spec.AUTH, {"fresh_hi": 0, "mac": int.from_bytes(os.urandom(6), "little")}, ROBOT, td[1] & 0xF
    ).data
    assert n.send([(ti, td), s, (ai, forged_mac)]) == [ACCEPTED, ACCEPTED, REJ_MAC]
    assert n.state.applied == 0 and n.state.slot_tried == [1, 0]  # the pair waits for its true MAC
    assert n.send([frames[2]]) == [ACCEPTED] and n.state.applied == 1  # and the true MAC applies it
    bent = bytearray(flip(td, 20))  # a flipped thrust bit with a recomputed CRC (a deliberate forgery)
    bent[0] = frame_crc(ti, bent)
    n2 = Node()
    frames = n2.step()
    assert n2.send([(ti, bytes(bent)), frames[1], frames[2]])[2] == REJ_MAC
    assert n2.send([(ai, flip(frames[2][1], 40))]) == [REJ_CRC]  # a flipped bit without: the CRC
    assert n2.state.applied == 0
    wrong = Node(host_key=OTHER)
    for _ in range(5):
        assert wrong.send(wrong.step())[2] == REJ_MAC
    assert wrong.state.applied == 0 and wrong.sec_status()["rej_mac"] == 5


def test_an_unauthenticated_stop_stops_and_an_unauthenticated_reset_is_refused():
    n = Node()
    n.send(n.step())
    assert n.send([estop(spec.ESTOP_STOP, counter=9)]) == [ACCEPTED]  # no MAC: a STOP always stops
    assert n.poll(n.now) == 0 and n.state.estop == 1
    for c in range(16):
        assert n.send([estop(spec.ESTOP_RESET, counter=c)]) == [REJ_NOAUTH]
    other = secoc.HostSession(OTHER, ROBOT)
    other.adopt(n.host.nonce)
    other.clock(n.state.tick, n.t_us // H * H / 1e6)  # the right freshness, the wrong key
    assert n.send([(spec.ESTOP.can_id(ROBOT), other.reset(n.host.at()))]) == [REJ_MAC]
    reset = (spec.ESTOP.can_id(ROBOT), n.host.reset())
    assert n.send([reset]) == [ACCEPTED] and n.state.estop == 0
    n.send([estop(spec.ESTOP_STOP)])
    assert n.send([reset]) == [REJ_FRESH] and n.state.estop == 1  # a replayed RESET
    assert n.send(n.step())[2] == ACCEPTED and n.poll(n.now) == 0  # latched: nothing drives
    assert n.send([(spec.ESTOP.can_id(ROBOT), n.host.reset())]) == [ACCEPTED]
    assert n.send(n.step())[2] == ACCEPTED and n.poll(n.now) == 1
    assert n.sec_status()["rej_noauth"] == 16 and n.sec_status()["rej_mac"] == 1


def test_a_sync_renews_the_session_and_old_traffic_stays_dead():
    n = Node()
    old = [n.step() for _ in range(3)]
    for f in old:
        n.send(f)
    nonce = n.host.nonce
    assert n.send([(spec.SYNC.can_id(ROBOT), secoc.sync_frame(OTHER, ROBOT, nonce))]) == [REJ_MAC]
    sync = (spec.SYNC.can_id(ROBOT), n.host.sync())
    assert n.send([sync]) == [ACCEPTED]
    assert n.sec_status()["flags"] & spec.SEC_NO_SESSION and n.state.session == 0
    assert n.send(n.step())[2] == REJ_FRESH  # nothing verifies until the firmware gave a nonce
    n.boot()
    assert n.host.nonce != nonce and n.host.fv is None
    assert n.send([sync]) == [REJ_MAC]  # a replayed SYNC is bound to the old nonce
    for f in old:  # the new session starts at the current tick (and the old nonce's MACs fail)
        assert n.send(f)[2] == REJ_FRESH
    assert n.send(n.step())[2] == ACCEPTED


@pytest.mark.parametrize("late", [3, 5, 25, 100])
def test_a_suppressed_step_replayed_late_is_refused_as_delayed(late):
    """The delay attack: the attacker destroys a step's three frames on the bus (error frames) and
    replays them ``late`` periods later; the receiver refuses them (DELAYED), in C and Python."""
    n = Node()
    assert n.send(n.step())[2] == ACCEPTED
    held = n.step()  # due one period from now, suppressed: never reaches the node
    n.send([], dt=H)
    n.send([], dt=late * H)
    n.poll(n.now)
    got = n.send(held, dt=0)
    assert got[2] == REJ_DELAYED and n.state.applied == 1
    assert int(codec.decode(spec.SEC_TICK, n.py.sec_tick())["rej_delayed"]) == 1
    assert n.send(n.step())[2] == ACCEPTED  # the host's next step is on time
    n.send([], dt=6 * H)
    n.poll(n.now)  # the refused step's slot is gone: counted once, as DELAYED, not unauthenticated
    assert not any(n.state.slot_valid) and n.state.unauth == 0 and n.sec_status()["rej_noauth"] == 0


def test_a_step_one_period_late_is_accepted_and_one_too_early_is_refused():
    n = Node()
    n.send(n.step())
    held = n.step()
    assert n.send(held, dt=2 * H)[2] == ACCEPTED  # due one period before it arrived
    assert n.state.applied == 2
    n = Node()
    at = n.host.at() + (secoc.EARLY_TICKS + 1) * H / 1e6  # a host clock that runs ahead
    k = n.host.s.counter_of_next(at)
    t, s = thrust(k), servo(k)
    assert n.send([t, s, (spec.AUTH.can_id(ROBOT), n.host.s.auth(t[1], s[1], at))])[2] == REJ_FRESH
    assert n.state.applied == 0


def test_plain_receivers_ignore_the_authentication_frames():
    rx = Both(RxConfig(ROBOT))
    host = secoc.HostSession(KEY, ROBOT)
    host.adopt(1)
    host.clock(0, 0.0)
    t, s = thrust(1), servo(1)
    assert rx.frame(0, spec.AUTH.can_id(ROBOT), host.auth(t[1], s[1], 0.0)) == IGNORED
    assert rx.frame(0, spec.SYNC.can_id(ROBOT), host.sync()) == IGNORED
    assert rx.frame(0, *t) == ACCEPTED and rx.frame(0, *s) == ACCEPTED and rx.state.applied == 1


# ------------------------------------------------------------------------ equivalence under random input

KINDS = (
    "step",
    "plain",
    "auth_only",
    "forged",
    "replay",
    "stop",
    "reset",
    "plain_reset",
    "sync",
    "boot",
    "jump",
    "poll",
    "status",
    "raw",
)


@settings(max_examples=200, deadline=None)
@given(
    ops=st.lists(
        st.tuples(
            st.sampled_from(KINDS),
            st.sampled_from([0, H, H, 2 * H, 5 * H, 13 * H]) | st.integers(0, 2**32 - 1),
            st.integers(0, 300),
            st.binary(min_size=0, max_size=9),
            st.integers(0, 80),
        ),
        min_size=1,
        max_size=40,
    ),
    window=st.integers(1, secoc.MAX_WINDOW),
)
def test_c_and_python_take_the_same_decisions_in_authenticated_mode(ops, window):
    n = Node(window=window)
    last: list[tuple[int, bytes]] = []
    for kind, dt, jump, blob, bit in ops:
        frames: list[tuple[int, bytes]] = []
        if kind in ("step", "plain", "auth_only"):
            frames = n.step()
            frames = frames[:2] if kind == "plain" else frames[2:] if kind == "auth_only" else frames
        elif kind == "forged":
            frames = n.step()
            frames[bit % 3] = (frames[bit % 3][0], flip(frames[bit % 3][1], bit % 64))
        elif kind == "replay":
            frames = last
        elif kind == "stop":
            frames = [estop(spec.ESTOP_STOP, counter=jump % 16)]
        elif kind == "reset":
            frames = [(spec.ESTOP.can_id(ROBOT), n.host.reset())]
        elif kind == "plain_reset":
            frames = [estop(spec.ESTOP_RESET, counter=jump % 16)]
        elif kind == "sync":
            frames = [(spec.SYNC.can_id(ROBOT), n.host.sync())]
        elif kind == "boot":
            n.boot(jump)
        elif kind == "jump":  # a step held back and sent late
            frames = n.step()
            dt += (jump % 120) * H
        elif kind == "poll":
            n.poll(n.now)
        elif kind == "status":
            n.status()
            n.sec_status()
        elif kind == "raw":
            frames = [(spec.AUTH.can_id(ROBOT) + 16 * (bit % 2), blob)]
        last = frames or last
        n.send(frames, dt)
        n.output()


def _candidate(rng: random.Random, msg: spec.Message, counter: int) -> tuple[int, bytes]:
    """A keyless frame of msg with a valid CRC and random in-range values."""
    raw = {s.name: rng.randint(s.raw_min, s.raw_max) for s in msg.values}
    data = bytearray(codec.pack(msg, {"counter": counter & 0xF, **raw}))
    data[0] = frame_crc(msg.can_id(ROBOT), data)
    return msg.can_id(ROBOT), bytes(data)


def test_c_and_python_agree_on_over_100k_seeded_calls_with_candidates_and_injections():
    """Seeded random traffic (honest steps interleaved with injected thrust/servo candidates, forged
    AUTH_CMDs, duplicates, replays of any earlier frame, steps held back 1..300 periods,
    STOP/RESET/SYNC, reboots, time jumps including the 32-bit wrap, polls, status frames): C and
    Python equal after every call."""
    rng = random.Random(1919)
    n = Node()
    history: list[tuple[int, bytes]] = []
    calls = 0
    while calls < 100_000:
        kind = rng.random()
        frames = n.step(
            *([rng.uniform(0, 3.8) for _ in range(4)], [rng.uniform(-0.5, 0.5) for _ in range(4)])
        )
        c = frames[0][1][1] & 0xF
        if kind < 0.45:  # an honest step, with injections anywhere in it
            for _ in range(rng.choice((0, 0, 1, 1, 2, 3))):
                msg = rng.choice((spec.THRUST, spec.SERVO, spec.THRUST, spec.SERVO, spec.AUTH))
                cc = (c + rng.choice((0, 0, 1, 2, 3, rng.randrange(16)))) & 0xF
                if msg is spec.AUTH:
                    hi = (frames[2][1][1] >> 4) if rng.random() < 0.7 else rng.randrange(16)
                    f = codec.encode(spec.AUTH, {"fresh_hi": hi, "mac": rng.getrandbits(48)}, ROBOT, cc)
                    inj = (spec.AUTH.can_id(ROBOT), f.data)
                else:
                    inj = _candidate(rng, msg, cc)
                frames.insert(rng.randrange(len(frames) + 1), inj)
            if rng.random() < 0.1:
                frames.insert(rng.randrange(len(frames) + 1), rng.choice(frames))  # a duplicate
            if rng.random() < 0.1:
                del frames[rng.randrange(len(frames))]  # a lost frame
        elif kind < 0.55 and history:
            frames = [rng.choice(history) for _ in range(rng.randint(1, 4))]  # replays
        elif kind < 0.6:
            frames = [estop(rng.choice((spec.ESTOP_STOP, spec.ESTOP_RESET)), counter=rng.randrange(16))]
        elif kind < 0.64:
            frames = [(spec.ESTOP.can_id(ROBOT), n.host.reset())]
        elif kind < 0.66:
            frames = [(spec.SYNC.can_id(ROBOT), n.host.sync())]
        elif kind < 0.67:
            n.boot(rng.getrandbits(32))
            frames = []
        elif kind < 0.7:
            n.t_us += rng.choice((1, 2, 3, 5, 50, 120, 300)) * H  # the step was held back
            frames = frames[: rng.randint(0, 3)]
        elif kind < 0.8:
            frames = frames[:2]  # a step whose AUTH_CMD is lost
        else:
            frames = []
        dt = rng.choice((0, H, H, H, H, 2 * H, 3 * H, 5 * H, 13 * H, rng.getrandbits(32)))
        n.t_us += dt
        for i, (can_id, data) in enumerate(frames):
            n.frame((n.now + i * rng.choice((0, 0, 1, 500))) & 0xFFFFFFFF, can_id, data)
            calls += 1
        history += frames
        del history[:-200]
        if rng.random() < 0.3:
            n.poll(n.now)
            calls += 1
        if rng.random() < 0.1:
            n.status()
            n.sec_status()
            calls += 2
        n.output()
    assert calls >= 100_000


# ------------------------------------------------------------------------ the authenticated status report


def _report(n: Node) -> list[tuple[int, bytes]]:
    frames = n.py.report()
    assert n.c.report() == frames
    n._same()
    return frames


def _feed(check: ReportCheck, frames) -> Report | None:
    out = None
    for can_id, data in frames:
        out = check.feed(can_id, data) or out
    return out


def test_the_host_believes_only_reports_that_verify_are_newer_and_not_retired():
    n = Node()
    check = ReportCheck(KEY, ROBOT)
    n.send(n.step())
    first = _report(n)
    r = _feed(check, first)
    assert r is not None and r.nonce == n.state.nonce and r.tick == n.state.tick == 1
    assert int(r.status["wd_state"]) == spec.WD_ACTIVE and r.sec["flags"] == spec.SEC_AUTH
    assert _feed(ReportCheck(OTHER, ROBOT), first) is None  # another key: nothing verifies
    forged = [(i, d) for i, d in first]
    sec = codec.decode(spec.SEC_STATUS, forged[1][1])
    forged[1] = (forged[1][0], codec.encode(spec.SEC_STATUS, {**sec, "nonce": 1}, ROBOT, 0).data)
    assert _feed(check, forged) is None  # a forged SEC_STATUS with a valid CRC
    n.send([], dt=10 * H)
    n.poll(n.now)  # the firmware polls every period: the tick follows the clock
    later = _report(n)
    assert _feed(check, later).tick == 11
    assert _feed(check, first) is None  # a recorded report: its tick goes back
    assert check.refused == 2
    old_nonce = n.state.nonce
    check.synced(old_nonce)
    assert n.send([(spec.SYNC.can_id(ROBOT), n.host.sync())]) == [ACCEPTED]
    n.boot()
    assert _feed(check, _report(n)).nonce not in (None, old_nonce)
    assert old_nonce in check.retired
    assert _feed(check, later) is None and check.refused == 3  # the retired session's reports


def test_c_and_python_make_the_same_status_reports():
    n = Node()
    rng = random.Random(7)
    for k in range(300):
        frames = n.step()
        if rng.random() < 0.3:
            frames = frames[: rng.randint(0, 2)]
        n.send(frames, dt=rng.choice((H, 2 * H, 7 * H, rng.getrandbits(32))))
        if k % 5 == 0:
            r = _feed(ReportCheck(KEY, ROBOT), _report(n))
            assert r is not None and r.tick == n.state.tick
            assert int(codec.decode(spec.SEC_TICK, n.py.sec_tick())["applied"]) == n.state.applied & 0xFF
