"""The host's check of an MCU's authenticated status report (docs/protocol.md, "Threat model").

Every 100 ms an authenticated MCU sends STATUS, SEC_STATUS, SEC_TICK and SEC_MAC; SEC_MAC is
CMAC(key, its data id, nonce, tick, the bytes of the other three).  The host believes a report only
if SEC_MAC verifies with the robot's key over the last three frames it received, the report's tick
does not go back for its nonce (a recorded report of this session is refused), and the nonce is
not one the host retired (one it ended with an AUTH_SYNC the MCU took: recorded reports of an
earlier session are refused).  A nonce is adopted only from a believed report.  Frames that do
not complete a believed report are counted and otherwise ignored: a forged SEC_STATUS changes
nothing.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from busr.protocol import codec, secoc
from busr.protocol.spec import SEC_MAC, SEC_NO_SESSION, SEC_STATUS, SEC_TICK, STATUS, Message

U32 = 0xFFFFFFFF


@dataclass(frozen=True)
class Report:
    """A believed status report, decoded."""

    status: dict
    sec: dict
    tick: int
    nonce: int | None  # None: the MCU has no session (NO_SESSION)
    applied: int = 0  # command pairs applied since power-up, modulo 256 (SEC_TICK)

    @property
    def flags(self) -> int:
        return int(self.sec["flags"])


@dataclass
class ReportCheck:
    """One robot's report check on the host."""

    key: bytes = field(repr=False)
    robot: int
    retired: set[int] = field(default_factory=set)
    last_tick: dict[int, int] = field(default_factory=dict)  # nonce -> newest believed tick
    refused: int = 0  # SEC_MAC frames that did not verify, or reports replayed or retired
    believed: int = 0
    syncing: int | None = None  # the nonce of the last AUTH_SYNC sent
    _frames: dict[int, bytes] = field(default_factory=dict)

    def ids(self) -> frozenset[int]:
        return frozenset(m.can_id(self.robot) for m in (STATUS, SEC_STATUS, SEC_TICK, SEC_MAC))

    def feed(self, can_id: int, data: bytes) -> Report | None:
        """A frame from the bus; the believed report it completes (a SEC_MAC), else None."""
        data = bytes(data)
        for m in (STATUS, SEC_STATUS, SEC_TICK):
            if can_id == m.can_id(self.robot):
                self._frames[m.can_id(self.robot)] = data
                return None
        if can_id != SEC_MAC.can_id(self.robot):
            return None
        got = [self._frames.get(m.can_id(self.robot)) for m in (STATUS, SEC_STATUS, SEC_TICK)]
        self._frames.clear()
        if any(f is None or len(f) != 8 or not _crc_ok(m, self.robot, f) for m, f in zip(
            (STATUS, SEC_STATUS, SEC_TICK), got, strict=True
        )) or len(data) != 8 or not _crc_ok(SEC_MAC, self.robot, data):  # fmt: skip
            self.refused += 1
            return None
        status, sec, tick_frame = got
        s = codec.decode(SEC_STATUS, sec)
        tick_values = codec.decode(SEC_TICK, tick_frame)
        tick = int(tick_values["tick"])
        nonce = int(s["nonce"])
        mac = codec.decode(SEC_MAC, data)["mac"]
        if secoc.mac48(self.key, SEC_MAC.can_id(self.robot), nonce, tick, status + sec + tick_frame) != mac:
            self.refused += 1
            return None
        session = not int(s["flags"]) & SEC_NO_SESSION
        if session and (nonce in self.retired or tick < self.last_tick.get(nonce, 0)):
            self.refused += 1  # a recorded report: of a retired session, or older than one believed
            return None
        if session:
            self.last_tick[nonce] = tick
            if self.syncing is not None and nonce != self.syncing:  # the MCU took the SYNC
                self.retire(self.syncing)
                self.syncing = None
        self.believed += 1
        return Report(
            codec.decode(STATUS, status), s, tick, nonce if session else None, int(tick_values["applied"])
        )

    def synced(self, nonce: int) -> None:
        """An AUTH_SYNC over ``nonce`` was sent: once a report shows another nonce, it is retired."""
        self.syncing = nonce & U32

    def retire(self, nonce: int) -> None:
        """The MCU took an AUTH_SYNC over ``nonce``: reports under it are refused from now on."""
        self.retired.add(nonce & U32)


def _crc_ok(m: Message, robot: int, data: bytes) -> bool:
    return codec.crc_ok(m, robot, data)
