"""DBC export of the protocol (through cantools' database API), so standard CAN tools decode the bus.

One DBC message per (message, robot): ``THRUST_CMD_3`` is robot 3's thrust command, id 0x103;
``ESTOP_ALL`` is the broadcast emergency stop (robot 0).
"""

from __future__ import annotations

from collections.abc import Iterable
from decimal import Decimal
from pathlib import Path

from busr.protocol.spec import BROADCAST, ENUM, MAX_ROBOT, MESSAGES, VALUE, Message, Signal


def clean(x: float | int) -> float | int:
    """x as a DBC file should print it: an int when whole, else the shortest float (no 1.0, no
    3.8000000000000003)."""
    d = Decimal(repr(x)).normalize()
    return int(d) if d == d.to_integral_value() else float(d)


def clean_physical(s: Signal, raw: int) -> float | int:
    """raw * scale + offset in decimal arithmetic on the spec's decimal scale and offset: 7600 *
    0.0005 is 3.8, where float64 gives 3.8000000000000003."""
    return clean(float(raw * Decimal(repr(s.scale)) + Decimal(repr(s.offset))))


def _signal(s: Signal, receiver: str):
    from cantools.database.can import Signal as DbcSignal
    from cantools.database.conversion import BaseConversion

    if s.role == VALUE:
        minimum, maximum = clean_physical(s, s.raw_min), clean_physical(s, s.raw_max)
    else:
        minimum, maximum = s.raw_min, s.raw_max
    return DbcSignal(
        name=s.name,
        start=s.start,
        length=s.length,
        byte_order="little_endian",
        is_signed=s.signed,
        conversion=BaseConversion.factory(
            scale=clean(s.scale), offset=clean(s.offset), choices=dict(s.choices) if s.role == ENUM else None
        ),
        minimum=minimum,
        maximum=maximum,
        unit=s.unit or None,
        comment=s.comment or None,
        receivers=[receiver],
    )


def dbc_message_name(m: Message, robot: int) -> str:
    return f"{m.name}_ALL" if robot == BROADCAST else f"{m.name}_{robot}"


def database(robots: Iterable[int] = range(1, MAX_ROBOT + 1)):
    """A cantools Database with every message of ``robots`` (and the broadcast e-stop)."""
    from cantools.database.can import Database, Node
    from cantools.database.can import Message as DbcMessage

    robots = sorted(set(robots))
    for r in robots:
        if not 1 <= r <= MAX_ROBOT:
            raise ValueError(f"robots: id {r} outside 1..{MAX_ROBOT}")
    messages = []
    for m in MESSAGES:
        ids = ([BROADCAST] if m.role == "estop" else []) + robots
        for r in ids:
            receiver = "HOST" if m.sender == "MCU" else "MCU"
            messages.append(
                DbcMessage(
                    frame_id=m.can_id(r),
                    name=dbc_message_name(m, r),
                    length=8,
                    signals=[_signal(s, receiver) for s in m.signals],
                    comment=m.comment,
                    senders=[m.sender],
                    cycle_time=m.cycle_us // 1000 if m.cycle_us else None,
                    is_extended_frame=False,
                )
            )
    nodes = [Node("HOST", "controller side (Jetson / host)"), Node("MCU", "firmware side (STM32F407)")]
    return Database(messages=messages, nodes=nodes, version="busr-protocol")


def export_dbc(robots: Iterable[int] = range(1, MAX_ROBOT + 1)) -> str:
    """The DBC file text."""
    return database(robots).as_dbc_string()


def write_dbc(path: str | Path, robots: Iterable[int] = range(1, MAX_ROBOT + 1)) -> Path:
    p = Path(path)
    p.write_text(export_dbc(robots), encoding="utf-8")
    return p
