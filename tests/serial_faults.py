"""Faults on a serial line that only the node sees: the host's local model of the line decodes the
frames as meant, the bytes on the wire carry a flipped bit (the serial CRC-16 made anew, so the
node's deframer passes the frame to its receiver, which rejects it on its E2E CRC-8)."""

from __future__ import annotations

import re
from pathlib import Path

import can

from bus.serial_port import SerialLink
from busr.protocol import spec
from busr.scenario.files import SCENARIO_DIR


def corrupt_servo_frames(monkeypatch, robot: int, every: int, count: int) -> None:
    """Flip a bit in robot ``robot``'s servo frame of every ``every``-th step, ``count`` times."""
    original = SerialLink.send
    seen = [0]

    def send(self, m: can.Message) -> bytes:
        if m.arbitration_id == spec.SERVO.can_id(robot):
            seen[0] += 1
            if seen[0] % every == 0 and seen[0] <= every * count:
                data = bytearray(m.data)
                data[7] ^= 0x01
                m = can.Message(arbitration_id=m.arbitration_id, data=data, is_extended_id=False)
        return original(self, m)

    monkeypatch.setattr(SerialLink, "send", send)


def short_straight(tmp_path: Path, seconds: float) -> str:
    """``straight`` cut to ``seconds`` (metrics from 1 s), as a TOML file."""
    text = (SCENARIO_DIR / "straight.toml").read_text().replace("duration = 60.0", f"duration = {seconds}")
    p = tmp_path / "short.toml"
    p.write_text(text.replace("metrics_start = 5.0", "metrics_start = 1.0"))
    return str(p)


def assert_says_14_crc_rejects(problem: str, port: str, pairs: int) -> None:
    """The stream's line for robot 1 after ``corrupt_servo_frames(..., every=10, count=14)``: its
    node rejected the 14 frames on their CRC; a host that paused for longer than the node's
    watchdog on a loaded machine adds rejects and timeouts of its own, counted too."""
    m = re.fullmatch(
        rf"robot 1: its node on {re.escape(port)} rejected (\d+) frames \(crc 14((?:, [a-z]+ \d+)*)\): "
        rf"up to (\d+) of its {pairs} pairs not applied(; .*)?",
        problem,
    )
    assert m, problem
    assert m.group(1) == m.group(3) and int(m.group(1)) == 14 + sum(map(int, re.findall(r"\d+", m.group(2))))
