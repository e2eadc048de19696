"""The CLI's serial link against the real firmware: the STM32F407 command node (busr-fw.elf, robot
1) on QEMU with USART1 on a pseudo-terminal.  ``busr bus stream straight --serial 1=PTY`` drives
it every step (robot 1's frames on its line); the node's own status frames must say that every
pair was accepted and, once the stream stops, that its watchdog expired; its receiver state in RAM
must hold every pair applied; and ``busr bus estop --serial PTY`` must zero its thruster and servo
outputs while commands go on.

QEMU's USART takes one byte per turn of QEMU's main loop (some 15-40 kB/s here), so the stream
runs unpaced: the pseudo-terminal stays full and the node gets pair after pair as fast as QEMU
delivers them, several per 20 ms tick, every one applied.  The node keeps real time in QEMU (its
heartbeat is checked: the firmware takes the nominal 168 MHz clock tree when RCC reads as zero),
so its 100 ms watchdog tolerates the emulator's scheduling hiccups."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import realtime_noise
import serial
from pil_support import firmware
from qemu_node import TIM3_CCR1, TIM4_CCR1, QemuNode, raise_priority
from serial_faults import assert_says_14_crc_rejects, corrupt_servo_frames, short_straight

from bus.can_bus import command_frames
from busr.cli.dispatch import main
from busr.protocol import codec, spec
from busr.protocol.receiver import ACCEPTED, IGNORED, REJ_CRC
from busr.protocol.serial import SER_FRAME, Deframer, frame_packet

ROBOT = 1  # BUSR_ROBOT_ID of the default build
THRUST_US_MIN, SERVO_US_NEUTRAL = 1000, 1500
TICK_US = spec.CONTROL_PERIOD_US  # the node's loop: a stall this long can cost it a pair
HUNG_S = 60.0  # only a hung emulator takes this long to show what the test waits for


@pytest.fixture(scope="module")
def fw(tmp_path_factory):
    # the plain E2E image (bench work): this tests the CLI's serial link, test_firmware_node.py the
    # authenticated default
    return firmware("stm32f407", "f32", tmp_path_factory.mktemp("fw-serial"), plain=True)


def _statuses(port: serial.Serial, seconds: float, until: int | None = None) -> list[tuple[float, dict]]:
    """The node's status frames (host arrival time, fields) for ``seconds``, or until ``until``."""
    d, out, end = Deframer(), [], time.monotonic() + seconds
    while time.monotonic() < end and (until is None or len(out) < until):
        for byte in port.read(port.in_waiting or 1):
            if d.feed(byte) == SER_FRAME and d.can_id == spec.STATUS.can_id(ROBOT):
                out.append((time.monotonic(), codec.decode(spec.STATUS, d.data)))
    return out


def _until_words(q: QemuNode, addr: int, want: list[int]) -> list[int]:
    """The registers at ``addr`` once they read ``want`` (the node's next loop passes set them;
    a loaded host only delays that); fails after ``HUNG_S``."""
    end = time.monotonic() + HUNG_S
    while (got := q.words(addr, len(want))) != want:
        assert time.monotonic() < end, f"{addr:#x} reads {got}, not {want}, after {HUNG_S:g} s"
        time.sleep(0.02)
    return got


def _node_speed(pty: str) -> float:
    """How many times faster than the host's clock the node's loop runs (from its heartbeat;
    0 without one)."""
    with serial.serial_for_url(pty, baudrate=spec.SERIAL_BAUD, timeout=0.01) as port:
        port.reset_input_buffer()
        beats = _statuses(port, 1.5)
    if len(beats) < 5:
        return 0.0  # no heartbeat
    interval = (beats[-1][0] - beats[1][0]) / (len(beats) - 2)
    return spec.STATUS_PERIOD_US * 1e-6 / interval


def test_streaming_straight_over_serial_to_the_node_on_qemu(fw, tmp_path: Path) -> None:
    # the node's clock is the host's (pil.runner.icount): a host that stalls QEMU past the node's
    # watchdog makes it expire mid-stream; a sibling process measures such stalls meanwhile
    with realtime_noise.During(raise_priority) as during, QemuNode(fw, tmp_path) as q:
        speed = _node_speed(q.pty)
        ignored_before = q.rx_state().count[IGNORED]  # QemuNode's probe frames
        out = tmp_path / "stream.json"
        argv = [
            "bus",
            "stream",
            "straight",
            "--serial",
            f"{ROBOT}={q.pty}",
            "--json",
            str(out),
            "--no-compare",
        ]
        run = subprocess.run(  # as a user runs it, at the node's priority (see qemu_node)
            [sys.executable, "-m", "busr", *argv], capture_output=True, text=True, preexec_fn=raise_priority
        )
        st = q.rx_state()
    node = json.loads(out.read_text())["serial"]["devices"][str(ROBOT)] if out.exists() else {}
    if not (0.7 < speed < 1.4 and run.returncode == 0 and node.get("accepted_everything")):
        realtime_noise.skip_if_stalled(
            during.noise,
            TICK_US,
            "the node's 20 ms loop",
            f"the node ran at {speed:.2f} x real time, the stream exited {run.returncode}, "
            f"{node.get('expired_during_stream')} watchdog expiries, "
            f"rejects {node.get('rejects_during_stream')}",
        )
    assert 0.7 < speed < 1.4, speed  # the node's 100 ms heartbeat takes 100 ms
    assert run.returncode == 0, run.stderr
    report = json.loads(out.read_text())
    assert report["frames"]["commands_sent"] == 3000 * 2  # robot 1's: the only robot on a line
    mine = report["pairs"]["by_robot"][str(ROBOT)]
    assert (mine["line"], mine["sent"], mine["applied"]) == (q.pty, 3000, 3000)
    assert report["delivered"] and report["problems"] == []
    assert "Delivered: every pair sent was applied and every node confirmed it" in run.stdout
    devices = report["serial"]["devices"]
    assert list(devices) == [str(ROBOT)]  # robots 2 and 3 have no node on this line
    node = devices[str(ROBOT)]
    # the node's own status frames: every pair accepted, then the watchdog
    assert node["accepted_everything"], node
    assert node["active_during_stream"] >= 10  # 100 ms heartbeats over the seconds of the stream
    assert node["active_during_stream"] + node["waiting_during_stream"] == node["during_stream"]
    assert node["expired_during_stream"] == 0 and node["flags_during_stream"] == []
    assert not any(node["rejects_during_stream"].values())
    assert node["watchdog_after_stream"] == "EXPIRED"
    assert node["after_stream"]["fault"] & spec.FAULT_TIMEOUT
    (line,) = report["serial"]["lines"]
    assert line["robots"] == [ROBOT] and line["framing_errors"] == {"cobs": 0, "length": 0, "crc": 0}
    # what the node holds in RAM: every pair of robot 1 applied (only its frames are on its line)
    assert st.applied == 3000
    assert st.count[ACCEPTED] == 6000 and st.count[IGNORED] == ignored_before
    assert sum(st.count[i] for i in range(IGNORED + 1, len(st.count))) == 0
    assert st.timeouts == 1  # only the one after the stream


def test_a_stream_whose_pairs_the_node_rejects_exits_1_saying_how_many(fw, tmp_path, monkeypatch, capsys):
    """14 of robot 1's servo frames reach the node with a flipped bit (its E2E CRC-8 fails; the
    host's local model saw them intact): the node's status frames say so and the stream exits 1.
    The last corrupted frame is at step 140 of 300: the node's cumulative reject count is in its
    status frames long before the stream ends, whatever backlog a starved QEMU still holds then."""
    corrupt_servo_frames(monkeypatch, robot=ROBOT, every=10, count=14)
    with QemuNode(fw, tmp_path) as q:
        out = tmp_path / "stream.json"
        argv = ["bus", "stream", "--config", short_straight(tmp_path, 6.0), "--serial", f"{ROBOT}={q.pty}"]
        assert main([*argv, "--json", str(out), "--no-compare"]) == 1
        err = capsys.readouterr().err
        (problem,) = json.loads(out.read_text())["problems"]
        assert f"busr: bus stream: {problem}" in err.splitlines()
        assert_says_14_crc_rejects(problem, q.pty, 300)
        st = q.rx_state()  # what the node holds: the 14 pairs not applied (more if the host paused)
        assert st.count[REJ_CRC] == 14 and st.applied <= 300 - 14


def test_an_estop_over_serial_zeroes_the_nodes_outputs_while_commands_go_on(fw, tmp_path: Path) -> None:
    with QemuNode(fw, tmp_path) as q:
        interval = spec.CONTROL_PERIOD_US * 1e-6
        stop = threading.Event()

        def commands() -> None:  # 2 N and 0.1 rad on every channel, one pair per node tick
            with serial.serial_for_url(q.pty, baudrate=spec.SERIAL_BAUD) as port:
                k = 0
                while not stop.is_set():
                    msgs, _ = command_frames(ROBOT, [2.0] * 4, [0.1] * 4, k % 16)
                    port.write(b"".join(frame_packet(m.arbitration_id, bytes(m.data)) for m in msgs))
                    k += 1
                    time.sleep(interval)

        sender = threading.Thread(target=commands, daemon=True)
        sender.start()
        try:
            thrust = _until_words(q, TIM3_CCR1, [THRUST_US_MIN + 526] * 4)  # 2 N of 3.8 N over 1000 us
            servo = q.words(TIM4_CCR1, 4)
            assert servo == [SERVO_US_NEUTRAL + 64] * 4, (thrust, servo)  # 0.1 rad at 636 us/rad
            assert main(["bus", "estop", "--robot", str(ROBOT), "--serial", q.pty]) == 0
            _until_words(q, TIM3_CCR1, [THRUST_US_MIN] * 4)  # zero thrust
            assert q.rx_state().estop == 1  # by the e-stop, not by a gap in the commands
            with serial.serial_for_url(q.pty, baudrate=spec.SERIAL_BAUD, timeout=0.01) as port:
                port.reset_input_buffer()
                beats = _statuses(port, HUNG_S, until=3)  # 3 heartbeats of the node, commands going on
            assert len(beats) == 3 and all(s["fault"] & spec.FAULT_ESTOP for _, s in beats)
            assert q.words(TIM3_CCR1, 4) == [THRUST_US_MIN] * 4  # still zero thrust
            assert q.words(TIM4_CCR1, 4) == [SERVO_US_NEUTRAL] * 4  # neutral servos
        finally:
            stop.set()
            sender.join(5)
