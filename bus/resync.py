"""When the host resynchronises an authenticated robot by itself (docs/protocol.md, "Threat model").

The host cannot see a robot's freshness counter; it sees the robot's STATUS every 100 ms.  A robot
that should be applying the host's pairs but is not (a lost nonce after a forged SEC_STATUS, a
freshness gap after an outage longer than the window, an MCU reset whose SEC_STATUS was lost) is
brought back with an AUTH_SYNC over the nonce the host holds: the MCU draws a new nonce, the host
adopts it from the next SEC_STATUS and both restart their freshness at 0.

Rule, per robot, on the host's clock (the step schedule in a stream that is not paced): a SYNC is
due when the host has been sending and either no STATUS said ACTIVE for ``stale_s`` (0.5 s), or
the latest STATUS is not ACTIVE and its reject counters (sequence/freshness and MAC) rose since
the previous one; never while the robot's e-stop is latched (a latched robot applies nothing on
purpose) and at most once per ``min_gap_s`` (0.3 s).  An attacker whose frames are refused while
the robot keeps applying the host's pairs (ACTIVE) causes no SYNC.
"""

from __future__ import annotations

from dataclasses import dataclass

from busr.protocol.spec import FAULT_ESTOP, WD_ACTIVE

STALE_S = 0.5
MIN_GAP_S = 0.3


@dataclass
class Resync:
    """The resynchronisation decision for one robot."""

    start_s: float  # host clock when the session began (the last SYNC or handshake)
    stale_s: float = STALE_S
    min_gap_s: float = MIN_GAP_S
    last_active_s: float = 0.0
    last_sync_s: float = float("-inf")
    rejects: int | None = None  # reject total of the previous STATUS
    rising: bool = False  # the latest STATUS is not ACTIVE and its rejects rose
    latched: bool = False
    syncs: int = 0

    def __post_init__(self) -> None:
        self.last_active_s = self.start_s

    def on_status(self, now_s: float, status: dict, rej_mac: int = 0) -> None:
        """A decoded STATUS frame of the robot (``rej_mac`` from its latest SEC_STATUS)."""
        total = int(status["rej_counter"]) + int(rej_mac)
        active = int(status["wd_state"]) == WD_ACTIVE
        self.latched = bool(int(status["fault"]) & FAULT_ESTOP)
        if active:
            self.last_active_s = now_s
        self.rising = not active and self.rejects is not None and total != self.rejects
        self.rejects = total

    def due(self, now_s: float) -> bool:
        """A SYNC should go out now."""
        if self.latched or now_s - self.last_sync_s < self.min_gap_s:
            return False
        return self.rising or now_s - self.last_active_s >= self.stale_s

    def new_session(self, now_s: float) -> None:
        """The host adopted a new nonce (an MCU reset or a SYNC taken): the rejects that came
        before are explained, and the robot gets ``stale_s`` to apply the new session's pairs."""
        self.last_active_s = now_s
        self.rising = False

    def synced(self, now_s: float) -> None:
        """A SYNC was sent at ``now_s``."""
        self.last_sync_s = now_s
        self.last_active_s = now_s
        self.rising = False
        self.syncs += 1
