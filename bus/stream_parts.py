"""What the CAN stream (``bus.stream``) and the serial stream (``bus.serial_stream``) share: the
receiver models, the counts of a stream, the step clock and the tamper hook of tests."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import can

from busr.protocol.receiver import ACCEPTED, IGNORED, RESULT_NAMES, Receiver, RxConfig
from busr.protocol.spec import AUTH, SERVO, THRUST, message_for_id
from sil.protocol_c import CReceiver

Tamper = Callable[[int, list[can.Message]], list[can.Message]]
"""(step, the step's command frames) -> the frames actually sent (tests inject faults with it)."""


RECEIVERS = ("c", "python")



COMMANDS = (THRUST, SERVO, AUTH)  # the frames of a step's pair (AUTH_CMD only when authenticated)


@dataclass
class RobotCounts:
    """One robot's pairs and command frames: what the host sent, what its node did with them."""

    line: str | None = None  # serial: the port carrying the robot's frames (None: no line)
    pairs_sent: int = 0
    pairs_applied: int = 0
    accepted: int = 0  # its command frames its node accepted
    rejected: dict[str, int] = field(default_factory=dict)  # ... and rejected, by reason


@dataclass
class StreamCounts:
    """Every count means one thing on CAN and serial.  A pair is one robot's thrust and servo frame
    of one step (and its AUTH_CMD when authenticated); ``pairs_applied`` are the pairs the nodes
    applied (serial: the line's local model; the device's own word is in its status frames).
    ``commands_sent`` counts command frames (THRUST, SERVO, AUTH_CMD) the host put on the bus or a
    line; ``results[ACCEPTED]`` and the rejects count those frames at their own robot's node, so
    accepted + rejected = commands_sent when nothing is lost; ``results[IGNORED]`` counts frames a
    node saw that were addressed to another robot.  Control frames (AUTH_SYNC) are counted apart
    in ``control``, status frames in ``status_received``."""

    commands_sent: int = 0  # command frames the host put on the bus (or on a line)
    status_received: int = 0  # status frames the host received from the nodes
    status_crc_errors: int = 0
    clipped: int = 0  # commands saturated to the signal range by the host encoder
    results: list[int] = field(default_factory=lambda: [0] * len(RESULT_NAMES))  # see above
    status: dict[int, dict] = field(default_factory=dict)  # robot -> last decoded status
    sec_status: dict[int, dict] = field(default_factory=dict)  # robot -> last decoded SEC_STATUS
    pairs_sent: int = 0
    pairs_applied: int = 0  # summed over the nodes
    new_sessions: int = 0  # nonces the host adopted after the start (MCU resets, resyncs)
    reports_refused: int = 0  # authenticated status reports that did not verify, replayed, retired
    resyncs: int = 0  # AUTH_SYNCs the host sent by itself mid-stream (bus.resync)
    robots: dict[int, RobotCounts] = field(default_factory=dict)
    control: dict[str, list[int]] = field(default_factory=dict)  # message name -> results at its node

    @property
    def accepted(self) -> int:
        return self.results[ACCEPTED]

    @property
    def ignored(self) -> int:
        return self.results[IGNORED]

    @property
    def rejected(self) -> int:
        return sum(self.results[IGNORED + 1 :])

    def rejected_by_reason(self) -> dict[str, int]:
        return {RESULT_NAMES[i]: n for i, n in enumerate(self.results) if i > IGNORED and n}

    def robot(self, r: int) -> RobotCounts:
        return self.robots.setdefault(r, RobotCounts())

    def tally(self, robot: int, can_id: int, result: int) -> None:
        """Count the result of one frame at robot ``robot``'s node."""
        found = message_for_id(can_id)
        if result == IGNORED or found is None or found[1] != robot:
            self.results[IGNORED] += int(result == IGNORED)
            return
        if found[0] not in COMMANDS:
            self.control.setdefault(found[0].name, [0] * len(RESULT_NAMES))[result] += 1
            return
        self.results[result] += 1
        rc = self.robot(robot)
        if result == ACCEPTED:
            rc.accepted += 1
        else:
            rc.rejected[RESULT_NAMES[result]] = rc.rejected.get(RESULT_NAMES[result], 0) + 1


class StepClock:
    """Time stamps of the frames of step k (see the module docstring)."""

    def __init__(self, step: float, measured: bool) -> None:
        self.step = step
        self.measured = measured
        self.start = time.time()

    def stamp(self, k: int) -> float:
        return time.time() if self.measured else self.start + k * self.step


def make_receiver(kind: str, cfg: RxConfig) -> Receiver | CReceiver:
    """A robot's receiver model: the Python one or the generated C through cffi."""
    if kind == "python":
        return Receiver(cfg)
    return CReceiver(cfg)
