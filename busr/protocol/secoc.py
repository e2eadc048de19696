"""Authenticated commands (AUTOSAR SecOC style): AES-128-CMAC (NIST SP 800-38B) truncated to 48
bits over a data id, the authentic payload and the full freshness value.

Full freshness value = (session nonce, 32-bit counter).  The MCU draws the nonce from its hardware
RNG at every boot and at every authenticated resynchronisation (AUTH_SYNC) and announces it in
SEC_STATUS.  The counter is the MCU's 50 Hz tick (since power-up, in its status report) at the time
the host sent the message: it must rise with every accepted message and lie at most
``DEFAULT_WINDOW`` ticks behind the MCU's tick when it arrives (else DELAYED) and at most
EARLY_TICKS ahead, so nothing recorded under an earlier nonce or counter verifies again and a
message held back and replayed later is refused.  On the bus travel the low FRESH_BITS bits
(AUTH_CMD: the alive counter + fresh_hi) or the low 4 (a RESET's counter); the receiver takes the
value nearest its tick that ends in those bits.

MAC input: data id (the CAN id of the authenticating frame, 2 bytes LE), nonce (4 bytes LE),
counter (4 bytes LE), payload.  Payloads: a step = its THRUST_CMD and SERVO_CMD frames (16
bytes); a RESET = byte 1 of its ESTOP frame (counter and action); an AUTH_SYNC = nothing, with
counter 0 (never a command's).  The MAC is the CMAC's first 6 bytes, carried little-endian from
bit 16 of the frame, so frame bytes 2..7 are those bytes in order.
"""

from __future__ import annotations

import math

from cryptography.hazmat.primitives import cmac
from cryptography.hazmat.primitives.ciphers import algorithms

from busr.protocol.codec import encode
from busr.protocol.spec import (
    AUTH,
    CONTROL_PERIOD_US,
    ESTOP,
    ESTOP_RESET,
    FRESH_BITS,
    MAC_BITS,
    SYNC,
)

KEY_BYTES = 16
MAC_BYTES = MAC_BITS // 8
U32 = 0xFFFFFFFF
DEFAULT_WINDOW = 2  # ticks (40 ms) a message may arrive after the tick its freshness names
MAX_WINDOW = 7  # a RESET carries 4 freshness bits: it is rebuilt within -8..+7 ticks of the tick
EARLY_TICKS = 3  # ticks a message's freshness may run ahead of the receiver's tick


def aes_cmac(key: bytes, msg: bytes) -> bytes:
    """The full 16-byte AES-128-CMAC of ``msg``."""
    c = cmac.CMAC(algorithms.AES(bytes(key)))
    c.update(bytes(msg))
    return c.finalize()


def mac_input(data_id: int, nonce: int, counter: int, payload: bytes) -> bytes:
    return (
        (data_id & 0xFFFF).to_bytes(2, "little")
        + (nonce & U32).to_bytes(4, "little")
        + (counter & U32).to_bytes(4, "little")
        + bytes(payload)
    )


def mac48(key: bytes, data_id: int, nonce: int, counter: int, payload: bytes) -> int:
    """The truncated MAC as the value of a 48-bit signal (frame bytes 2..7 = CMAC bytes 0..5)."""
    return int.from_bytes(aes_cmac(key, mac_input(data_id, nonce, counter, payload))[:MAC_BYTES], "little")


def nearest(tick: int, low: int, bits: int) -> int:
    """The 32-bit value nearest ``tick`` (-2**(bits-1)+1 .. 2**(bits-1) ahead, modulo 2**32)
    whose low ``bits`` bits are ``low``."""
    span = 1 << bits
    d = (low - tick) & (span - 1)
    if d > span >> 1:
        d -= span
    return (tick + d) & U32


def fresh_low(counter: int) -> tuple[int, int]:
    """(alive counter, fresh_hi) carried for a counter."""
    return counter & 0xF, (counter >> 4) & ((1 << (FRESH_BITS - 4)) - 1)


def auth_frame(key: bytes, robot: int, nonce: int, fv: int, thrust: bytes, servo: bytes) -> bytes:
    """The AUTH_CMD frame of a step with freshness counter ``fv`` for its two frames."""
    counter, hi = fresh_low(fv)
    mac = mac48(key, AUTH.can_id(robot), nonce, fv, bytes(thrust) + bytes(servo))
    return encode(AUTH, {"fresh_hi": hi, "mac": mac}, robot, counter).data


def reset_frame(key: bytes, robot: int, nonce: int, fv: int) -> bytes:
    """An authenticated ESTOP RESET with freshness counter ``fv``."""
    plain = encode(ESTOP, {"action": ESTOP_RESET, "mac": 0}, robot, fv & 0xF).data
    mac = mac48(key, ESTOP.can_id(robot), nonce, fv, plain[1:2])
    return encode(ESTOP, {"action": ESTOP_RESET, "mac": mac}, robot, fv & 0xF).data


def sync_frame(key: bytes, robot: int, nonce: int) -> bytes:
    """An AUTH_SYNC ending the session of ``nonce``."""
    return encode(SYNC, {"mac": mac48(key, SYNC.can_id(robot), nonce, 0, b"")}, robot, 0).data


class HostSession:
    """The host's side of one robot's authenticated session: the nonce the MCU announced, the MCU's
    tick it estimates (the tick of the latest believed report plus the control periods elapsed on
    the host's clock since) and the freshness of the last message sent; every message takes
    max(last + 1, the estimated tick), so it names the tick it was sent in."""

    def __init__(self, key: bytes, robot: int, period_s: float = CONTROL_PERIOD_US / 1e6) -> None:
        if len(key) != KEY_BYTES:
            raise ValueError(f"key: {len(key)} bytes, expected {KEY_BYTES}")
        self._key = bytes(key)
        self.robot = robot
        self.period_s = period_s
        self.nonce: int | None = None
        self.fv: int | None = None  # freshness of the last message sent under this nonce
        self._fv_of: dict[int, int | None] = {}  # the freshness of nonces left
        self._anchor: tuple[int, float] | None = None  # (tick, host time) of the latest report

    def __repr__(self) -> str:  # never show the key
        return f"HostSession(robot={self.robot}, nonce={self.nonce}, fv={self.fv})"

    def adopt(self, nonce: int) -> bool:
        """Take the nonce of a believed status report (busr.protocol.report); a nonce not seen
        before starts with nothing sent, one seen before resumes its own freshness.  True if it
        changed."""
        if nonce == self.nonce:
            return False
        if self.nonce is not None:
            self._fv_of[self.nonce] = self.fv
        self.nonce = nonce & U32
        self.fv = self._fv_of.get(self.nonce)
        return True

    def clock(self, tick: int, now_s: float) -> None:
        """A believed report with the MCU's ``tick`` arrived at host time ``now_s``."""
        self._anchor = (tick & U32, now_s)

    def tick(self, now_s: float) -> int:
        """The MCU's tick estimated at host time ``now_s``."""
        if self._anchor is None:
            raise RuntimeError("no tick: no status report of the MCU has been believed")
        tick, t0 = self._anchor
        return (tick + max(0, math.floor((now_s - t0) / self.period_s + 1e-6))) & U32

    def _peek(self, now_s: float) -> int:
        if self.nonce is None:
            raise RuntimeError("no session: the MCU's nonce (SEC_STATUS) has not been seen")
        est = self.tick(now_s)
        if self.fv is None:
            return est
        nxt = (self.fv + 1) & U32
        return est if (est - nxt) & U32 < 1 << 31 else nxt

    def _next(self, now_s: float) -> int:
        self.fv = self._peek(now_s)
        return self.fv

    def auth(self, thrust: bytes, servo: bytes, now_s: float) -> bytes:
        """The AUTH_CMD frame, sent at host time ``now_s``, of the step whose frames are
        ``thrust`` and ``servo``; their alive counter must be ``counter_of_next(now_s)``."""
        return auth_frame(self._key, self.robot, self.nonce or 0, self._next(now_s), thrust, servo)

    def counter_of_next(self, now_s: float) -> int:
        """The alive counter the step sent at ``now_s`` must carry (bits 0..3 of its freshness)."""
        return self._peek(now_s) & 0xF

    def reset(self, now_s: float) -> bytes:
        return reset_frame(self._key, self.robot, self.nonce or 0, self._next(now_s))

    def sync(self) -> bytes:
        if self.nonce is None:
            raise RuntimeError("no session: the MCU's nonce (SEC_STATUS) has not been seen")
        return sync_frame(self._key, self.robot, self.nonce)
