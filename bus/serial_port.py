"""The serial transport on a real port: the protocol's frames (``busr.protocol.serial``: 0x00,
COBS(CAN id, data, CRC-16), 0x00) written to and read from a pyserial port.

``port`` is anything pyserial's ``serial_for_url`` opens: a device (``/dev/ttyUSB0``,
``/dev/ttyTHS1``, a pseudo-terminal ``/dev/pts/3``, ``COM4``), ``socket://host:port`` (a TCP
serial bridge, QEMU's ``-serial tcp:...``) or ``loop://``.  Frames come back as ``can.Message``
objects, so the CAN tools of ``bus.can_bus`` (``describe``, logs) work on them unchanged.
"""

from __future__ import annotations

import re
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import can

from busr.errors import ConfigError
from busr.protocol.serial import SER_COBS, SER_CRC, SER_FRAME, SER_LENGTH, Deframer, frame_packet
from busr.protocol.spec import SERIAL_BAUD

MAX_BAUD = 12_000_000  # the fastest USB serial bridges (FTDI FT232H); termios takes no more than int32


def check_baud(baud: int) -> int:
    """``baud`` if in 1..MAX_BAUD, else a one-line ``ConfigError``."""
    if not 0 < baud <= MAX_BAUD:
        raise ConfigError(f"baud: must be in 1..{MAX_BAUD}, got {baud}")
    return baud


@dataclass(frozen=True)
class SerialOptions:
    port: str
    baud: int = SERIAL_BAUD
    robots: tuple[int, ...] | None = None  # the robots whose frames this line carries (None: all)

    def carries(self, robot: int) -> bool:
        return self.robots is None or robot in self.robots

    def __str__(self) -> str:
        who = "" if self.robots is None else f" (robot {', '.join(map(str, self.robots))})"
        return f"serial {self.port}{who} at {self.baud} baud"


def parse_line(text: str, baud: int = SERIAL_BAUD) -> SerialOptions:
    """``PORT`` (every robot's frames) or ``R=PORT`` (robot R's frames only)."""
    m = re.fullmatch(r"(\d+)=(.+)", text)
    if not m:
        return SerialOptions(text, baud)
    return SerialOptions(m.group(2), baud, (int(m.group(1)),))


class SerialLink:
    """An open serial port speaking the protocol's framing."""

    def __init__(self, opts: SerialOptions) -> None:
        import serial

        check_baud(opts.baud)
        try:
            self.port = serial.serial_for_url(opts.port, baudrate=opts.baud, timeout=0, write_timeout=5.0)
        except (serial.SerialException, ValueError, OverflowError, OSError) as e:
            raise ConfigError(f"serial: cannot open {opts.port}: {e}") from None
        self.opts = opts
        self.deframer = Deframer()
        self.bytes_sent = 0
        self._queue: list[can.Message] = []
        self._synced = False  # bytes before the first 0x00 are the tail of a frame sent before we listened
        self.port.reset_input_buffer()  # frames from before this run are not ours

    def write(self, wire: bytes) -> None:
        import serial

        try:
            self.port.write(wire)
        except serial.SerialTimeoutException:
            raise ConfigError(f"serial: {self.opts.port} takes no more bytes (nothing reading it?)") from None
        self.bytes_sent += len(wire)

    def send(self, m: can.Message) -> bytes:
        """Frame and write one message; returns the bytes written."""
        wire = frame_packet(m.arbitration_id, bytes(m.data))
        self.write(wire)
        return wire

    def receive(self, timeout: float = 0.0) -> list[can.Message]:
        """The frames that arrived (waiting up to ``timeout`` s for the first byte), time-stamped
        with the host clock and marked as received."""
        end = time.monotonic() + timeout
        out: list[can.Message] = []
        while True:
            chunk = self.port.read(self.port.in_waiting or 1)
            if not self._synced and chunk:
                start = chunk.find(0)
                self._synced = start >= 0
                chunk = chunk[start:] if self._synced else b""
            for byte in chunk:
                if self.deframer.feed(byte) == SER_FRAME:
                    d = self.deframer
                    out.append(
                        can.Message(
                            timestamp=time.time(),
                            arbitration_id=d.can_id,
                            data=d.data,
                            dlc=len(d.data),
                            is_extended_id=False,
                            is_rx=True,
                            channel=self.opts.port,
                        )
                    )
            if out or (not chunk and time.monotonic() >= end):
                return out
            if not chunk:
                time.sleep(0.001)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """One frame, like python-can's ``BusABC.recv`` (None after ``timeout`` s without one)."""
        if not self._queue:
            self._queue = self.receive(float("inf") if timeout is None else timeout)
        return self._queue.pop(0) if self._queue else None

    def drain(self) -> None:
        """Wait until the bytes written have left (tcdrain on a tty)."""
        self.port.flush()

    @property
    def framing_errors(self) -> dict[str, int]:
        c = self.deframer.count
        return {"cobs": c[SER_COBS], "length": c[SER_LENGTH], "crc": c[SER_CRC]}

    def close(self) -> None:
        try:
            self.port.flush()
        finally:
            self.port.close()


@contextmanager
def opened_serial(opts: SerialOptions) -> Iterator[SerialLink]:
    link = SerialLink(opts)
    try:
        yield link
    finally:
        link.close()
