"""A software thruster/servo node on a serial line: what ``busr-fw.elf`` does with its USART, with
the generated C deframer and receiver through cffi (or the Python reference), on the host clock.

Every byte read goes to the deframer; every frame to the receiver of each robot on the line (each
ignores the others' frames); the watchdog is polled every control period and every robot's status
frame goes back every status period.  ``port`` is a pyserial port or anything with ``read(n)``
(returning what is there, possibly nothing) and ``write(data)``; ``PtyPort`` makes a
pseudo-terminal pair whose other end (``name``) a host opens like any serial device.
"""

from __future__ import annotations

import os
import select
import threading
import time
import tty
from collections.abc import Sequence

from bus.serial_stream import _make_deframer
from bus.stream_parts import make_receiver
from busr.protocol.receiver import ACCEPTED, IGNORED, RESULT_NAMES, RxConfig
from busr.protocol.serial import SER_FRAME, frame_packet
from busr.protocol.spec import CONTROL_PERIOD_US, DEFAULT_TIMEOUT_PERIODS, STATUS, STATUS_PERIOD_US


class PtyPort:
    """The node's end of a new pseudo-terminal pair (POSIX); ``name`` is the host's end."""

    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.name = os.ttyname(self.slave)

    def read(self, n: int) -> bytes:
        ready, _, _ = select.select([self.master], [], [], 0)
        return os.read(self.master, n) if ready else b""

    def write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            view = view[os.write(self.master, view) :]

    def close(self) -> None:
        os.close(self.master)
        os.close(self.slave)


class SerialNode:
    def __init__(
        self,
        port,
        robots: Sequence[int] = (1,),
        receiver: str = "c",
        timeout_periods: int = DEFAULT_TIMEOUT_PERIODS,
    ) -> None:
        self.port = port
        timeout_us = timeout_periods * CONTROL_PERIOD_US
        self.nodes = {r: make_receiver(receiver, RxConfig(r, timeout_us)) for r in robots}
        self.line = _make_deframer(receiver)
        self.t0 = time.monotonic()
        self.status_sent = 0
        self.stop = threading.Event()

    def now_us(self) -> int:
        return int((time.monotonic() - self.t0) * 1e6) & 0xFFFFFFFF

    def run(self, duration: float | None = None) -> None:
        """Serve the line until ``stop`` is set or ``duration`` seconds have passed."""
        end = None if duration is None else time.monotonic() + duration
        next_poll = next_status = 0
        while not self.stop.is_set() and (end is None or time.monotonic() < end):
            data = self.port.read(4096)
            now = self.now_us()
            for byte in data:
                if self.line.feed(byte) == SER_FRAME:
                    for rx in self.nodes.values():
                        rx.frame(now, self.line.can_id, self.line.data)
            if now >= next_poll:
                for rx in self.nodes.values():
                    rx.poll(now)
                next_poll = now + CONTROL_PERIOD_US
            if now >= next_status:
                for robot, rx in self.nodes.items():
                    self.port.write(frame_packet(STATUS.can_id(robot), rx.status()))
                    self.status_sent += 1
                next_status = now + STATUS_PERIOD_US
            if not data:
                time.sleep(0.0005)

    def output(self, robot: int) -> tuple[list[float], list[float]]:
        """What robot's node drives its thrusters and servos with (zero unless live)."""
        return self.nodes[robot].output()

    def summary(self) -> str:
        lines = [f"{self.status_sent} status frames sent"]
        for robot, rx in self.nodes.items():
            st = rx.state
            rejected = {RESULT_NAMES[i]: n for i, n in enumerate(st.count) if i > IGNORED and n}
            lines.append(
                f"  robot {robot}: {st.count[ACCEPTED]} frames accepted, {st.applied} pairs applied, "
                f"rejected {', '.join(f'{k} {v}' for k, v in rejected.items()) or 'none'}, "
                f"{st.count[IGNORED]} for other robots, {st.timeouts} watchdog timeouts"
            )
        return "\n".join(lines)
