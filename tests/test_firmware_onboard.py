"""The on-board controller image of the STM32F407 (busr-onboard.elf) on QEMU: parameters once,
a stream of typed inputs over USART1, busr_step in the 50 Hz loop.  Every step's outputs and
next state must be the raw bits of the Python reference on the same inputs, and the PWM compare
registers the ticks of the command node's integer mapping; when the inputs stop, the safe state
within the watchdog timeout."""

from __future__ import annotations

import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from pil_support import firmware

from busr.control import controller
from busr.numeric.backends import make_backend
from busr.protocol import codec, spec
from busr.scenario.files import load_scenario
from busr.scenario.robot_params import robot_params
from busr.sim.sensors import make_inputs
from pil.link import Link, SocketStream
from pil.onboard import (
    SAFE_BOOT,
    SAFE_CONTROLLER,
    SAFE_NONE,
    SAFE_TIMEOUT,
    TIMEOUT_TICKS,
    OnboardLink,
    Packet,
    Telemetry,
)
from pil.runner import BOOT_TIMEOUT, free_port, qemu_command

ROBOT = 1  # BUSR_ROBOT_ID of the default build
STEPS = 40  # valid inputs streamed at 50 Hz
FAULTY = 3  # then inputs outside the position limit (the controller reports FAULT_INPUT)
HUNG_S = 60.0  # only a hung emulator takes this long to send what the test waits for


THRUST_RAW_MAX = spec.THRUST.signal("thrust_1").raw_max  # the code of 3.8 N: 2000 us
SERVO_CODES_PER_RAD = spec.SERVO.signal("servo_1").codes_per_unit
SERVO_US_PER_RAD = 636  # firmware/stm32f407/board.h: the servo's calibration, hardware


def _thrust_us(code: int) -> int:
    """firmware/stm32f407/pwm.c pwm_thrust_code_us, then the ESC clamp."""
    us = 1000 if code <= 0 else 1000 + (code * 1000 + THRUST_RAW_MAX // 2) // THRUST_RAW_MAX
    return min(max(us, 1000), 2000)


def _servo_us(code: int) -> int:
    """pwm_servo_code_us (C division truncates toward zero), then the servo clamp."""
    n = code * SERVO_US_PER_RAD * 2 + (SERVO_CODES_PER_RAD if code >= 0 else -SERVO_CODES_PER_RAD)
    delta = abs(n) // (2 * SERVO_CODES_PER_RAD) * (1 if n >= 0 else -1)
    return min(max(1500 + delta, 1000), 2000)


def _pulses(b, out: controller.RobotOutputs) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """The compare registers the command node would drive from these outputs (Jetson quantising)."""
    if out.fault:
        return (1000,) * 4, (1500,) * 4
    t = [
        codec.quantise(spec.THRUST.signal(f"thrust_{i + 1}"), b.to_float(v))[0]
        for i, v in enumerate(out.thrust)
    ]
    s = [
        codec.quantise(spec.SERVO.signal(f"servo_{i + 1}"), b.to_float(v))[0] for i, v in enumerate(out.servo)
    ]
    return tuple(map(_thrust_us, t)), tuple(map(_servo_us, s))


def _until(ob: OnboardLink, done: Callable[[list], bool], what: str) -> list:
    """What the MCU sends until ``done(frames)`` holds.  The MCU's own 20 ms loop sets the pace
    (a telemetry frame per tick), so a slow host only makes the wait longer; ``HUNG_S`` of the
    host's clock ends it only when the emulator stopped answering."""
    got: list = []
    end = time.monotonic() + HUNG_S
    while not done(got):
        if time.monotonic() > end:
            raise AssertionError(f"no {what} within {HUNG_S:g} s: {got[-5:]}")
        got += ob.poll(0.02)
    return got


def _stream(ob: OnboardLink, inputs: list) -> list:
    """Each input sent once the loop has stepped the one before: paced by the emulated loop's
    ticks, not by the host's clock (which a loaded host would stretch past the watchdog)."""
    got: list = []
    for k, inp in enumerate(inputs):
        ob.send_inputs(k, inp)
        got += _until(ob, lambda fs, k=k: any(_stepped(m, k) for m in fs), f"step of inputs {k}")
    return got


def _stepped(m, seq: int) -> bool:
    return isinstance(m, Telemetry) and m.stepped and m.seq == seq


def _telemetry(frames: list) -> list[Telemetry]:
    return [m for m in frames if isinstance(m, Telemetry)]


def _inputs(b, cfg, k: int) -> controller.RobotInputs:
    """Robot 1 of the straight scenario, off its vertex and moving, at step k."""
    t = k * 0.02  # the 50 Hz step
    leader = [0.1 * t, 0.1 * t, -0.05 * t]
    far = 1e4 if k >= STEPS else 0.0  # beyond pos_limit: FAULT_INPUT
    pos = [1.2 + 0.02 * k + far, -0.4 + 0.01 * k, 0.3 - 0.005 * k]
    nb = [[-1.0 + 0.1 * t, 1.0 + 0.1 * t, -0.05 * t] for _ in cfg.neighbours(0)]
    return make_inputs(b, pos, 0.2 - 0.003 * k, [0.05, -0.02, 0.01], leader, [0.1, 0.1, -0.05], nb)


def _timed_out(frames: list) -> bool:
    """A telemetry frame in the safe state of the timeout, then a status heartbeat."""
    first = next(
        (i for i, m in enumerate(frames) if isinstance(m, Telemetry) and m.reason == SAFE_TIMEOUT), None
    )
    return first is not None and any(
        isinstance(m, Packet) and m.can_id == spec.STATUS.can_id(ROBOT) for m in frames[first:]
    )


@pytest.mark.parametrize("numeric", ["f32", "fixed"])
def test_onboard_controller_matches_the_reference_and_times_out(tmp_path: Path, numeric: str) -> None:
    fw = firmware("stm32f407", numeric, tmp_path)
    b = make_backend(numeric)
    cfg = load_scenario("straight")
    params = robot_params(cfg, b, 0, cfg.controller, cfg.actuators)
    inputs = [_inputs(b, cfg, k) for k in range(STEPS + FAULTY)]
    port = free_port()
    with (tmp_path / f"qemu-onboard-{numeric}.log").open("wb") as log:
        proc = subprocess.Popen(
            qemu_command(fw, port, image="onboard"), stdin=subprocess.DEVNULL, stdout=log, stderr=log
        )
        try:
            stream = SocketStream(port, BOOT_TIMEOUT)
            link = Link(stream)
            link.handshake(BOOT_TIMEOUT)
            ob = OnboardLink(link, b, fw.max_neighbours)
            ob.check_hello()
            before = _telemetry(_until(ob, lambda fs: len(_telemetry(fs)) >= 3, "boot telemetry"))
            assert all(m.reason == SAFE_BOOT and not m.stepped for m in before)
            assert before[-1].thrust_us == (1000,) * 4 and before[-1].servo_us == (1500,) * 4
            ob.upload(params)
            got = _stream(ob, inputs)
            # the inputs stop: until the timeout's telemetry and, after it, a status heartbeat
            got += _until(ob, _timed_out, "watchdog timeout")
            stream.close()
        finally:
            proc.kill()
            proc.wait()

    tlm = [m for m in got if isinstance(m, Telemetry)]
    status = [
        codec.decode(spec.STATUS, m.data)
        for m in got
        if isinstance(m, Packet) and m.can_id == spec.STATUS.can_id(ROBOT)
    ]
    first = next(i for i, m in enumerate(tlm) if m.stepped)
    tlm = tlm[first:]
    # one frame per loop pass (TCP loses none); a tick the emulator's host took away is skipped,
    # not stepped, so the replay below sees every step; every input was stepped (see _stream)
    assert {m.seq for m in tlm if m.stepped} == set(range(STEPS + FAULTY))
    assert all(a.tick < c.tick for a, c in zip(tlm, tlm[1:], strict=False))
    assert tlm[0].flags & 2, "the first step after the parameters starts from the initial state"

    # replay: the reference on the same inputs, tick by tick, compared as raw bits
    lay = ob.lay
    s = controller.initial_state(b)
    stepped = 0
    for m in tlm:
        if not m.stepped:
            continue
        if m.flags & 2:
            s = controller.initial_state(b)
        out, s = controller.step(b, params, s, inputs[m.seq])
        assert m.result == lay.outputs.pack(out) + lay.state.pack(s), f"tick {m.tick} inputs {m.seq}"
        assert (m.thrust_us, m.servo_us) == _pulses(b, out), f"tick {m.tick} inputs {m.seq}"
        assert m.reason == (SAFE_CONTROLLER if out.fault else SAFE_NONE)
        stepped += 1
    assert stepped >= STEPS + FAULTY
    assert any(m.reason == SAFE_NONE and max(m.thrust_us) > 1000 for m in tlm), "no thrust driven"
    assert {m.seq for m in tlm if m.reason == SAFE_CONTROLLER} >= {STEPS + FAULTY - 1}

    # the stream stopped: at most TIMEOUT_TICKS + 1 steps on the last inputs, then the safe state
    last = [i for i, m in enumerate(tlm) if m.stepped and m.seq == STEPS + FAULTY - 1]
    assert len(last) <= TIMEOUT_TICKS + 1
    after = tlm[last[-1] + 1 :]
    assert after and all(m.reason == SAFE_TIMEOUT and not m.stepped for m in after)
    assert all(m.thrust_us == (1000,) * 4 and m.servo_us == (1500,) * 4 for m in after)
    assert any(st["wd_state"] == spec.WD_ACTIVE for st in status), status
    assert status[-1]["wd_state"] == spec.WD_EXPIRED and status[-1]["fault"] & spec.FAULT_TIMEOUT


def test_onboard_controller_runs_on_its_built_in_parameters(tmp_path: Path) -> None:
    """No upload: the image holds robot 1's parameters (busr_config.h, limited actuators as the
    firmware runs) and steps as soon as inputs arrive, bit for bit the reference on them."""
    fw = firmware("stm32f407", "f32", tmp_path)
    assert fw.robot_id == ROBOT and ROBOT in fw.config_robots
    b = make_backend("f32")
    cfg = load_scenario("straight")
    params = robot_params(cfg, b, 0, cfg.controller, "limited")
    inputs = [_inputs(b, cfg, k) for k in range(STEPS // 2)]
    port = free_port()
    with (tmp_path / "qemu-onboard-builtin.log").open("wb") as log:
        proc = subprocess.Popen(
            qemu_command(fw, port, image="onboard"), stdin=subprocess.DEVNULL, stdout=log, stderr=log
        )
        try:
            stream = SocketStream(port, BOOT_TIMEOUT)
            link = Link(stream)
            link.handshake(BOOT_TIMEOUT)
            ob = OnboardLink(link, b, fw.max_neighbours)
            ob.check_hello()
            got = _telemetry(_until(ob, lambda fs: len(_telemetry(fs)) >= 3, "boot telemetry"))
            assert all(m.reason == SAFE_BOOT and not m.stepped for m in got)  # no inputs yet
            got += _stream(ob, inputs)
            stream.close()
        finally:
            proc.kill()
            proc.wait()
    tlm = [m for m in got if isinstance(m, Telemetry) and m.stepped]
    assert {m.seq for m in tlm} == set(range(len(inputs))), "the image did not step without an upload"
    assert tlm[0].flags & 2
    lay = ob.lay
    s = controller.initial_state(b)
    for m in tlm:
        if m.flags & 2:
            s = controller.initial_state(b)
        out, s = controller.step(b, params, s, inputs[m.seq])
        assert m.result == lay.outputs.pack(out) + lay.state.pack(s), f"tick {m.tick} inputs {m.seq}"
        assert (m.thrust_us, m.servo_us) == _pulses(b, out)
    assert any(max(m.thrust_us) > 1000 for m in tlm), "no thrust driven"
