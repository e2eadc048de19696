"""python-can transport: open a bus from the usual python-can configuration, send protocol frames,
describe received frames in physical units.

The bus is whatever python-can opens: ``interface``/``channel``/``bitrate`` when given, otherwise
python-can's own configuration: on Linux and macOS the files ``~/can.conf``, ``/etc/can.conf``,
``~/.can``, ``~/.canrc`` (on Windows ``~/can.conf``, ``can.ini``, ``%APPDATA%/can.ini``; the list
is python-can's ``can.util.CONFIG_FILES``) and the environment variables ``CAN_INTERFACE``,
``CAN_CHANNEL``, ``CAN_BITRATE`` and ``CAN_CONFIG`` (JSON).  Tests use ``interface="virtual"``.

Log files (writing and reading) are ``bus.logs``.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field

import can
import can.util

from busr.errors import ConfigError
from busr.protocol import codec
from busr.protocol.spec import (
    ESTOP,
    FAULT_NAMES,
    MAC,
    SEC_FLAG_NAMES,
    SEC_STATUS,
    SERVO,
    STATUS,
    THRUST,
    VALUE,
    Message,
    message_for_id,
)


@dataclass(frozen=True)
class BusOptions:
    interface: str | None = None
    channel: str | None = None
    bitrate: int | None = None

    @property
    def virtual(self) -> bool:
        return self.interface == "virtual"


def open_bus(opts: BusOptions, **extra: object) -> can.BusABC:
    """A python-can bus; a bus that cannot be opened is a ConfigError naming the interface."""
    kwargs: dict[str, object] = dict(extra)
    if opts.interface:
        kwargs["interface"] = opts.interface
    if opts.channel is not None:
        kwargs["channel"] = opts.channel
    if opts.bitrate:
        kwargs["bitrate"] = opts.bitrate
    try:
        return can.Bus(**kwargs)
    except (can.CanError, ValueError, ImportError, OSError, NotImplementedError) as e:
        if not opts.interface and "interface" not in kwargs and "None" in str(e):
            raise ConfigError(
                "interface: none given (--interface) and no python-can configuration found "
                f"({config_sources()})"
            ) from None
        raise ConfigError(
            f"interface: cannot open the bus ({opts.interface or 'python-can configuration'}): {e}"
        ) from None


@contextmanager
def opened(opts: BusOptions, **extra: object) -> Iterator[can.BusABC]:
    bus = open_bus(opts, **extra)
    try:
        yield bus
    finally:
        bus.shutdown()


def config_sources() -> str:
    """Where python-can looks for its configuration on this platform."""
    files = ", ".join(dict.fromkeys(can.util.CONFIG_FILES))
    return f"{files}, or the CAN_INTERFACE / CAN_CHANNEL / CAN_BITRATE / CAN_CONFIG environment variables"


def frame(can_id: int, data: bytes, timestamp: float | None = None) -> can.Message:
    m = can.Message(arbitration_id=can_id, data=data, is_extended_id=False, dlc=len(data))
    if timestamp is not None:
        m.timestamp = timestamp
    return m


def command_frames(
    robot: int, thrust: Sequence[float], servo: Sequence[float], counter: int, timestamp: float | None = None
) -> tuple[list[can.Message], int]:
    """The thrust frame then the servo frame of one step, and the clip mask (thrust bits 0..3,
    servo bits 4..7)."""
    t = codec.encode(THRUST, {s.name: v for s, v in zip(THRUST.values, thrust, strict=True)}, robot, counter)
    s = codec.encode(SERVO, {s.name: v for s, v in zip(SERVO.values, servo, strict=True)}, robot, counter)
    msgs = [frame(THRUST.can_id(robot), t.data, timestamp), frame(SERVO.can_id(robot), s.data, timestamp)]
    return msgs, t.clipped | (s.clipped << 4)


def estop_frame(robot: int, action: int, counter: int = 0) -> can.Message:
    return frame(ESTOP.can_id(robot), codec.encode(ESTOP, {"action": action}, robot, counter).data)


@dataclass
class Decoded:
    """A received frame interpreted with the spec."""

    message: Message | None
    robot: int
    values: dict[str, float | int] = field(default_factory=dict)
    crc_ok: bool = False


def interpret(msg: can.Message) -> Decoded:
    if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
        return Decoded(None, -1)
    found = message_for_id(msg.arbitration_id)
    if found is None or len(msg.data) != 8:
        return Decoded(found[0] if found else None, found[1] if found else -1)
    m, robot = found
    data = bytes(msg.data)
    return Decoded(m, robot, codec.decode(m, data), codec.crc_ok(m, robot, data))


def _fmt_value(m: Message, name: str, v: float | int) -> str:
    s = m.signal(name)
    if s.role == VALUE:
        return f"{name}={v:.4f}{(' ' + s.unit) if s.unit else ''}"
    if s.choices:
        return f"{name}={s.choices.get(int(v), f'?{int(v)}')}"
    if m is STATUS and name == "fault":
        flags = [n for bit, n in FAULT_NAMES.items() if int(v) & bit]
        return f"fault={'|'.join(flags) or '-'}"
    if m is SEC_STATUS and name == "flags":
        flags = [n for bit, n in SEC_FLAG_NAMES.items() if int(v) & bit]
        return f"flags={'|'.join(flags) or '-'}"
    if s.role == MAC or (m is SEC_STATUS and name == "nonce"):
        return f"{name}={int(v):0{s.length // 4}x}"
    return f"{name}={int(v)}"


def describe(msg: can.Message) -> str:
    """One line: time, id, message, robot, counter, CRC check, values in physical units."""
    head = f"{msg.timestamp:12.6f}  {msg.arbitration_id:03X}  "
    d = interpret(msg)
    if d.message is None or not d.values:
        name = f"{d.message.name} robot {d.robot} (length {len(msg.data)})" if d.message else "unknown"
        return head + f"{name:<22} {bytes(msg.data).hex(' ')}"
    who = "all" if d.robot == 0 else str(d.robot)
    vals = " ".join(_fmt_value(d.message, s.name, d.values[s.name]) for s in d.message.values)
    crc = "crc ok " if d.crc_ok else "CRC BAD"
    return head + f"{d.message.name + ' robot ' + who:<22} ctr {int(d.values['counter']):2d} {crc} {vals}"
