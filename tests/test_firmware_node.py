"""The deployment image of the STM32F407 (busr-fw.elf) on QEMU: the 50 Hz loop, the protocol
receiver behind USART1 (serial transport), the command watchdog and the status heartbeat."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

from pil_support import firmware

from busr.protocol import codec, spec
from busr.protocol.serial import SER_FRAME, Deframer, frame_packet
from pil.link import SocketStream
from pil.runner import free_port, qemu_command

ROBOT = 1  # BUSR_ROBOT_ID of the default build


def _statuses(stream: SocketStream, deframer: Deframer, seconds: float) -> list[dict]:
    """Status frames of the node received within ``seconds``."""
    out, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            chunk = stream.recv(max(0.01, end - time.monotonic()))
        except TimeoutError:
            break
        for byte in chunk:
            if deframer.feed(byte) == SER_FRAME and deframer.can_id == spec.STATUS.can_id(ROBOT):
                out.append(codec.decode(spec.STATUS, deframer.data))
    return out


def _pair(counter: int) -> bytes:
    thrust = codec.encode(spec.THRUST, {f"thrust_{i + 1}": 1.0 for i in range(4)}, ROBOT, counter)
    servo = codec.encode(spec.SERVO, {f"servo_{i + 1}": 0.1 for i in range(4)}, ROBOT, counter)
    return frame_packet(spec.THRUST.can_id(ROBOT), thrust.data) + frame_packet(
        spec.SERVO.can_id(ROBOT), servo.data
    )


def test_node_reports_status_and_its_watchdog_expires_when_commands_stop(tmp_path: Path) -> None:
    fw = firmware("stm32f407", "f32", tmp_path)
    port = free_port()
    with (tmp_path / "qemu.log").open("wb") as log:
        proc = subprocess.Popen(
            qemu_command(fw, port, image="fw"), stdin=subprocess.DEVNULL, stdout=log, stderr=log
        )
        try:
            stream = SocketStream(port, 30.0)
            d = Deframer()
            first = _statuses(stream, d, 1.0)
            assert len(first) >= 3, "no 10 Hz status heartbeat"
            assert first[-1]["wd_state"] == spec.WD_WAITING
            for k in range(20):  # 0.4 s of commands at 50 Hz
                stream.send(_pair(k % spec.COUNTER_MODULO))
                time.sleep(0.02)
            live = _statuses(stream, d, 0.15)
            assert any(s["wd_state"] == spec.WD_ACTIVE for s in live), live
            stopped = _statuses(stream, d, 1.0)
            assert stopped[-1]["wd_state"] == spec.WD_EXPIRED
            assert stopped[-1]["fault"] & spec.FAULT_TIMEOUT
            stream.close()
        finally:
            proc.kill()
            proc.wait()
