"""``bus send`` and ``bus estop`` confirm from the node's status that it acted.

A pair: a status received after the first pair went out says the watchdog is ACTIVE, or its TIMEOUT
flag came on since the status heard before (the watchdog was ACTIVE in between and expired: on a
busy host the node's next status can come after the pair's 100 ms; plain mode, see PairApplied),
or a believed report counts more applied pairs than the one before sending (authenticated:
SEC_TICK's applied count, under SEC_MAC).  A STOP: the status says the e-stop is latched (a STOP is re-sent
every 100 ms until then).  A RESET: the status says it is released.  For the broadcast robot 0,
every robot heard from must have acted, and at least one must be heard.  Not within the timeout:
a one-line reason (the command's exit code 1).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

from busr.protocol import codec
from busr.protocol.report import Report, ReportCheck
from busr.protocol.spec import FAULT_ESTOP, FAULT_TIMEOUT, STATUS, WD_ACTIVE, message_for_id

TIMEOUT_S = 1.0
RESEND_S = 0.1
BASELINE_S = 0.25  # how long a plain send listens for the node's status before it sends


@dataclass
class Heard:
    """A status of a robot: decoded STATUS values, and the believed report if authenticated."""

    robot: int
    status: dict
    report: Report | None = None


def confirm(
    link,
    robot: int,
    acted: Callable[[Heard], bool],
    check: ReportCheck | None = None,
    timeout: float = TIMEOUT_S,
    resend: Callable[[], None] | None = None,
) -> tuple[bool, dict[int, Heard]]:
    """Listen until every robot heard (``robot``, or any for 0) has ``acted``; (done, last heard)."""
    end = time.monotonic() + timeout
    next_send = time.monotonic() + RESEND_S
    heard: dict[int, Heard] = {}
    done: set[int] = set()
    while (now := time.monotonic()) < end:
        if resend is not None and now >= next_send:
            resend()
            next_send = now + RESEND_S
        msg = link.recv(timeout=max(0.0, min(0.02, end - now)))
        if msg is None or msg.is_extended_id:
            continue
        h = _heard(msg.arbitration_id, bytes(msg.data), robot, check)
        if h is None:
            continue
        heard[h.robot] = h
        if acted(h):
            done.add(h.robot)
        else:
            done.discard(h.robot)
        if heard and done == set(heard):
            return True, heard
    return False, heard


class PairApplied:
    """Plain mode's evidence that a pair was applied, robot by robot: a status saying ACTIVE, or
    the TIMEOUT flag (set when the watchdog expires) on where the robot's previous status heard
    had it off.  Once a robot has shown it, it stays confirmed."""

    def __init__(self) -> None:
        self.timeout_seen: dict[int, bool] = {}
        self.applied: set[int] = set()

    def __call__(self, h: Heard) -> bool:
        timeout = bool(int(h.status["fault"]) & FAULT_TIMEOUT)
        turned_on = self.timeout_seen.get(h.robot) is False and timeout
        self.timeout_seen[h.robot] = timeout
        if int(h.status["wd_state"]) == WD_ACTIVE or turned_on:
            self.applied.add(h.robot)
        return h.robot in self.applied

    def baseline(self, link, robot: int, seconds: float = BASELINE_S) -> None:
        """Hear the robot's status once before anything is sent (up to ``seconds``)."""
        end = time.monotonic() + seconds
        while (now := time.monotonic()) < end:
            msg = link.recv(timeout=max(0.0, min(0.02, end - now)))
            if msg is None or msg.is_extended_id:
                continue
            h = _heard(msg.arbitration_id, bytes(msg.data), robot, None)
            if h is not None:
                self(h)
                return


def _heard(can_id: int, data: bytes, robot: int, check: ReportCheck | None) -> Heard | None:
    if check is not None:
        r = check.feed(can_id, data)
        return None if r is None else Heard(check.robot, r.status, r)
    found = message_for_id(can_id)
    if found is None or found[0] is not STATUS or found[1] < 1 or robot not in (0, found[1]):
        return None
    if len(data) != 8 or not codec.crc_ok(STATUS, found[1], data):
        return None
    return Heard(found[1], codec.decode(STATUS, data))


def describe(heard: dict[int, Heard]) -> str:
    """What the robots last said, for the one-line reason."""
    return ", ".join(
        f"robot {r} watchdog {STATUS.signal('wd_state').choices.get(int(h.status['wd_state']), '?')}, "
        f"e-stop {'latched' if int(h.status['fault']) & FAULT_ESTOP else 'released'}"
        for r, h in sorted(heard.items())
    )
