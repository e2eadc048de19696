"""The host's start-up handshake with a live authenticated node: wait for its first believed status
report (busr.protocol.report: SEC_MAC verifies with the robot's key), send an AUTH_SYNC over the
announced nonce, and adopt the nonce of the next believed report.  No report verifies: the key is
not the robot's (a one-line ConfigError, before any command goes out; a forged SEC_STATUS cannot
hide it).  A robot whose nonce is WEAK_NONCE is refused unless ``allow_weak``."""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

import can

from bus.can_bus import frame
from busr.errors import ConfigError
from busr.protocol.keys import load_keys
from busr.protocol.report import Report, ReportCheck
from busr.protocol.secoc import HostSession
from busr.protocol.spec import SEC_WEAK_NONCE, SYNC


@dataclass
class LiveSession:
    """A resynchronised session with a live robot and the check of its status reports."""

    session: HostSession
    check: ReportCheck
    report: Report  # the believed report that brought the session's nonce


def next_report(
    bus: can.BusABC, check: ReportCheck, deadline: float, not_nonce: int | None = None
) -> Report | None:
    """The robot's next believed report with a session (and a nonce other than ``not_nonce``)."""
    while (left := deadline - time.monotonic()) > 0:
        msg = bus.recv(timeout=min(left, 0.05))
        if msg is None or msg.is_extended_id:
            continue
        r = check.feed(msg.arbitration_id, bytes(msg.data))
        if r is not None and r.nonce is not None and r.nonce != not_nonce:
            return r
    return None


def live_session(
    bus: can.BusABC, key: bytes, robot: int, source: str, timeout: float = 1.0, allow_weak: bool = False
) -> LiveSession:
    """A resynchronised session with robot ``robot`` on ``bus`` (its report comes every 100 ms)."""
    s = HostSession(key, robot)
    check = ReportCheck(key, robot)
    first = next_report(bus, check, time.monotonic() + timeout)
    if first is None:
        if check.refused:
            raise ConfigError(
                f"auth: no status report of robot {robot} verifies with the key for robot {robot} in "
                f"{source}: it is not the one built into its firmware"
            )
        raise ConfigError(
            f"auth: no status report from robot {robot} within {timeout:g} s "
            "(is it on, authenticated firmware?)"
        )
    if first.flags & SEC_WEAK_NONCE and not allow_weak:
        raise ConfigError(
            f"auth: robot {robot} reports WEAK_NONCE (its nonce did not come from a working RNG, so recorded "
            "traffic may verify again after a reset); refused (--allow-weak-nonce: on a bench only)"
        )
    assert first.nonce is not None
    s.clock(first.tick, time.monotonic())
    s.adopt(first.nonce)
    bus.send(frame(SYNC.can_id(robot), s.sync()))
    check.synced(first.nonce)
    fresh = next_report(bus, check, time.monotonic() + timeout, not_nonce=first.nonce)
    if fresh is None or fresh.nonce is None:
        raise ConfigError(
            f"auth: robot {robot} did not take the AUTH_SYNC within {timeout:g} s (no new nonce)"
        )
    s.clock(fresh.tick, time.monotonic())  # the MCU's tick, which the freshness of commands follows
    s.adopt(fresh.nonce)
    return LiveSession(s, check, fresh)


def auth_argument(p: argparse.ArgumentParser, what: str = "every command pair", live: bool = True) -> None:
    """The --auth option of a command that sends commands (and, to a live robot, --allow-weak-nonce)."""
    p.add_argument(
        "--auth",
        metavar="KEYS",
        help=f"authenticate {what} (AES-128-CMAC, docs/protocol.md) with the robot keys of this key "
        'file (busr keys new) or of env:NAME (NAME="1=HEX,2=HEX"); the robots\' firmware must hold '
        "the same keys: a robot whose status report does not verify with its key is an error",
    )
    if not live:
        return
    p.add_argument(
        "--allow-weak-nonce",
        action="store_true",
        help="with --auth: accept a robot that reports WEAK_NONCE (no working RNG: its nonces may "
        "repeat after a reset, so recorded traffic may verify again); for a bench only",
    )


def auth_keys(args: argparse.Namespace):
    """The keys of --auth, or None."""
    auth = getattr(args, "auth", None)
    if auth is not None and not auth.strip():
        raise ConfigError("auth: empty; give a key file (busr keys new) or env:NAME")
    return load_keys(auth) if auth else None
