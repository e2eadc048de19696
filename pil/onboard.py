"""Host side of the on-board controller mode of the STM32F407 (``busr-onboard.elf``).

The Jetson (or a test) uploads the robot's typed parameters once and streams its typed inputs,
both as raw bits in the PIL wire layout (``sil.layout``) and in the PIL frames of
``pil.link``; the MCU steps the generated controller in its 50 Hz loop on the latest inputs and
answers every tick with a telemetry frame (firmware/stm32f407/onboard.h).  The serial protocol's
status heartbeat shares the UART; ``poll`` returns both kinds.
"""

from __future__ import annotations

import struct
import time
from dataclasses import dataclass

from busr.control.controller import RobotInputs, RobotParams
from busr.numeric.backends import Backend
from busr.protocol import spec
from pil.link import ERRORS, Link, LinkError, encode_frame
from pil.runner import check_hello
from sil.layout import WireLayout, wire_layout

TELEMETRY = struct.Struct("<cIIBB8H")  # 't', tick, input seq, safe reason, flags, 8 pulses (us)
STEPPED = 1  # busr_step ran this tick
RESET = 2  # the controller state was reset to the initial state before the step
TIMEOUT_TICKS = spec.DEFAULT_TIMEOUT_PERIODS  # inputs older than this many loop periods: safe state

# safe reasons (safe_reason_t of firmware/stm32f407/board.h)
SAFE_NONE, SAFE_BOOT, SAFE_TIMEOUT, SAFE_ESTOP, SAFE_CONTROLLER, SAFE_FAULT = range(6)


@dataclass(frozen=True)
class Telemetry:
    tick: int  # loop tick (20 ms)
    seq: int  # sequence number of the inputs the tick used
    reason: int  # SAFE_*: SAFE_NONE when the controller's outputs drive the PWM
    flags: int  # STEPPED, RESET
    thrust_us: tuple[int, ...]  # compare registers read back (4)
    servo_us: tuple[int, ...]  # (4)
    result: bytes  # if stepped: the outputs then the next state, raw bits (pil.layout)

    @property
    def stepped(self) -> bool:
        return bool(self.flags & STEPPED)


@dataclass(frozen=True)
class Packet:
    """A serial protocol packet (``busr.protocol.serial``): CAN id and data bytes."""

    can_id: int
    data: bytes


def parse(frame: bytes, lay: WireLayout) -> Telemetry | Packet | None:
    """A frame from the MCU: telemetry, a protocol packet, or None for anything else."""
    if frame[:1] == b"t" and len(frame) in (TELEMETRY.size, TELEMETRY.size + lay.result_size):
        _, tick, seq, reason, flags, *us = TELEMETRY.unpack_from(frame)
        return Telemetry(tick, seq, reason, flags, tuple(us[:4]), tuple(us[4:]), frame[TELEMETRY.size :])
    if len(frame) == 10 and frame[0] < 0x20:  # CAN id LE (below 0x800) + 8 data bytes
        return Packet(frame[0] | frame[1] << 8, frame[2:])
    return None


class OnboardLink:
    """A handshaken link to the on-board controller image."""

    def __init__(self, link: Link, b: Backend, max_neighbours: int) -> None:
        self.link = link
        self.lay = wire_layout(b, max_neighbours)
        self.pending: list[Telemetry | Packet] = []

    def check_hello(self) -> None:
        """The PIL image's checks: this backend and this layout."""
        check_hello(self.link.hello, self.lay.params.b, self.lay, 1)

    def upload(self, params: RobotParams, timeout: float = 10.0) -> None:
        """Send the parameters and wait for their acknowledgement (the state is reset)."""
        self.link.stream.send(encode_frame(b"P\x00" + self.lay.params.pack(params)))
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            frame = self._frame(deadline - time.monotonic())
            if frame[:1] == b"p":
                return
            if frame[:1] == b"x":
                raise LinkError(f"the MCU rejected the parameters: {ERRORS.get(frame[1], frame[1])}")
            got = parse(frame, self.lay)
            if got is not None:
                self.pending.append(got)
        raise LinkError("no acknowledgement of the parameters")

    def send_inputs(self, seq: int, inputs: RobotInputs) -> None:
        """The latest inputs (no reply; the loop steps them and reports in its telemetry)."""
        head = b"S" + struct.pack("<IBBH", seq, 1, 0, self.lay.inputs.size)
        self.link.stream.send(encode_frame(head + self.lay.inputs.pack(inputs)))

    def poll(self, seconds: float) -> list[Telemetry | Packet]:
        """Everything the MCU sent within ``seconds`` (an 'x' reply raises LinkError)."""
        out, self.pending = self.pending, []
        end = time.monotonic() + seconds
        while True:
            left = end - time.monotonic()
            if left <= 0:
                return out
            try:
                frame = self._frame(left)
            except TimeoutError:
                return out
            if frame[:1] == b"x":
                raise LinkError(f"the MCU rejected a request: {ERRORS.get(frame[1], frame[1])}")
            got = parse(frame, self.lay)
            if got is not None:
                out.append(got)

    def _frame(self, timeout: float) -> bytes:
        return self.link._read_frame(max(timeout, 0.001))
