"""The link options every ``busr bus`` command shares: a python-can bus (``--interface``,
``--channel``, ``--bitrate``) or serial lines (``--serial PORT``, ``--baud``), parsed and checked."""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from contextlib import contextmanager

from busr.errors import ConfigError
from busr.protocol.spec import (
    MAX_ROBOT,
    SERIAL_BAUD,
)

MAX_BITRATE = 1_000_000  # bit/s: CAN's highest nominal rate (ISO 11898)


def link_arguments(p: argparse.ArgumentParser) -> None:
    """Add the bus and serial options to a ``busr bus`` command."""
    g = p.add_argument_group("bus (python-can; unset options come from python-can's configuration)")
    g.add_argument("--interface", help="python-can interface: virtual, socketcan, pcan, slcan, ...")
    g.add_argument("--channel", help="channel, e.g. can0 or busr (virtual)")
    g.add_argument("--bitrate", type=int, help="bit rate (bit/s)")
    s = p.add_argument_group("serial (instead of a CAN bus: the protocol's COBS + CRC-16 framing)")
    s.add_argument(
        "--serial",
        action="append",
        metavar="PORT",
        help="serial port: /dev/ttyUSB0, /dev/ttyTHS1, /dev/pts/N, COM4, socket://HOST:PORT, ...; "
        "bus stream: R=PORT puts only robot R's frames on PORT (repeat for one line per robot)",
    )
    s.add_argument("--baud", type=int, default=SERIAL_BAUD, help="baud rate, with --serial")


def link_options(args: argparse.Namespace, many: bool = False):
    """The python-can BusOptions, or with --serial the SerialOptions of the port (``many``: the
    list of lines, ``R=PORT`` allowed)."""
    from bus.can_bus import BusOptions
    from bus.serial_port import check_baud, parse_line

    if args.serial:
        given = [f"--{n}" for n in ("interface", "channel", "bitrate") if getattr(args, n) is not None]
        if given:
            raise ConfigError(f"serial: --serial and {', '.join(given)} exclude each other (serial or CAN)")
        check_baud(args.baud)
        lines = [parse_line(text, args.baud) for text in args.serial]
        for line in lines:
            for r in line.robots or ():
                robot_id(r)
        if not many:
            if len(lines) > 1 or lines[0].robots is not None:
                raise ConfigError(
                    "serial: this command takes one PORT (R=PORT and several lines: bus stream)"
                )
            return lines[0]
        robots = [r for line in lines for r in (line.robots or ())]
        if len(set(robots)) != len(robots) or (len(lines) > 1 and any(line.robots is None for line in lines)):
            raise ConfigError("serial: each robot on one line (PORT alone carries every robot)")
        return lines
    if args.baud != SERIAL_BAUD:
        raise ConfigError("baud: only with --serial")
    if args.bitrate is not None and not 0 < args.bitrate <= MAX_BITRATE:
        raise ConfigError(f"bitrate: must be in 1..{MAX_BITRATE} bit/s (CAN's nominal), got {args.bitrate}")
    for name in ("interface", "channel"):
        value = getattr(args, name)
        if value is not None and not value.strip():
            raise ConfigError(f"{name}: empty; give a python-can {name} or leave the option out")
    return BusOptions(args.interface, args.channel, args.bitrate)


@contextmanager
def opened_link(args: argparse.Namespace) -> Iterator:
    """The bus or serial port of the command line: ``send(msg)``, ``recv(timeout)``."""
    from bus.can_bus import opened
    from bus.serial_port import SerialOptions, opened_serial

    opts = link_options(args)
    with opened_serial(opts) if isinstance(opts, SerialOptions) else opened(opts) as link:
        yield link


def link_name(args: argparse.Namespace) -> str:
    """The link of the command line in words: the serial port(s) or the python-can bus."""
    if args.serial:
        return ", ".join(args.serial)
    given = [f"{n} {getattr(args, n)}" for n in ("interface", "channel", "bitrate") if getattr(args, n)]
    return ", ".join(given) or "the bus of python-can's configuration"


def robot_id(r: int, broadcast: bool = False) -> int:
    """``r`` if it is a robot id (0, all robots, only with ``broadcast``), else a ConfigError."""
    lo = 0 if broadcast else 1
    if not lo <= r <= MAX_ROBOT:
        raise ConfigError(f"robot: id {r} outside {lo}..{MAX_ROBOT}")
    return r
