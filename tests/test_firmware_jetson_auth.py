"""busr-jetson's deployment mode, built with a robot key, against a simulated MCU (the generated C
receiver in authenticated mode) on a pseudo-terminal: the start-up AUTH_SYNC handshake, every
command pair of a closed-loop run authenticated and applied (its freshness following the MCU's
reported tick), and a one-line error when the MCU holds another key (none of its status reports
verifies)."""

from __future__ import annotations

import os
import subprocess
import threading
import time
import tty
from pathlib import Path

from pil_support import need_toolchain

from busr.cli.dispatch import main
from busr.numeric.backends import make_backend
from busr.protocol import spec
from busr.protocol.keys import load_keys
from busr.protocol.receiver import ACCEPTED, RxConfig, status_report
from busr.protocol.serial import SER_FRAME, Deframer, frame_packet
from busr.scenario.files import load_scenario, scenario_path
from codegen.config_file import read_config_file
from codegen.targets import resolve
from pil.build import build_firmware
from pil.link import Link, PipeStream
from pil.runner import LinkDevice
from pil.toolchain import require
from sil.protocol_c import CReceiver
from sil.runner import closed_loop

ROBOT = 2


class SerialMcu(threading.Thread):
    """The MCU side of a pty: deframes packets into an authenticated receiver, sends its
    authenticated status report every 20 ms, draws a new nonce whenever a SYNC ended the session."""

    def __init__(self, key: bytes) -> None:
        super().__init__(daemon=True)
        self.master, slave = os.openpty()
        tty.setraw(slave)
        self.path = os.ttyname(slave)
        self.slave = slave
        self.rx = CReceiver(RxConfig(ROBOT, key=key))
        self.rx.session(int.from_bytes(os.urandom(4), "little"))
        self.results: list[tuple[int, int]] = []
        self.stop = threading.Event()
        self.received = 0  # bytes and ...
        self.pairs = 0  # ... AUTH_CMD frames received: the MCU's clock (below)

    def run(self) -> None:
        d = Deframer()
        next_status = 0.0
        os.set_blocking(self.master, False)
        while not self.stop.is_set():
            try:
                chunk = os.read(self.master, 4096)
            except BlockingIOError:
                chunk = b""
            except OSError:
                return
            for b in chunk:
                # the MCU's clock: one control period per pair received (the Jetson's loop sends
                # one per period) plus the line time of the bytes it has received (10 bits each
                # at the protocol's baud rate), so a loaded host that delays the Jetson's writes
                # neither ages a pair between its frames nor delays its freshness
                self.received += 1
                line = self.received * 10_000_000 // spec.SERIAL_BAUD
                now = (self.pairs * spec.CONTROL_PERIOD_US + line) & 0xFFFFFFFF
                if d.feed(b) == SER_FRAME:
                    self.results.append((d.can_id, self.rx.frame(now, d.can_id, d.data)))
                    self.pairs += d.can_id == spec.AUTH.can_id(ROBOT)
            if not self.rx.state.session:
                self.rx.session(int.from_bytes(os.urandom(4), "little"))
            if time.monotonic() >= next_status:
                next_status = time.monotonic() + 0.02
                for can_id, data in status_report(self.rx):
                    os.write(self.master, frame_packet(can_id, data))
            if not chunk:
                time.sleep(0.001)

    def close(self) -> None:
        self.stop.set()
        self.join(timeout=5)
        os.close(self.master)
        os.close(self.slave)


def _jetson(fw, mcu: SerialMcu) -> subprocess.Popen:
    cmd = [require("jetson").emulator, str(fw.image("jetson")), "--robot", str(ROBOT), "--serial", mcu.path]
    return subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def test_jetson_authenticates_every_pair_and_refuses_to_start_with_another_key(tmp_path: Path) -> None:
    need_toolchain("jetson")
    keys = tmp_path / "robots.keys"
    assert main(["keys", "new", "--robot", str(ROBOT), "--out", str(keys)]) == 0
    fw = build_firmware(
        *resolve("jetson", "f64"), tmp_path / "fw", read_config_file(scenario_path("straight")),
        robot_id=ROBOT, key_file=keys,
    )  # fmt: skip
    assert fw.authenticated
    key = load_keys(str(keys))[ROBOT]

    mcu = SerialMcu(key)
    mcu.start()
    proc = _jetson(fw, mcu)
    try:
        link = Link(PipeStream(proc))
        link.handshake(30.0)  # the deployment mode serves PIL requests once the MCU handshake passed
        device = LinkDevice(link, make_backend("f64"), fw, "jetson")
        cfg = load_scenario("straight")
        r = closed_loop(cfg, make_backend("f64"), cfg.controller, "limited", device, max_steps=10)
        link.request(b"Q\x00")
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
        mcu.close()
    assert r.mismatches == 0
    auth = [res for cid, res in mcu.results if cid == spec.AUTH.can_id(ROBOT)]
    assert len(auth) == 10 * cfg.n and set(auth) == {ACCEPTED}  # a pair after every robot's step
    assert mcu.rx.state.applied == 10 * cfg.n
    assert (spec.SYNC.can_id(ROBOT), ACCEPTED) in mcu.results
    assert {cid for cid, _ in mcu.results} == {
        m.can_id(ROBOT) for m in (spec.THRUST, spec.SERVO, spec.AUTH, spec.SYNC)
    }
    assert {res for _, res in mcu.results} == {ACCEPTED}

    wrong = SerialMcu(bytes(b ^ 1 for b in key))
    wrong.start()
    proc = _jetson(fw, wrong)
    try:
        _, err = proc.communicate(timeout=30)
    finally:
        wrong.close()
    assert proc.returncode == 2
    lines = err.decode().strip().splitlines()
    assert len(lines) == 1 and "holds another key" in lines[0]  # no report of its verifies
