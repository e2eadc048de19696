"""A keyless attacker on the command bus (docs/protocol.md, "Threat model"): the delay attack.

It holds no key and sends only what a node on the bus can: frames of our ids with a valid E2E CRC.
For each watched robot, after every SERVO_CMD it sees, it injects a plain THRUST_CMD with the next
alive counter (an attempt to displace the step waiting for its AUTH_CMD, so that the true AUTH_CMD
is refused and its freshness value stays unused); it records every step it sees (the host's
THRUST_CMD, SERVO_CMD and AUTH_CMD) and, after the AUTH_CMD of step n, replays the frames of step
n - delay in their order.  ``DelayAttack`` is the decision logic (frames in, frames to inject out);
``BusAttacker`` puts it on a python-can bus handle of its own.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import can

from busr.protocol.codec import encode
from busr.protocol.spec import AUTH, SERVO, THRUST, message_for_id

Frame = tuple[int, bytes]

ZERO_THRUST = {"thrust_1": 0.0, "thrust_2": 0.0, "thrust_3": 0.0, "thrust_4": 0.0}


@dataclass
class DelayAttack:
    """The attacker's logic for the robots ``robots``, replaying steps ``delay`` steps late."""

    robots: Iterable[int]
    delay: int
    inject_thrust: bool = True
    replay: bool = True
    steps: dict[int, list[list[Frame]]] = field(default_factory=dict)  # robot -> recorded steps
    injected: int = 0  # forged thrust frames sent
    replayed: int = 0  # recorded steps sent again

    def __post_init__(self) -> None:
        self.robots = frozenset(self.robots)
        if self.delay < 1:
            raise ValueError(f"delay: {self.delay} steps, expected >= 1")
        self._open: dict[int, list[Frame]] = {r: [] for r in self.robots}
        for r in self.robots:
            self.steps.setdefault(r, [])

    def observe(self, can_id: int, data: bytes) -> list[Frame]:
        """A frame another sender put on the bus (a CAN controller does not receive its own);
        returns the frames the attacker sends right after it."""
        data = bytes(data)
        found = message_for_id(can_id)
        if found is None or found[1] not in self.robots:
            return []
        msg, robot = found
        out: list[Frame] = []
        if msg is THRUST:
            self._open[robot] = [(can_id, data)]
        elif msg is SERVO:
            self._open[robot].append((can_id, data))
            if self.inject_thrust:
                counter = ((data[1] & 0xF) + 1) & 0xF
                out.append((THRUST.can_id(robot), encode(THRUST, ZERO_THRUST, robot, counter).data))
                self.injected += 1
        elif msg is AUTH:
            step = [*self._open[robot], (can_id, data)]
            self._open[robot] = []
            recorded = self.steps[robot]
            recorded.append(step)
            if self.replay and len(recorded) > self.delay:
                out += recorded[-1 - self.delay]
                self.replayed += 1
        return out


class BusAttacker:
    """The attack as a participant on the bus: ``react()`` reads what reached its handle and sends
    its frames at once (the stream gives it the bus after every frame the host sends: the worst
    case, an attacker that always wins the next arbitration)."""

    def __init__(self, bus: can.BusABC, attack: DelayAttack) -> None:
        self.bus = bus
        self.attack = attack

    def react(self) -> None:
        while (msg := self.bus.recv(timeout=0.0)) is not None:
            if msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame:
                continue
            for can_id, data in self.attack.observe(msg.arbitration_id, bytes(msg.data)):
                self.bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))
