"""The deployment image of the STM32F407 (busr-fw.elf) on QEMU: the 50 Hz loop, the protocol
receiver behind USART1 (serial transport), the command watchdog, the status heartbeat, and the
authenticated mode it is built with by default: SEC_STATUS with the session nonce, AUTH_SYNC,
authenticated pairs verified (0 rejected with the right key, all with another), the e-stop rules,
and traffic recorded in one boot rejected in the next."""

from __future__ import annotations

import subprocess
import time
from contextlib import contextmanager
from pathlib import Path

from pil_support import firmware

from busr.protocol import codec, secoc, spec
from busr.protocol.keys import load_keys
from busr.protocol.serial import SER_FRAME, Deframer, frame_packet
from pil.link import SocketStream
from pil.runner import free_port, qemu_command

ROBOT = 1  # the default robot of busr firmware build
STEPS = 20
BURST = 4  # steps written at once (freshness tick, tick + 1, .., tick + 3)
HUNG_S = 60.0  # only a hung emulator keeps its heartbeat from the host this long


class Node:
    """The image on QEMU, seen through USART1: decoded STATUS and SEC_STATUS frames."""

    def __init__(self, stream: SocketStream) -> None:
        self.stream = stream
        self.d = Deframer()
        self.status: list[dict] = []
        self.sec: list[dict] = []
        self.tick: list[dict] = []  # SEC_TICK: the node's tick, which the host's freshness follows
        self.tick_at = 0.0  # when the latest SEC_TICK arrived (the emulated clock is the host's)

    def listen(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                chunk = self.stream.recv(max(0.01, end - time.monotonic()))
            except TimeoutError:
                break
            for byte in chunk:
                if self.d.feed(byte) != SER_FRAME:
                    continue
                if self.d.can_id == spec.STATUS.can_id(ROBOT):
                    self.status.append(codec.decode(spec.STATUS, self.d.data))
                elif self.d.can_id == spec.SEC_STATUS.can_id(ROBOT):
                    assert codec.crc_ok(spec.SEC_STATUS, ROBOT, self.d.data)
                    self.sec.append(codec.decode(spec.SEC_STATUS, self.d.data))
                elif self.d.can_id == spec.SEC_TICK.can_id(ROBOT):
                    assert codec.crc_ok(spec.SEC_TICK, ROBOT, self.d.data)
                    self.tick.append(codec.decode(spec.SEC_TICK, self.d.data))
                    self.tick_at = time.monotonic()

    def beats(self, n: int) -> None:
        """Listen for the node's next ``n`` status frames: ``n`` x 100 ms of the node's own
        clock, however long a loaded host takes to deliver them."""
        want, end = len(self.status) + n, time.monotonic() + HUNG_S
        while len(self.status) < want:
            if time.monotonic() > end:
                raise AssertionError(
                    f"{want - len(self.status)} of {n} status frames missing after {HUNG_S:g} s"
                )
            self.listen(0.02)

    def clock(self, host: secoc.HostSession) -> None:
        """The host's estimate of the node's tick from its latest SEC_TICK (of the latest report)."""
        end = time.monotonic() + HUNG_S
        while len(self.tick) < len(self.status) and time.monotonic() < end:
            self.listen(0.005)
        host.clock(int(self.tick[-1]["tick"]), self.tick_at)

    def send(self, can_id: int, data: bytes) -> bytes:
        wire = frame_packet(can_id, data)
        self.stream.send(wire)
        return wire

    def steps(self, host: secoc.HostSession, n: int = STEPS) -> bytes:
        """n authenticated steps, BURST at once after each of the node's status reports (no
        backlog on the emulated UART, and no pacing that a loaded host could break); returns the
        bytes sent.  The first of a burst names the node's tick as the host estimates it (the
        report's plus the periods since it arrived: the node image's emulated clock is the
        host's), the others the next ticks (up to 3 ahead, which the receiver allows), so the next
        burst's alive counter is at most max_delta ahead of this one's last."""
        sent = b""
        for j in range(n):
            if j % BURST == 0:
                self.clock(host)
            now = time.monotonic()
            k = host.counter_of_next(now)
            t = codec.encode(spec.THRUST, {f"thrust_{i + 1}": 1.0 for i in range(4)}, ROBOT, k).data
            s = codec.encode(spec.SERVO, {f"servo_{i + 1}": 0.1 for i in range(4)}, ROBOT, k).data
            step = frame_packet(spec.THRUST.can_id(ROBOT), t) + frame_packet(spec.SERVO.can_id(ROBOT), s)
            step += frame_packet(spec.AUTH.can_id(ROBOT), host.auth(t, s, now))
            seen = len(self.status)
            self.stream.send(step)
            sent += step
            end = time.monotonic() + HUNG_S
            while j % BURST == BURST - 1 and len(self.status) == seen and time.monotonic() < end:
                self.listen(0.005)
        return sent


@contextmanager
def booted(fw, tmp_path: Path, name: str):
    port = free_port()
    with (tmp_path / f"qemu-{name}.log").open("wb") as log:
        proc = subprocess.Popen(
            qemu_command(fw, port, image="fw"), stdin=subprocess.DEVNULL, stdout=log, stderr=log
        )
        try:
            stream = SocketStream(port, 30.0)
            yield Node(stream)
            stream.close()
        finally:
            proc.kill()
            proc.wait()


def test_node_verifies_authenticated_pairs_over_serial_and_its_watchdog_expires(tmp_path: Path) -> None:
    fw = firmware("stm32f407", "f32", tmp_path, bench=True)  # QEMU models no RNG: the bench build
    assert fw.authenticated and fw.bench_weak_nonce and fw.robot_id == ROBOT
    key = load_keys(fw.key_file).for_robot(ROBOT)
    other = bytes(b ^ 0x5A for b in key)
    with booted(fw, tmp_path, "first") as node:
        node.beats(6)  # 0.6 s of the node's clock
        assert node.sec, "no SEC_STATUS beside the heartbeat"
        assert node.status[-1]["wd_state"] == spec.WD_WAITING
        first = node.sec[-1]
        assert first["flags"] & spec.SEC_AUTH and not first["flags"] & spec.SEC_NO_SESSION
        host = secoc.HostSession(key, ROBOT)
        host.adopt(first["nonce"])
        node.send(spec.SYNC.can_id(ROBOT), host.sync())  # resynchronise: the MCU draws a new nonce
        node.beats(3)
        assert node.sec[-1]["nonce"] != first["nonce"] and node.sec[-1]["rej_mac"] == 0
        host.adopt(node.sec[-1]["nonce"])
        before = len(node.status)
        recorded = node.steps(host)  # the right key: every pair verified
        node.beats(2)
        assert any(s["wd_state"] == spec.WD_ACTIVE for s in node.status[before:]), node.status[before:]
        live, tick = node.status[-1], node.tick[-1]
        # every step applied, or refused as DELAYED only: processed more than 2 ticks after the
        # tick it names, on the emulated clock (which is the host's: a loaded host can stall it)
        assert live["rej_pair"] == live["rej_crc"] == 0 and live["rej_counter"] == tick["rej_delayed"], live
        assert tick["applied"] + tick["rej_delayed"] == STEPS and tick["applied"] > 0, tick
        assert node.sec[-1]["rej_mac"] == 0 and node.sec[-1]["rej_noauth"] == 0
        node.beats(6)  # commands stop: the watchdog expires
        assert (
            node.status[-1]["wd_state"] == spec.WD_EXPIRED and node.status[-1]["fault"] & spec.FAULT_TIMEOUT
        )

        wrong = secoc.HostSession(other, ROBOT)  # another key: every pair rejected
        wrong.adopt(node.sec[-1]["nonce"])
        applied = node.tick[-1]["applied"]
        node.steps(wrong)
        node.beats(3)
        assert node.tick[-1]["applied"] == applied and node.status[-1]["wd_state"] == spec.WD_EXPIRED
        rejected = node.sec[-1]["rej_mac"] + node.status[-1]["rej_pair"]  # a MAC, or no room left
        assert node.sec[-1]["rej_mac"] > 0 and rejected >= STEPS, (node.sec[-1], node.status[-1])

        stop = codec.encode(spec.ESTOP, {"action": spec.ESTOP_STOP}, ROBOT, 0).data  # no MAC: obeyed
        node.send(spec.ESTOP.can_id(ROBOT), stop)
        plain_reset = codec.encode(spec.ESTOP, {"action": spec.ESTOP_RESET}, ROBOT, 1).data
        node.send(spec.ESTOP.can_id(ROBOT), plain_reset)  # no MAC: refused
        node.beats(3)
        assert node.status[-1]["fault"] & spec.FAULT_ESTOP and node.sec[-1]["rej_noauth"] == 1
        node.clock(host)
        node.send(spec.ESTOP.can_id(ROBOT), host.reset(time.monotonic()))
        node.beats(3)
        assert not node.status[-1]["fault"] & spec.FAULT_ESTOP
        weak = bool(node.sec[-1]["flags"] & spec.SEC_WEAK_NONCE)

    with booted(fw, tmp_path, "second") as node:  # the next boot
        node.beats(4)
        if node.sec[-1]["nonce"] in (first["nonce"], host.nonce):
            # the bench build's documented limit: on QEMU nothing survives a restart (no RNG, no
            # flash writes), so only the SysTick phase varies its nonce from boot to boot; the node
            # says so, and a host refuses it without --allow-weak-nonce (test_firmware_nonce.py
            # holds the default build to refusing sessions instead)
            assert node.sec[-1]["flags"] & spec.SEC_WEAK_NONCE
        else:  # a new nonce: the old traffic is dead
            node.stream.send(recorded)
            node.beats(4)
            refused = node.sec[-1]["rej_mac"] + node.status[-1]["rej_counter"] + node.status[-1]["rej_pair"]
            assert refused >= STEPS and node.status[-1]["wd_state"] == spec.WD_WAITING  # MAC, FRESH, DELAYED
            assert node.tick[-1]["applied"] == 0
    print(f"\nQEMU netduinoplus2: nonce from the {'fallback (no RNG modelled)' if weak else 'hardware RNG'}")
