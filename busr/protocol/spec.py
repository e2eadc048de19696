"""The thruster/servo command protocol as data: the one source of the Python codec, the generated C
codec and receiver, the DBC file and docs/protocol.md.

Classic CAN 2.0A (11-bit ids), 8-byte frames, Intel (little-endian) bit numbering as in a DBC file:
a signal of ``length`` bits starting at bit ``start`` is ``(u64 >> start) & mask`` where ``u64`` is
the frame read as a little-endian 64-bit integer.  The CAN id is ``base_id + robot`` with robot ids
1..MAX_ROBOT; robot 0 addresses every robot (used by the broadcast emergency stop only).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from fractions import Fraction
from functools import cached_property

DLC = 8  # every frame carries 8 data bytes (classic CAN, no CAN FD on the STM32F407's bxCAN)
MAX_ROBOT = 15  # robot ids 1..15 on one bus; 0 = broadcast
BROADCAST = 0
COUNTER_BITS = 4  # alive counter / step sequence (E2E profile 1 style)
COUNTER_MODULO = 1 << COUNTER_BITS
CONTROL_PERIOD_US = 20_000  # h = 0.02 s (50 Hz)
DEFAULT_TIMEOUT_PERIODS = 5  # watchdog: control periods without a valid command pair
DEFAULT_MAX_DELTA = 3  # a new step may skip up to MAX_DELTA - 1 lost steps
STATUS_PERIOD_US = 100_000  # the MCU's heartbeat/status cycle
CAN_BITRATE = 500_000  # bit/s of the robot's CAN bus (bxCAN1 of the STM32F407)
SERIAL_BAUD = 921_600  # baud of the serial link (USART1 of the STM32F407, the Jetson's UART)

# roles of signals
VALUE = "value"  # a physical quantity: quantised by scale/offset, range-checked by the receiver
ENUM = "enum"  # an integer with named values (choices); values outside the choices are out of range
COUNT = "count"  # an unsigned integer (flags, saturating counters)
COUNTER = "counter"  # the alive counter / step sequence
CRC = "crc"  # the E2E CRC-8
MAC = "mac"  # a truncated AES-128-CMAC (authenticated mode): not range-checked


@dataclass(frozen=True)
class Signal:
    """One field of a frame.  ``minimum``/``maximum`` are the physical range a receiver accepts."""

    name: str
    start: int  # bit position of the LSB (Intel byte order)
    length: int
    role: str = VALUE
    signed: bool = False
    scale: float = 1.0
    offset: float = 0.0
    minimum: float | None = None
    maximum: float | None = None
    unit: str = ""
    choices: dict[int, str] = field(default_factory=dict)
    comment: str = ""

    @cached_property
    def mask(self) -> int:
        return (1 << self.length) - 1

    @cached_property
    def field_min(self) -> int:
        """Smallest raw value the field can hold."""
        return -(1 << (self.length - 1)) if self.signed else 0

    @cached_property
    def field_max(self) -> int:
        return (1 << (self.length - 1)) - 1 if self.signed else self.mask

    @cached_property
    def raw_min(self) -> int:
        """Smallest raw value in range (the receiver rejects anything below)."""
        if self.role == ENUM:
            return min(self.choices)
        if self.minimum is None:
            return self.field_min
        return _exact_raw(self, self.minimum)

    @cached_property
    def raw_max(self) -> int:
        if self.role == ENUM:
            return max(self.choices)
        if self.maximum is None:
            return self.field_max
        return _exact_raw(self, self.maximum)

    @cached_property
    def safe_raw(self) -> int:
        """The raw value an encoder sends for NaN: the in-range code nearest to physical 0."""
        r = round(-self.offset / self.scale)
        return min(max(r, self.raw_min), self.raw_max)

    @cached_property
    def range_bits(self) -> float:
        """Resolution over the range: log2 of the number of codes from minimum to maximum."""
        return math.log2(self.raw_max - self.raw_min + 1)

    def physical(self, raw: int) -> float:
        """raw * scale + offset in float64 (the C decoder computes the same expression)."""
        return raw * self.scale + self.offset

    @cached_property
    def codes_per_unit(self) -> int | None:
        """1 / scale when that is a whole number (integer-only firmware maps codes with it)."""
        f = Fraction(repr(self.scale)).limit_denominator(10**9)
        return f.denominator if f.numerator == 1 and self.role == VALUE else None

    @cached_property
    def checked(self) -> bool:
        """Whether the receiver range-checks this signal."""
        return self.role in (VALUE, ENUM) and (self.raw_min > self.field_min or self.raw_max < self.field_max)

    @property
    def wide(self) -> bool:
        """Wider than 32 bits (a 64-bit field in C)."""
        return self.length > 32


def _exact_raw(s: Signal, phys: float) -> int:
    """The raw code of a range limit, which must be an exact multiple of the scale."""
    q = (Fraction(phys) - Fraction(s.offset)) / Fraction(s.scale)
    r = round(q)
    if abs(q - r) > Fraction(1, 10**6):
        raise ValueError(f"{s.name}: range limit {phys} is not a multiple of the scale {s.scale}")
    return int(r)


@dataclass(frozen=True)
class Message:
    """One frame type.  ``e2e``: byte 0 is the CRC-8 and bits 8..11 the alive counter."""

    name: str  # DBC message name stem (the robot id is appended)
    c_name: str  # C identifier stem
    base_id: int
    role: str  # "estop", "thrust", "servo" or "status"
    sender: str  # "HOST" (controller side) or "MCU" (firmware side)
    signals: tuple[Signal, ...]
    cycle_us: int | None = None
    comment: str = ""

    def can_id(self, robot: int) -> int:
        if not 0 <= robot <= MAX_ROBOT:
            raise ValueError(f"robot: id {robot} outside 0..{MAX_ROBOT}")
        return self.base_id + robot

    def signal(self, name: str) -> Signal:
        for s in self.signals:
            if s.name == name:
                return s
        raise KeyError(name)

    @cached_property
    def values(self) -> tuple[Signal, ...]:
        """The signals a user sets (not the CRC or counter)."""
        return tuple(s for s in self.signals if s.role not in (COUNTER, CRC))

    @cached_property
    def used_mask(self) -> int:
        """Bits covered by a signal; the rest are reserved and must be zero."""
        m = 0
        for s in self.signals:
            m |= s.mask << s.start
        return m


def _e2e(counter: str = "alive counter") -> tuple[Signal, Signal]:
    return (
        Signal(
            "crc", 0, 8, CRC, comment="CRC-8 SAE J1850 over the data id (the CAN id, 2 bytes LE), bytes 1..7"
        ),
        Signal("counter", 8, COUNTER_BITS, COUNTER, comment=counter),
    )


STEP_COUNTER = "alive counter = step sequence: the thrust and servo frames of one step carry the same value"


THRUST_SCALE = 0.0005  # N per LSB: 7600 codes over 0..3.8 N (12.9 bits)
THRUST_MAX = 3.8
SERVO_SCALE = 0.0002  # rad per LSB: 5237 codes over +-0.5236 rad (12.4 bits)
SERVO_MAX = 0.5236  # pi/6 = 0.52359878 rounded up to the LSB

MAC_BITS = 48  # AES-128-CMAC truncated to its first 6 bytes (docs/protocol.md: why 48)
FRESH_BITS = 8  # freshness bits on the bus: the 4-bit alive counter + 4 more in AUTH_CMD
SEC_AUTH = 1  # SEC_STATUS flags: authentication required (a key is built in)
SEC_NO_SESSION = 2  # no session nonce yet (after boot or a SYNC, until the RNG delivered one)
SEC_WEAK_NONCE = 4  # the nonce did not come from the hardware RNG (it did not answer)
SEC_FLAG_NAMES = {SEC_AUTH: "AUTH", SEC_NO_SESSION: "NO_SESSION", SEC_WEAK_NONCE: "WEAK_NONCE"}

ESTOP_STOP = 1
ESTOP_RESET = 2
WD_WAITING = 0
WD_ACTIVE = 1
WD_EXPIRED = 2

# status fault flags
FAULT_ESTOP = 1  # the e-stop latch is set: thrust zero until a RESET
FAULT_TIMEOUT = 2  # the watchdog expired at least once since power-up or the last RESET
FAULT_REJECTED = 4  # a frame was rejected since the previous status frame
FAULT_DROPPED = 8  # a thrust frame was dropped unpaired since the previous status frame
FAULT_RX_OVERFLOW = 16  # the firmware lost a received frame (full ring, FIFO or UART overrun)
FAULT_NAMES = {
    FAULT_ESTOP: "ESTOP",
    FAULT_TIMEOUT: "TIMEOUT",
    FAULT_REJECTED: "REJECTED",
    FAULT_DROPPED: "DROPPED",
    FAULT_RX_OVERFLOW: "RX_OVERFLOW",
}

ESTOP = Message(
    "ESTOP",
    "estop",
    0x010,
    "estop",
    "HOST",
    (
        *_e2e("alive counter; a RESET must be 1..max_delta (mod 16) past the latching STOP's"),
        Signal(
            "action",
            12,
            4,
            ENUM,
            choices={ESTOP_STOP: "STOP", ESTOP_RESET: "RESET"},
            comment="STOP latches zero thrust (whatever its counter); RESET releases the latch",
        ),
        Signal(
            "mac",
            16,
            MAC_BITS,
            MAC,
            comment="authenticated mode: MAC of a RESET (counter = freshness bits 0..3); any on a STOP",
        ),
    ),
    comment="Emergency stop (highest priority). Robot 0 = every robot.",
)
THRUST = Message(
    "THRUST_CMD",
    "thrust_cmd",
    0x100,
    "thrust",
    "HOST",
    (
        *_e2e(STEP_COUNTER),
        *(
            Signal(
                f"thrust_{i + 1}",
                12 + 13 * i,
                13,
                VALUE,
                False,
                THRUST_SCALE,
                0.0,
                0.0,
                THRUST_MAX,
                "N",
                comment=f"thruster {i + 1} force F_{i + 1}",
            )
            for i in range(4)
        ),
    ),
    cycle_us=CONTROL_PERIOD_US,
    comment="Thrust command F_1..F_4; opens a control step (sent before the servo frame of the step).",
)
SERVO = Message(
    "SERVO_CMD",
    "servo_cmd",
    0x110,
    "servo",
    "HOST",
    (
        *_e2e(STEP_COUNTER),
        *(
            Signal(
                f"servo_{i + 1}",
                12 + 13 * i,
                13,
                VALUE,
                True,
                SERVO_SCALE,
                0.0,
                -SERVO_MAX,
                SERVO_MAX,
                "rad",
                comment=f"servo {i + 1} angle chi_{i + 1}",
            )
            for i in range(4)
        ),
    ),
    cycle_us=CONTROL_PERIOD_US,
    comment="Servo command chi_1..chi_4; closes the step whose thrust frame has the same counter.",
)
STATUS = Message(
    "STATUS",
    "status",
    0x700,
    "status",
    "MCU",
    (
        *_e2e(),
        Signal(
            "wd_state",
            12,
            2,
            ENUM,
            choices={WD_WAITING: "WAITING", WD_ACTIVE: "ACTIVE", WD_EXPIRED: "EXPIRED"},
            comment="command watchdog: waiting for a first pair, active, or expired (thrust zero)",
        ),
        Signal(
            "fault",
            16,
            8,
            COUNT,
            comment="bit 0 ESTOP latched, 1 TIMEOUT seen, 2 REJECTED, 3 DROPPED, 4 RX_OVERFLOW (frame lost)",
        ),
        Signal(
            "rej_length", 24, 8, COUNT, unit="frames", comment="frames rejected: wrong length (saturates)"
        ),
        Signal("rej_crc", 32, 8, COUNT, unit="frames", comment="frames rejected: bad CRC"),
        Signal(
            "rej_counter",
            40,
            8,
            COUNT,
            unit="frames",
            comment="frames rejected: repeated or stale counter or freshness value",
        ),
        Signal("rej_range", 48, 8, COUNT, unit="frames", comment="frames rejected: value out of range"),
        Signal(
            "rej_pair", 56, 8, COUNT, unit="frames", comment="frames rejected: servo without matching thrust"
        ),
    ),
    cycle_us=STATUS_PERIOD_US,
    comment="MCU heartbeat/status: watchdog state, fault flags, saturating reject counters.",
)

AUTH = Message(
    "AUTH_CMD",
    "auth_cmd",
    0x120,
    "auth",
    "HOST",
    (
        *_e2e("alive counter = the step's counter = bits 0..3 of the freshness value"),
        Signal("fresh_hi", 12, 4, COUNT, comment="bits 4..7 of the freshness value"),
        Signal(
            "mac",
            16,
            MAC_BITS,
            MAC,
            comment="CMAC(key, data id, nonce, freshness, the step's thrust and servo frames), 48 bits",
        ),
    ),
    cycle_us=CONTROL_PERIOD_US,
    comment="Authenticated mode: MAC and freshness of a step; after its servo frame, applies the pair.",
)
SYNC = Message(
    "AUTH_SYNC",
    "auth_sync",
    0x130,
    "sync",
    "HOST",
    (
        *_e2e(),
        Signal("mac", 16, MAC_BITS, MAC, comment="CMAC(key, data id, current nonce, freshness 0), 48 bits"),
    ),
    comment="Authenticated mode: resynchronisation; the MCU draws a new nonce and restarts its freshness.",
)
SEC_STATUS = Message(
    "SEC_STATUS",
    "sec_status",
    0x710,
    "sec_status",
    "MCU",
    (
        *_e2e(),
        Signal("flags", 12, 4, COUNT, comment="bit 0 AUTH required, 1 NO_SESSION (no nonce), 2 WEAK_NONCE"),
        Signal("nonce", 16, 32, COUNT, comment="session nonce (hardware RNG; new at every boot and SYNC)"),
        Signal("rej_mac", 48, 8, COUNT, unit="frames", comment="frames rejected: bad MAC (saturates)"),
        Signal(
            "rej_noauth",
            56,
            8,
            COUNT,
            unit="frames",
            comment="missing authentication: unauthenticated RESETs, pairs never authenticated",
        ),
    ),
    cycle_us=STATUS_PERIOD_US,
    comment="MCU security status: session nonce, authentication flags, MAC reject counters.",
)

SEC_TICK = Message(
    "SEC_TICK",
    "sec_tick",
    0x720,
    "sec_tick",
    "MCU",
    (
        *_e2e("alive counter = that of the SEC_STATUS of the same report"),
        Signal(
            "rej_delayed",
            12,
            4,
            COUNT,
            unit="frames",
            comment="frames rejected: freshness more than the window behind the tick (saturates at 15)",
        ),
        Signal("tick", 16, 32, COUNT, comment="the receiver's 50 Hz tick count since power-up (wraps)"),
        Signal(
            "rej_fresh",
            48,
            8,
            COUNT,
            unit="frames",
            comment="frames rejected: freshness not above the last accepted, too far ahead, no session",
        ),
        Signal(
            "applied", 56, 8, COUNT, unit="pairs", comment="command pairs applied since power-up, modulo 256"
        ),
    ),
    cycle_us=STATUS_PERIOD_US,
    comment="Authenticated mode: the MCU's tick (the freshness of its status report) and freshness rejects.",
)
SEC_MAC = Message(
    "SEC_MAC",
    "sec_mac",
    0x730,
    "sec_mac",
    "MCU",
    (
        *_e2e("alive counter = that of the SEC_STATUS of the same report"),
        Signal(
            "mac",
            16,
            MAC_BITS,
            MAC,
            comment="CMAC(key, data id, nonce, tick, the report's STATUS, SEC_STATUS and SEC_TICK frames)",
        ),
    ),
    cycle_us=STATUS_PERIOD_US,
    comment="Authenticated mode: MAC of the status report (STATUS, SEC_STATUS, SEC_TICK just sent).",
)

MESSAGES: tuple[Message, ...] = (ESTOP, THRUST, SERVO, AUTH, SYNC, STATUS, SEC_STATUS, SEC_TICK, SEC_MAC)
BY_ROLE = {m.role: m for m in MESSAGES}


def message_for_id(can_id: int) -> tuple[Message, int] | None:
    """(message, robot) for a CAN id of this protocol, else None."""
    for m in MESSAGES:
        robot = can_id - m.base_id
        if 0 <= robot <= MAX_ROBOT:
            return m, robot
    return None
