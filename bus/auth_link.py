"""The host's start-up handshake with a live authenticated node: wait for its SEC_STATUS, send an
AUTH_SYNC over the announced nonce, and adopt the nonce the node draws next.  A node that does not
take the SYNC holds another key: a one-line ConfigError, before any command goes out."""

from __future__ import annotations

import argparse
import time

import can

from bus.can_bus import frame
from busr.params import ConfigError
from busr.protocol import codec
from busr.protocol.secoc import HostSession
from busr.protocol.spec import SEC_NO_SESSION, SEC_STATUS, SYNC


def _next_nonce(bus: can.BusABC, robot: int, deadline: float, not_this: int | None = None) -> int | None:
    """The nonce of the robot's next SEC_STATUS with a session (other than ``not_this``)."""
    while (left := deadline - time.monotonic()) > 0:
        msg = bus.recv(timeout=min(left, 0.05))
        if msg is None or msg.arbitration_id != SEC_STATUS.can_id(robot) or len(msg.data) != 8:
            continue
        data = bytes(msg.data)
        if not codec.crc_ok(SEC_STATUS, robot, data):
            continue
        v = codec.decode(SEC_STATUS, data)
        if not int(v["flags"]) & SEC_NO_SESSION and int(v["nonce"]) != not_this:
            return int(v["nonce"])
    return None


def live_session(bus: can.BusABC, key: bytes, robot: int, source: str, timeout: float = 1.0) -> HostSession:
    """A resynchronised session with robot ``robot`` on ``bus`` (its SEC_STATUS comes every 100 ms)."""
    s = HostSession(key, robot)
    nonce = _next_nonce(bus, robot, time.monotonic() + timeout)
    if nonce is None:
        raise ConfigError(
            f"auth: no SEC_STATUS from robot {robot} within {timeout:g} s (is it on, authenticated firmware?)"
        )
    s.adopt(nonce)
    bus.send(frame(SYNC.can_id(robot), s.sync()))
    fresh = _next_nonce(bus, robot, time.monotonic() + timeout, not_this=nonce)
    if fresh is None:
        raise ConfigError(
            f"auth: robot {robot} refused the authentication handshake (AUTH_SYNC): the key for robot "
            f"{robot} in {source} is not the one built into its firmware"
        )
    s.adopt(fresh)
    return s


def auth_argument(p: argparse.ArgumentParser, what: str = "every command pair") -> None:
    """The --auth option of a command that sends commands."""
    p.add_argument(
        "--auth",
        metavar="KEYS",
        help=f"authenticate {what} (AES-128-CMAC, docs/protocol.md) with the robot keys of this key "
        'file (busr keys new) or of env:NAME (NAME="1=HEX,2=HEX"); the robots\' firmware must hold '
        "the same keys: a robot that refuses the start-up handshake is an error",
    )


def auth_keys(args: argparse.Namespace):
    """The keys of --auth, or None."""
    from busr.protocol.keys import load_keys

    auth = getattr(args, "auth", None)
    if auth is not None and not auth.strip():
        raise ConfigError("auth: empty; give a key file (busr keys new) or env:NAME")
    return load_keys(auth) if auth else None
