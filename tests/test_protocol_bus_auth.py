"""Authenticated commands on the bus: keys, the authenticated stream, a recorded log replayed into
freshly booted and reset receivers, a wrong key at start-up, the e-stop rules on a live node."""

from __future__ import annotations

import dataclasses
import json
import os
import stat
import threading
import time

import can
import pytest

from bus.attack import BusAttacker, DelayAttack
from bus.can_bus import BusOptions
from bus.logs import read_log
from bus.stream import BusActuators, max_mse_deviation, rng_nonce, run_stream
from busr.cli.dispatch import main
from busr.errors import ConfigError
from busr.numeric.backends import make_backend
from busr.protocol import codec, spec
from busr.protocol.keys import load_keys
from busr.protocol.receiver import REJ_DELAYED, REJ_FRESH, REJ_MAC, REJ_NOAUTH, RxConfig
from busr.scenario.files import load_scenario
from busr.sim.simulate import simulate
from sil.protocol_c import CReceiver


def short_straight(seconds: float):
    return dataclasses.replace(load_scenario("straight"), duration=seconds, metrics_start=1.0)


@pytest.fixture
def keyfile(tmp_path):
    path = tmp_path / "robots.keys"
    assert main(["keys", "new", "--robot", "1", "2", "3", "--out", str(path)]) == 0
    return path


def test_keys_new_writes_a_private_file_and_never_prints_a_key(tmp_path, capsys):
    keyfile = tmp_path / "new.keys"
    assert main(["keys", "new", "--robot", "1", "2", "3", "--out", str(keyfile)]) == 0
    assert stat.S_IMODE(keyfile.stat().st_mode) == 0o600
    keys = load_keys(str(keyfile))
    assert sorted(keys) == [1, 2, 3] and len(set(keys.values())) == 3
    assert all(len(k) == 16 for k in keys.values())
    out = capsys.readouterr().out
    assert not any(k.hex() in out for k in keys.values()) and "robot 1, 2, 3" in out
    assert all(k.hex() not in repr(keys) for k in keys.values())
    assert main(["keys", "new", "--robot", "2", "--out", str(keyfile)]) == 2  # would replace a key
    assert "already holds a key for robot 2" in capsys.readouterr().err
    assert main(["keys", "new", "--robot", "4", "--out", str(keyfile)]) == 0
    assert sorted(load_keys(str(keyfile))) == [1, 2, 3, 4] and load_keys(str(keyfile))[2] == keys[2]
    os.chmod(keyfile, 0o644)
    with pytest.raises(ConfigError, match="can be read by others"):
        load_keys(str(keyfile))


def test_keys_from_an_environment_variable(monkeypatch):
    monkeypatch.setenv("BUSR_TEST_KEYS", f"1={'ab' * 16},3={'01' * 16}")
    keys = load_keys("env:BUSR_TEST_KEYS")
    assert keys[1] == bytes([0xAB]) * 16 and sorted(keys) == [1, 3]
    with pytest.raises(ConfigError, match="no key for robot 2"):
        keys.for_robot(2)
    monkeypatch.setenv("BUSR_TEST_KEYS", "1=abcd")
    with pytest.raises(ConfigError, match="not 32 hex digits"):
        load_keys("env:BUSR_TEST_KEYS")


def test_authenticated_stream_applies_every_pair_and_tracks_as_the_plain_one(tmp_path, keyfile, capsys):
    runs = {}
    for mode in ("plain", "auth"):
        out = tmp_path / f"{mode}.json"
        auth = ["--auth", str(keyfile)] if mode == "auth" else []
        argv = ["bus", "stream", "straight", "--interface", "virtual", "--channel", "x", *auth]
        assert main([*argv, "--json", str(out), "--no-compare"]) == 0
        runs[mode] = json.loads(out.read_text())
    text = capsys.readouterr().out
    assert "authenticated (AES-128-CMAC)" in text and "9000 sent, 9000 applied" in text
    a = runs["auth"]
    pairs = {k: v for k, v in a["pairs"].items() if k != "by_robot"}
    assert a["authenticated"] and pairs == {
        "sent": 9000,
        "applied": 9000,
        "new_sessions": 0,
        "resyncs": 0,
    }
    assert all((r["sent"], r["applied"]) == (3000, 3000) for r in a["pairs"]["by_robot"].values())
    # every count of command frames (thrust, servo, AUTH_CMD) means those frames; the handshake's
    # AUTH_SYNC frames are counted apart
    frames = a["frames"]
    assert frames["commands_sent"] == frames["accepted"] == 3 * 9000 and frames["rejected"] == 0
    assert a["frames"]["control"] == {"AUTH_SYNC": {"accepted": 3, "rejected": 0}} and a["delivered"]
    assert all(s["rej_mac"] == 0 and s["rej_noauth"] == 0 for s in a["sec_status"].values())
    for row, ref in zip(a["metrics"]["mse"], runs["plain"]["metrics"]["mse"], strict=True):
        for mse, ref_mse in zip(row, ref, strict=True):
            assert abs(mse - ref_mse) <= 1e-4 * ref_mse  # within 0.01 %


def _replay(log, receivers, reset_at: int | None = None) -> int:
    """Feed a recorded log into receivers (robot -> receiver); the pairs they apply."""
    frames = [m for m in read_log(log) if not m.is_extended_id]
    for i, m in enumerate(frames):
        if reset_at is not None and i == reset_at:  # an MCU reset in the middle: fresh state, new nonce
            for r, rx in list(receivers.items()):
                receivers[r] = CReceiver(rx.cfg)
                receivers[r].session(rng_nonce())
        for rx in receivers.values():
            rx.frame(int(m.timestamp * 1e6) & 0xFFFFFFFF, m.arbitration_id, bytes(m.data))
    return sum(rx.state.applied for rx in receivers.values())


def test_a_recorded_log_replayed_into_booted_or_reset_receivers_applies_nothing(tmp_path, keyfile):
    keys = load_keys(str(keyfile))
    log = tmp_path / "run.blf"
    rep = None
    logger = can.Logger(str(log))
    try:
        rep = run_stream(
            short_straight(2.0),
            lambda: make_backend("f64"),
            "adrc",
            "limited",
            BusOptions("virtual", "auth-log"),
            keys=keys,
            log=logger,
            compare=False,
        )
    finally:
        logger.stop()
    assert rep.counts.pairs_applied == rep.counts.pairs_sent == 300
    n = sum(1 for m in read_log(log) if m.arbitration_id == spec.AUTH.can_id(1))
    assert n == 100

    def booted():
        out = {}
        for r in (1, 2, 3):
            out[r] = CReceiver(RxConfig(r, key=keys[r]))
            out[r].session(rng_nonce())
        return out

    fresh = booted()
    assert _replay(log, fresh) == 0
    refused = (REJ_MAC, REJ_FRESH, REJ_DELAYED)  # wrong nonce; or not the receiver's time
    assert all(sum(rx.state.count[r] for r in refused) == 100 + 1 for rx in fresh.values())  # + the SYNC
    assert _replay(log, booted(), reset_at=400) == 0


def test_an_mcu_reset_during_a_run_ends_the_old_session_and_the_host_follows(tmp_path, keyfile):
    keys = load_keys(str(keyfile))
    cfg = short_straight(2.0)
    b = make_backend("f64")
    log = tmp_path / "reset.blf"
    logger = can.Logger(str(log))
    path = BusActuators(cfg, BusOptions("virtual", "auth-reset"), log=logger, keys=keys)
    try:
        path.tamper = lambda k, frames: (path.reset_node(2) if k == 40 else None) or frames
        simulate(cfg, b, "adrc", "limited", actuator_path=path)
        counts = path.finish(cfg.steps * cfg.step)
    finally:
        path.close()
        logger.stop()
    assert counts.new_sessions == 1  # the host took robot 2's new nonce from its SEC_STATUS
    lost = counts.pairs_sent - counts.pairs_applied
    assert 1 <= lost <= path.status_every + 1  # only until the next SEC_STATUS
    assert counts.results[REJ_MAC] == lost
    replayed = CReceiver(RxConfig(2, key=keys[2]))
    replayed.session(rng_nonce())
    assert _replay(log, {2: replayed}) == 0


def test_a_wrong_key_is_a_one_line_error_at_start_up(tmp_path, keyfile, capsys):
    other = tmp_path / "other.keys"
    assert main(["keys", "new", "--robot", "1", "2", "3", "--out", str(other)]) == 0
    with pytest.raises(ConfigError, match=r"^auth: no status report of robot 1 verifies with its key"):
        run_stream(
            short_straight(0.2),
            lambda: make_backend("f64"),
            "adrc",
            "limited",
            BusOptions("virtual", "auth-wrong"),
            keys=load_keys(str(keyfile)),
            node_keys=load_keys(str(other)),
            compare=False,
        )


class LiveNode:
    """A firmware-like node on a virtual bus: receiver, its status report every 100 ms (STATUS; and
    SEC_STATUS, SEC_TICK, SEC_MAC authenticated), a new nonce from the RNG whenever the session
    ended."""

    def __init__(self, channel: str, cfg: RxConfig, flags: int = 0) -> None:
        self.flags = flags  # SEC_STATUS flags from the firmware (WEAK_NONCE)
        self.rx = CReceiver(cfg)
        if cfg.auth:
            self.rx.session(rng_nonce())
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.t0 = time.monotonic()

    def _now(self) -> int:
        return int((time.monotonic() - self.t0) * 1e6) & 0xFFFFFFFF

    def _run(self) -> None:
        next_status = 0.0
        while not self.stop.is_set():
            msg = self.bus.recv(timeout=0.01)
            if msg is not None:
                self.rx.frame(self._now(), msg.arbitration_id, bytes(msg.data))
            if self.rx.cfg.auth and not self.rx.state.session:
                self.rx.session(rng_nonce())
            if time.monotonic() >= next_status:
                next_status = time.monotonic() + 0.1
                self.rx.poll(self._now())
                for can_id, data in self.rx.report(self.flags):
                    self.bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))

    def __enter__(self) -> LiveNode:
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop.set()
        self.thread.join(timeout=5)
        self.bus.shutdown()


def _eventually(done, what: str, seconds: float = 30.0) -> None:
    """Until the node's thread has handled the frames (a loaded host only delays it)."""
    end = time.monotonic() + seconds
    while not done():
        assert time.monotonic() < end, f"not {what} within {seconds:g} s"
        time.sleep(0.01)


def test_estop_on_a_live_node_unauthenticated_stop_stops_unauthenticated_reset_is_refused(keyfile, capsys):
    keys = load_keys(str(keyfile))
    bus = ["--interface", "virtual", "--channel", "auth-live"]
    send = ["bus", "send", "--robot", "1", "--thrust", "1", "1", "1", "1", "--servo", "0", "0", "0", "0"]
    with LiveNode("auth-live", RxConfig(1, key=keys[1])) as node:
        assert main([*send, "--repeat", "3", "--auth", str(keyfile), *bus]) == 0
        _eventually(lambda: node.rx.state.applied == 3, "3 pairs applied")
        assert main([*send, *bus]) == 1  # plain: never applied, and its status says so
        assert main(["bus", "estop", "--robot", "1", *bus]) == 0  # an unauthenticated STOP
        _eventually(lambda: node.rx.state.estop == 1, "the STOP obeyed")
        assert node.rx.state.applied == 3
        assert main(["bus", "estop", "--robot", "1", "--reset", *bus]) == 1  # unauthenticated RESET: refused
        _eventually(lambda: node.rx.state.count[REJ_NOAUTH] == 1, "the RESET refused")
        assert node.rx.state.estop == 1
        assert main(["bus", "estop", "--robot", "1", "--reset", "--auth", str(keyfile), *bus]) == 0
        _eventually(lambda: node.rx.state.estop == 0, "the authenticated RESET obeyed")
        other = keyfile.parent / "other.keys"
        assert main(["keys", "new", "--robot", "1", "--out", str(other)]) == 0
        capsys.readouterr()
        assert main([*send, "--auth", str(other), *bus]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "no status report of robot 1 verifies with the key for robot 1" in err[0]
    assert main(["bus", "monitor", "--count", "1", "--duration", "0.3", *bus]) == 0


@pytest.mark.parametrize("delay", [5, 25, 250])
def test_the_delay_attack_on_the_bus_changes_nothing_in_the_closed_loop(keyfile, delay):
    """A keyless attacker on the virtual bus (bus/attack.py) injects a plain THRUST_CMD after every
    SERVO_CMD and replays every step ``delay`` steps late: every true pair is applied, no replay,
    and the tracking is that of the clean run."""
    keys = load_keys(str(keyfile))
    cfg = short_straight(8.0)  # 400 steps

    def run(attacker_on: bool):
        channel = f"auth-attack-{delay}-{int(attacker_on)}"
        bus = can.Bus(interface="virtual", channel=channel)
        attack = DelayAttack([1, 2, 3], delay)
        try:
            rep = run_stream(
                cfg, lambda: make_backend("f64"), "adrc", "limited", BusOptions("virtual", channel),
                keys=keys, compare=False, participant=BusAttacker(bus, attack) if attacker_on else None,
            )  # fmt: skip
        finally:
            bus.shutdown()
        return rep, attack

    clean, _ = run(False)
    rep, attack = run(True)
    steps = cfg.steps
    assert attack.injected == 3 * steps and attack.replayed == 3 * (steps - delay)
    assert rep.counts.pairs_sent == rep.counts.pairs_applied == 3 * steps  # every true pair, no replay
    assert rep.counts.rejected >= 3 * (steps - delay)  # the replayed frames were all refused
    assert max_mse_deviation(rep.metrics, clean.metrics) <= 0.01
    assert rep.metrics.mse == clean.metrics.mse  # in fact the same commands at the same steps


def _applied_per_step(cfg, channel: str, keys, tamper_for) -> tuple[list[int], BusActuators]:
    """Run the loop; the pairs robot 1 had applied before each step (``tamper_for(path)`` builds
    the tamper hook once the path exists)."""
    path = BusActuators(cfg, BusOptions("virtual", channel), keys=keys)
    applied: list[int] = []
    hook = tamper_for(path)

    def tamper(k, frames):
        applied.append(path.nodes[0].rx.state.applied)
        return hook(k, frames)

    path.tamper = tamper
    try:
        simulate(cfg, make_backend("f64"), "adrc", "limited", actuator_path=path)
        path.finish(cfg.steps * cfg.step)
    finally:
        path.close()
    return applied, path


def _first_gain(applied: list[int], after: int) -> int:
    """The first step after ``after`` at whose start robot 1 had applied a new pair."""
    return next(k for k in range(after + 1, len(applied)) if applied[k] > applied[k - 1]) - 1


def test_one_forged_sec_status_mid_stream_does_not_lock_a_robot_out(keyfile):
    """A forged status report (STATUS, SEC_STATUS with another nonce, SEC_TICK, SEC_MAC without the
    key) mid-stream: the host believes none of it, keeps its nonce, and robot 1 loses no pair."""
    keys = load_keys(str(keyfile))
    cfg = short_straight(6.0)  # 300 steps
    forged_at = 150
    attacker = can.Bus(interface="virtual", channel="auth-forge")
    forged = [
        codec.encode(spec.STATUS, {"wd_state": spec.WD_ACTIVE, **dict.fromkeys(
            ("fault", "rej_length", "rej_crc", "rej_counter", "rej_range", "rej_pair"), 0)}, 1, 0),
        codec.encode(spec.SEC_STATUS, {"flags": spec.SEC_AUTH, "nonce": 0x5EC0FFEE,
                                       "rej_mac": 0, "rej_noauth": 0}, 1, 0),
        codec.encode(spec.SEC_TICK, {"tick": 10**6, "rej_delayed": 0, "rej_fresh": 0, "applied": 0}, 1, 0),
        codec.encode(spec.SEC_MAC, {"mac": 0x123456789ABC}, 1, 0),
    ]  # fmt: skip

    def hook_for(path):
        def hook(k, frames):
            if k == forged_at:  # the host reads it at the end of this step
                for m, f in zip(
                    (spec.STATUS, spec.SEC_STATUS, spec.SEC_TICK, spec.SEC_MAC), forged, strict=True
                ):
                    attacker.send(can.Message(arbitration_id=m.can_id(1), data=f.data, is_extended_id=False))
            return frames

        return hook

    try:
        applied, path = _applied_per_step(cfg, "auth-forge", keys, hook_for)
    finally:
        attacker.shutdown()
    assert path.counts.reports_refused == 1 and path.counts.resyncs == 0
    assert path.sessions[1].nonce == path.nodes[0].rx.state.nonce != 0x5EC0FFEE
    assert path.counts.pairs_applied == path.counts.pairs_sent == 3 * cfg.steps  # not one pair lost
    assert all(b == a + 1 for a, b in zip(applied[1:], applied[2:], strict=False))  # one per step


def test_a_10_s_outage_mid_stream_does_not_lock_a_robot_out(keyfile):
    keys = load_keys(str(keyfile))
    cfg = short_straight(14.0)  # 700 steps
    cut, back_at = 100, 600  # 10 s without a frame in either direction

    def hook_for(path):
        def hook(k, frames):
            if cut <= k < back_at:
                while path.host.recv(timeout=0.0) is not None:  # the nodes' status frames are lost too
                    pass
                return []
            return frames

        return hook

    applied, path = _applied_per_step(cfg, "auth-outage", keys, hook_for)
    assert applied[back_at] == applied[cut + 1]  # nothing got through
    back = _first_gain(applied, back_at)
    assert (back - back_at) * cfg.step <= 1.0, f"robot 1 applies again {back - back_at} steps after"
    rest = cfg.steps - 1 - back
    assert path.nodes[0].rx.state.applied - applied[back + 1] >= rest - 1
    print(f"10 s outage: applies again at step {back} ({(back - back_at) * 20} ms after the link returned)")


def test_a_robot_reporting_weak_nonce_is_refused_unless_allowed(keyfile, capsys):
    keys = load_keys(str(keyfile))
    bus = ["--interface", "virtual", "--channel", "auth-weak"]
    send = ["bus", "send", "--robot", "1", "--thrust", "1", "1", "1", "1", "--servo", "0", "0", "0", "0"]
    with LiveNode("auth-weak", RxConfig(1, key=keys[1]), flags=spec.SEC_WEAK_NONCE) as node:
        capsys.readouterr()
        assert main([*send, "--auth", str(keyfile), *bus]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "robot 1 reports WEAK_NONCE" in err[0] and "--allow-weak-nonce" in err[0]
        assert node.rx.state.applied == 0
        assert main([*send, "--auth", str(keyfile), "--allow-weak-nonce", *bus]) == 0
        time.sleep(0.1)
        assert node.rx.state.applied == 1
