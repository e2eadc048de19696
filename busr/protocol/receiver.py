"""The firmware-side receiver: validation state machine, command watchdog, e-stop latch, counters.

This is the reference of the generated C receiver (``busr_rx_*`` in ``busr_rx.c``); both take the
same decision for every frame and hold the same state (``tests/test_protocol_receiver.py``).

Rules, checked in this order for a frame addressed to this robot (anything else is IGNORED):
1. length must be 8 (LENGTH); 2. the E2E CRC must match (CRC); 3. every value must be in its range
and reserved bits zero (RANGE); 4. sequence:
- a THRUST frame opens step c (its counter): with d = (c - last) mod 16 (last: the newest thrust
  frame's counter; authenticated mode: the last applied step's), d = 0 is REPEATED and
  d > max_delta is STALE; otherwise it waits for its servo frame (a thrust still waiting is dropped);
- a SERVO frame closes the step: its counter must equal that of the waiting thrust frame, which
  must be younger than the timeout (else PAIR; a repeat of the last applied servo is REPEATED).
  Then both halves are applied together: a receiver never mixes two steps.
- ESTOP: STOP latches zero thrust and records its counter (``stop_counter``; a STOP while latched
  refreshes it); a STOP is never refused for its counter: a repeated STOP must still stop.
  RESET releases the latch (the next pair re-arms the output) only while latched and only if its
  counter is newer than the recorded STOP's: with d = (c - stop_counter) mod 16, d = 0 is REPEATED
  and d > max_delta is STALE; a RESET while not latched has nothing to release and is REPEATED.
  So a late duplicate or replay of an earlier RESET cannot release a newer STOP.
The watchdog: ACTIVE while pairs arrive; no pair for ``timeout_us`` -> EXPIRED, output zero and the
sequence is re-synchronised (the next thrust frame is accepted with any counter).

Authenticated mode (``RxConfig.key`` set; ``busr.protocol.secoc``): a pair is applied only by the
step's AUTH_CMD, and nothing unauthenticated displaces a step waiting for it.  Candidate slots:
up to SLOTS steps wait at once (one per alive counter), each with up to CANDIDATES thrust and
CANDIDATES servo frames of its counter (exact duplicates REPEATED, more PAIR); a thrust frame
(sequence-checked as above against the last applied step) joins its counter's slot or opens one
(both busy: the slot opened first goes).  The AUTH_CMD of counter c tries slot c's pairs, thrust
candidates in arrival order, for each the servo candidates in arrival order, skipping thrust frames
older than the timeout, within MAC_PER_AUTH / MAC_PER_SLOT / MAC_PER_PERIOD CMACs; the first pair
that verifies is applied.  Freshness is bounded in time: the host signs every message with the
receiver's tick (50 Hz, since power-up) as it estimates it; the receiver rebuilds the value from
the 8 bits an AUTH_CMD carries (4 for a RESET) as the one nearest its own tick, and refuses it if
not above the last accepted one in this session (FRESH: a replay), more than ``window`` ticks
behind the tick (DELAYED: held back and replayed; default 2, 40 ms) or more than EARLY_TICKS ahead
(FRESH); no pair verifies: MAC (the slot keeps waiting).  The alive counter, bits 0..3 of the
freshness, so advances with the periods, not the steps: after a host was silent for max_delta
periods or more its next thrust frame is STALE until the watchdog expired (at most the timeout;
the sequence check keeps replayed thrust frames out of the slots).  After an applied step, slots
no longer 1..max_delta ahead are emptied, and on every call slots without a thrust candidate
younger than the timeout; a complete step emptied
without any AUTH_CMD counts as unauthenticated, one without a servo frame as dropped.  STOP is
obeyed as before; a RESET needs its MAC (none: NOAUTH, wrong: MAC) and a fresh counter (the same
rule, its 4-bit counter).  AUTH_SYNC with a valid MAC over the current nonce ends the session: no
command verifies until the firmware gives the next nonce (``rx_session``), whose freshness starts
at the tick then (nothing signed for an earlier tick verifies).  Without a session (after boot,
until the RNG answered) nothing verifies (FRESH).  In plain mode AUTH_CMD and AUTH_SYNC frames are
ignored and the MAC field of a RESET is not looked at.
The status report (``status_report``): STATUS, SEC_STATUS, SEC_TICK (the 50 Hz tick counted from
``now_us``, DELAYED and FRESH rejects, pairs applied) and SEC_MAC over the three
(``busr.protocol.report``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from busr.protocol import secoc
from busr.protocol.cint import Buf, Bytes, Codes, Frame, Out, Raw, Ref, Result, sint, size, u8, u32, uint
from busr.protocol.codec import pack, raw_field, unpack
from busr.protocol.e2e import frame_crc
from busr.protocol.spec import (
    AUTH,
    BROADCAST,
    CONTROL_PERIOD_US,
    COUNTER_MODULO,
    DEFAULT_MAX_DELTA,
    DEFAULT_TIMEOUT_PERIODS,
    DLC,
    ESTOP,
    ESTOP_RESET,
    ESTOP_STOP,
    FAULT_DROPPED,
    FAULT_ESTOP,
    FAULT_REJECTED,
    FAULT_TIMEOUT,
    FRESH_BITS,
    MAX_ROBOT,
    SEC_AUTH,
    SEC_MAC,
    SEC_NO_SESSION,
    SEC_STATUS,
    SEC_TICK,
    SERVO,
    STATUS,
    SYNC,
    THRUST,
    WD_ACTIVE,
    WD_EXPIRED,
    WD_WAITING,
    Message,
)

ACCEPTED = 0
IGNORED = 1
REJ_LENGTH = 2
REJ_CRC = 3
REJ_REPEATED = 4
REJ_STALE = 5
REJ_RANGE = 6
REJ_PAIR = 7
REJ_MAC = 8  # authenticated mode: the MAC does not match
REJ_FRESH = 9  # authenticated mode: freshness not above the last one, too far ahead, no session
REJ_NOAUTH = 10  # authenticated mode: a RESET without a MAC
REJ_DELAYED = 11  # authenticated mode: freshness more than ``window`` ticks behind the receiver's tick
RESULT_NAMES = (
    *("ACCEPTED", "IGNORED", "LENGTH", "CRC", "REPEATED", "STALE", "RANGE", "PAIR"),
    *("MAC", "FRESH", "NOAUTH", "DELAYED"),
)
N_RESULTS = len(RESULT_NAMES)

U32 = 0xFFFFFFFF

# Authenticated mode: candidate slots (docs/protocol.md, "Threat model").  A slot holds the frames
# of one step counter: up to CANDIDATES thrust and CANDIDATES servo frames; SLOTS steps at once.
SLOTS = 2
CANDIDATES = 2
MAC_PER_AUTH = CANDIDATES * CANDIDATES  # an AUTH_CMD tries at most every thrust x servo pair
MAC_PER_SLOT = 2 * MAC_PER_AUTH  # CMACs one step may cost in all (a forged AUTH_CMD, then the true)
MAC_PER_PERIOD = 8  # CMACs per control period, whatever arrives (the MCU loop's worst case)
SLOT_BYTES = 2 * CANDIDATES * DLC  # per slot: thrust candidates, then servo candidates


@dataclass(frozen=True)
class RxConfig:
    """Receiver parameters (constants of a firmware build)."""

    robot: int
    timeout_us: int = DEFAULT_TIMEOUT_PERIODS * CONTROL_PERIOD_US
    max_delta: int = DEFAULT_MAX_DELTA
    key: bytes | None = field(default=None, repr=False)  # authenticated mode: the robot's AES-128 key
    window: int = secoc.DEFAULT_WINDOW  # ticks a message's freshness may lie behind the receiver's tick

    @property
    def auth(self) -> bool:
        return self.key is not None

    def __post_init__(self) -> None:
        if self.key is not None and len(self.key) != secoc.KEY_BYTES:
            raise ValueError(f"key: {len(self.key)} bytes, expected {secoc.KEY_BYTES}")
        if not 1 <= self.window <= secoc.MAX_WINDOW:
            raise ValueError(f"window: {self.window} outside 1..{secoc.MAX_WINDOW}")
        if not 1 <= self.robot <= MAX_ROBOT:
            raise ValueError(f"robot: id {self.robot} outside 1..{MAX_ROBOT}")
        if not 1 <= self.timeout_us <= U32:
            raise ValueError(f"timeout: {self.timeout_us} us outside 1..{U32}")
        if not 1 <= self.max_delta <= 15:
            raise ValueError(f"max_delta: {self.max_delta} outside 1..15")


@dataclass
class RxState:
    """Mirror of ``busr_rx_state_t`` field for field."""

    wd_state: int = WD_WAITING
    estop: int = 0
    stop_counter: int = 0  # alive counter of the STOP frame that set or last refreshed the latch
    synced: int = 0
    last_counter: int = 0
    pend_valid: int = 0
    pend_counter: int = 0
    pend_us: int = 0
    pend_thrust: list[int] = field(default_factory=lambda: [0] * 4)
    thrust: list[int] = field(default_factory=lambda: [0] * 4)  # applied raw codes
    servo: list[int] = field(default_factory=lambda: [0] * 4)
    last_valid_us: int = 0
    fault: int = 0
    status_counter: int = 0
    count: list[int] = field(default_factory=lambda: [0] * N_RESULTS)  # frames per result code
    applied: int = 0  # command pairs applied
    dropped: int = 0  # thrust frames dropped unpaired
    timeouts: int = 0  # watchdog expiries
    session: int = 0  # authenticated mode: a nonce is set
    nonce: int = 0
    fv_last: int = 0  # freshness counter of the last accepted authenticated message
    unauth: int = 0  # complete steps dropped without any AUTH_CMD for them
    sec_counter: int = 0
    # authenticated mode: steps waiting for their AUTH_CMD (candidate slots)
    slot_valid: list[int] = field(default_factory=lambda: [0] * SLOTS)
    slot_counter: list[int] = field(default_factory=lambda: [0] * SLOTS)
    slot_nthr: list[int] = field(default_factory=lambda: [0] * SLOTS)  # thrust candidates held
    slot_nsrv: list[int] = field(default_factory=lambda: [0] * SLOTS)  # servo candidates held
    slot_tried: list[int] = field(default_factory=lambda: [0] * SLOTS)  # an AUTH_CMD reached it
    slot_macs: list[int] = field(default_factory=lambda: [0] * SLOTS)  # CMACs spent on the slot
    slot_thr_us: list[int] = field(default_factory=lambda: [0] * (SLOTS * CANDIDATES))  # arrival
    # the candidates' frames (the MAC's payload)
    slot_data: bytearray = field(default_factory=lambda: bytearray(SLOTS * SLOT_BYTES))
    mac_budget: int = MAC_PER_PERIOD  # CMACs left in this control period
    mac_epoch_us: int = 0  # start of that period
    tick: int = 0  # 50 Hz ticks since power-up (the freshness of the status report; wraps)
    tick_us: int = 0  # time of the last tick


C_FUNCTIONS = (
    "_inc_sat",
    "_sat8",
    "_age",
    "_free_slot",
    "_clear_slots",
    "_slot_live",
    "_purge",
    "_find_slot",
    "_advance_tick",
    "check_timeout",
    "_result",
    "rx_session",
    "_fresh",
    "_stop",
    "_reset_sequence",
    "_release",
    "_end_session",
    "_thrust_sequence",
    "_hold_thrust",
    "_pair_servo",
    "_applied",
    "_open_slot",
    "_mac_epoch",
    "_spend_mac",
    "_auth_applied",
    "_mac_ok",
    "_same_cand",
    "_store_cand",
    "_auth_thrust",
    "_auth_servo",
    "_pair_mac_ok",
    "_apply_pair",
    "output_live",
    "rx_poll",
    "_rx_output",
    "_rx_status",
    "_rx_sec_status",
    "_rx_sec_tick",
    "_rx_sec_mac",
    "_on_estop",
    "_on_sync",
    "_on_thrust",
    "_on_servo",
    "_on_auth",
    "_checks",
    "rx_frame",
)
"""The rules printed as the C of ``busr_rx.c`` (``codegen.rx_c``), callees first: written in its C-like
subset (``busr.protocol.cint`` types, explicit masks where the C wraps), so they run here as the
model and there as the firmware; ``busr_rx.c`` holds nothing else.  They may call the codec's and
the CMAC's C (``M.can_id(robot)``, ``_in_range(M, data)``, ``frame_crc``, ``_secoc_mac``,
``_mac_equal``; ``codegen.rx_c.PRIMITIVES``) and read and write frames through the codec's raw
structs (``_unpack``, ``_raw``, ``_pack``).  ``_rx_f`` is the public ``busr_rx_f``, writing its
results into output parameters; the Python ``rx_f`` below wraps it and returns them."""


def _inc_sat(x: u32) -> u32:
    """x + 1, saturating at 2^32 - 1."""
    return x + 1 if x < U32 else x


def _sat8(x: u32) -> u32:
    return x if x < 255 else 255


def _in_range(msg: Message, data: Frame) -> bool:
    """Every value of frame data in its range and the reserved bits zero (``busr_M_in_range``)."""
    u = int.from_bytes(bytes(data), "little")
    if u & ~msg.used_mask & ((1 << 64) - 1):
        return False
    return all(s.raw_min <= raw_field(s, u) <= s.raw_max for s in msg.values if s.checked)


def _unpack(msg: Message, data: Frame) -> Raw:
    """The raw values of the signals of frame data as attributes (``busr_M_unpack`` into a
    ``busr_M_raw_t``: a signed signal sign-extended)."""
    return Raw(**unpack(msg, bytes(data[:DLC])))


def _raw(msg: Message) -> Raw:
    """A raw struct of ``msg`` with every signal 0 (``busr_M_raw_t raw = {0}``), to fill and pack."""
    return Raw(**{s.name: 0 for s in msg.signals})


def _pack(msg: Message, raw: Raw, data: Out) -> None:
    """Frame data becomes the raw values (``busr_M_pack``: the low bits of each at its signal's
    spec position, two's complement)."""
    if set(vars(raw)) != {s.name for s in msg.signals}:
        raise ValueError(f"{msg.name}: the raw struct's fields are {sorted(vars(raw))}")
    data[:DLC] = pack(msg, vars(raw))


def _secoc_mac(
    key: bytes, data_id: int, nonce: int, fv: int, payload: bytes, n: int, out: bytearray, at: int
) -> None:
    """The truncated MAC of (data id, nonce, fv, the n bytes payload) into out[at:] (``busr_secoc_mac``)."""
    mac = secoc.mac48(key, data_id, nonce, fv, bytes(payload[:n]))
    out[at : at + secoc.MAC_BYTES] = mac.to_bytes(secoc.MAC_BYTES, "little")


def _mac_equal(a: bytes, b: bytes, n: int) -> bool:
    """a[0..n) == b[0..n) (``busr_mac_equal``, in time independent of the bytes)."""
    return bytes(a[:n]) == bytes(b[:n])


def _age(now_us: u32, t_us: u32) -> u32:
    return (now_us - t_us) & U32


def _free_slot(st: RxState, s: uint, applied: bool) -> None:
    """Empty slot s; a step dropped without being applied is counted (no servo frame: dropped;
    complete but no AUTH_CMD ever came: unauthenticated)."""
    if not applied:
        if st.slot_nsrv[s] == 0:
            st.dropped = _inc_sat(st.dropped)
            st.fault |= FAULT_DROPPED
        elif not st.slot_tried[s]:
            st.unauth = _inc_sat(st.unauth)
    st.slot_valid[s] = 0
    st.slot_counter[s] = 0
    st.slot_nthr[s] = 0
    st.slot_nsrv[s] = 0
    st.slot_tried[s] = 0
    st.slot_macs[s] = 0
    for k in range(CANDIDATES):
        st.slot_thr_us[s * CANDIDATES + k] = 0
    for k in range(SLOT_BYTES):
        st.slot_data[s * SLOT_BYTES + k] = 0


def _clear_slots(st: RxState) -> None:
    for s in range(SLOTS):
        if st.slot_valid[s]:
            _free_slot(st, s, False)


def _slot_live(st: RxState, cfg: RxConfig, now_us: u32, s: uint) -> bool:
    """Slot s holds a thrust candidate younger than the timeout."""
    for k in range(st.slot_nthr[s]):
        if _age(now_us, st.slot_thr_us[s * CANDIDATES + k]) < cfg.timeout_us:
            return True
    return False


def _purge(st: RxState, cfg: RxConfig, now_us: u32) -> None:
    """Free the slots no AUTH_CMD can apply any more: too old, or no longer ahead of the sequence."""
    for s in range(SLOTS):
        if not st.slot_valid[s]:
            continue
        d: uint = (st.slot_counter[s] - st.last_counter) & (COUNTER_MODULO - 1)
        if not _slot_live(st, cfg, now_us, s) or (st.synced and (d == 0 or d > cfg.max_delta)):
            _free_slot(st, s, False)


def _find_slot(st: RxState, counter: uint) -> sint:
    """The slot waiting with this counter, -1 if none."""
    for s in range(SLOTS):
        if st.slot_valid[s] and st.slot_counter[s] == counter:
            return s
    return -1


def _advance_tick(st: RxState, now_us: u32) -> None:
    n: u32 = _age(now_us, st.tick_us) // CONTROL_PERIOD_US
    st.tick = (st.tick + n) & U32
    st.tick_us = (st.tick_us + n * CONTROL_PERIOD_US) & U32


def check_timeout(st: RxState, cfg: RxConfig, now_us: u32) -> None:
    """The watchdog: no pair applied for the timeout expires it (output zero, sequence re-synced)."""
    _advance_tick(st, now_us)
    if st.wd_state == WD_ACTIVE and _age(now_us, st.last_valid_us) >= cfg.timeout_us:
        st.wd_state = WD_EXPIRED
        st.synced = 0
        if not cfg.auth:  # authenticated: a waiting step keeps its chance (its own age is checked)
            st.pend_valid = 0
        st.fault |= FAULT_TIMEOUT
        st.timeouts = _inc_sat(st.timeouts)
    if cfg.auth:
        _purge(st, cfg, now_us)


def rx_session(st: RxState, nonce: u32) -> None:
    """A new session nonce (the firmware's RNG, at boot and after an accepted AUTH_SYNC); the
    freshness starts at the current tick (a message of this tick verifies)."""
    st.session = 1
    st.nonce = nonce & U32
    st.fv_last = (st.tick - 1) & U32
    _clear_slots(st)


def _fresh(st: RxState, low: u32, bits: uint, window: u32, fv: Ref[u32]) -> Result:
    """The full freshness value of a message carrying its low ``bits`` bits ``low``: the value
    nearest the receiver's tick ending in them (-2^(bits-1)+1 .. 2^(bits-1) ahead, modulo 2^32).
    fv[0] gets it and the result is ACCEPTED; not above fv_last or more than EARLY_TICKS ahead (or
    no session): REJ_FRESH; more than ``window`` ticks behind: REJ_DELAYED."""
    span: u32 = 1 << bits
    d: u32 = (low - st.tick) & (span - 1)
    late: u32 = 0  # ticks behind the receiver's tick
    early: u32 = d  # ticks ahead of it
    if d > span >> 1:
        late = span - d
        early = 0
    c: u32 = (st.tick - late + early) & U32
    fv[0] = 0
    if not st.session:
        return REJ_FRESH
    d = (c - st.fv_last) & U32
    if d == 0 or d >= 0x80000000:
        return REJ_FRESH  # not above the last accepted: a replay
    if late > window:
        return REJ_DELAYED  # sent more than ``window`` ticks ago: held back and replayed
    if early > secoc.EARLY_TICKS:
        return REJ_FRESH
    fv[0] = c
    return ACCEPTED


def _result(st: RxState, r: Result) -> Result:
    st.count[r] = _inc_sat(st.count[r])
    if r >= REJ_LENGTH:
        st.fault |= FAULT_REJECTED
    return r


def _stop(st: RxState, counter: uint) -> None:
    """STOP latches zero thrust and records its counter (never refused for its counter)."""
    st.estop = 1
    st.stop_counter = counter
    st.fault |= FAULT_ESTOP


def _reset_sequence(st: RxState, cfg: RxConfig, counter: uint) -> Result:
    """Plain mode: a RESET releases only with a counter 1..max_delta after the recorded STOP's."""
    d: uint = (counter - st.stop_counter) & (COUNTER_MODULO - 1)
    if d == 0:
        return REJ_REPEATED
    if d > cfg.max_delta:
        return REJ_STALE
    return ACCEPTED


def _release(st: RxState) -> None:
    """An accepted RESET: the latch opens, the next pair re-arms the output."""
    st.estop = 0
    st.fault &= ~(FAULT_ESTOP | FAULT_TIMEOUT)
    st.wd_state = WD_WAITING
    st.synced = 0
    st.pend_valid = 0
    _clear_slots(st)


def _end_session(st: RxState) -> None:
    """An accepted AUTH_SYNC: no command verifies until the firmware gives the next nonce."""
    st.session = 0  # the firmware draws the next nonce
    st.fv_last = 0
    st.pend_valid = 0
    st.synced = 0
    _clear_slots(st)


def _thrust_sequence(st: RxState, cfg: RxConfig, counter: uint) -> Result:
    """A thrust frame's counter: 1..max_delta after the last step's (any while not synced)."""
    if st.synced:
        d: uint = (counter - st.last_counter) & (COUNTER_MODULO - 1)
        if d == 0:
            return REJ_REPEATED
        if d > cfg.max_delta:
            return REJ_STALE
    return ACCEPTED


def _hold_thrust(st: RxState, now_us: u32, counter: uint) -> None:
    """Plain mode: the thrust frame waits for its servo frame (one still waiting is dropped)."""
    if st.pend_valid:
        st.dropped = _inc_sat(st.dropped)
        st.fault |= FAULT_DROPPED
    st.pend_valid = 1
    st.pend_counter = counter
    st.pend_us = now_us
    st.last_counter = counter
    st.synced = 1


def _pair_servo(st: RxState, cfg: RxConfig, now_us: u32, counter: uint) -> Result:
    """Plain mode: a servo frame closes the waiting step of its counter if younger than the
    timeout (ACCEPTED: the caller applies the pair); a repeat of the last applied one is REPEATED."""
    if st.pend_valid and counter == st.pend_counter and _age(now_us, st.pend_us) < cfg.timeout_us:
        st.pend_valid = 0
        return ACCEPTED
    if not st.pend_valid and st.synced and counter == st.last_counter:
        return REJ_REPEATED
    return REJ_PAIR


def _applied(st: RxState, now_us: u32) -> None:
    """A pair was applied: the watchdog is ACTIVE from now."""
    st.wd_state = WD_ACTIVE
    st.last_valid_us = now_us
    st.applied = _inc_sat(st.applied)


def _open_slot(st: RxState, now_us: u32, counter: uint) -> uint:
    """A slot for a new step: a free one, else the one opened first is emptied."""
    s: uint = 0
    while s < SLOTS and st.slot_valid[s]:
        s += 1
    if s == SLOTS:  # every slot busy: the one opened first goes
        oldest: u32 = 0
        s = 0
        for k in range(SLOTS):
            a: u32 = _age(now_us, st.slot_thr_us[k * CANDIDATES])
            if k == 0 or a > oldest:
                oldest = a
                s = k
        _free_slot(st, s, False)
    st.slot_valid[s] = 1
    st.slot_counter[s] = counter
    return s


def _mac_epoch(st: RxState, now_us: u32) -> None:
    """A new control period refills the CMAC budget."""
    if _age(now_us, st.mac_epoch_us) >= CONTROL_PERIOD_US:
        st.mac_epoch_us = now_us
        st.mac_budget = MAC_PER_PERIOD


def _spend_mac(st: RxState, s: uint) -> bool:
    """One CMAC for slot s if the step's and the period's budgets allow it."""
    if st.slot_macs[s] >= MAC_PER_SLOT or st.mac_budget == 0:
        return False
    st.slot_macs[s] += 1
    st.mac_budget -= 1
    return True


def _auth_applied(st: RxState, cfg: RxConfig, now_us: u32, s: uint, fv: u32, counter: uint) -> None:
    """The pair of slot s verified (freshness fv): the step is applied, its slot emptied and the
    slots no longer ahead of it purged."""
    _free_slot(st, s, True)
    st.fv_last = fv
    st.last_counter = counter
    st.synced = 1
    _applied(st, now_us)
    _purge(st, cfg, now_us)


def _mac_ok(st: RxState, cfg: RxConfig, can_id: u32, fv: u32, payload: Bytes, n: size, mac: Bytes) -> bool:
    """The 48-bit MAC in mac's first bytes is that of the n bytes payload (freshness fv)."""
    want: Buf = bytearray(secoc.MAC_BYTES)
    _secoc_mac(cfg.key, can_id, st.nonce, fv, payload, n, want, 0)
    return _mac_equal(want, mac, secoc.MAC_BYTES)


def _checks(can_id: u32, data: Bytes, n: size) -> Result:
    """Checks 1 and 2 of a command frame addressed to this robot: length, E2E CRC."""
    if n != DLC:
        return REJ_LENGTH
    if data[0] != frame_crc(can_id, data):
        return REJ_CRC
    return ACCEPTED


def rx_frame(st: RxState, cfg: RxConfig, now_us: u32, can_id: u32, data: Bytes, n: size) -> Result:
    """Process one received frame (its n bytes data) at now_us; returns the result code (ACCEPTED,
    IGNORED or REJ_*).  A command frame is checked for length, CRC and range, then handled."""
    r: Result = ACCEPTED
    check_timeout(st, cfg, now_us)
    if can_id == THRUST.can_id(cfg.robot):
        r = _checks(can_id, data, n)
        if r == ACCEPTED and not _in_range(THRUST, data):
            r = REJ_RANGE
        if r != ACCEPTED:
            return _result(st, r)
        return _on_thrust(st, cfg, now_us, data)
    if can_id == SERVO.can_id(cfg.robot):
        r = _checks(can_id, data, n)
        if r == ACCEPTED and not _in_range(SERVO, data):
            r = REJ_RANGE
        if r != ACCEPTED:
            return _result(st, r)
        return _on_servo(st, cfg, now_us, data)
    if can_id == ESTOP.can_id(cfg.robot) or can_id == ESTOP.can_id(BROADCAST):
        r = _checks(can_id, data, n)
        if r == ACCEPTED and not _in_range(ESTOP, data):
            r = REJ_RANGE
        if r != ACCEPTED:
            return _result(st, r)
        return _on_estop(st, cfg, can_id, data)
    if cfg.auth and can_id == AUTH.can_id(cfg.robot):
        r = _checks(can_id, data, n)
        if r == ACCEPTED and not _in_range(AUTH, data):
            r = REJ_RANGE
        if r != ACCEPTED:
            return _result(st, r)
        return _on_auth(st, cfg, now_us, can_id, data)
    if cfg.auth and can_id == SYNC.can_id(cfg.robot):
        r = _checks(can_id, data, n)
        if r == ACCEPTED and not _in_range(SYNC, data):
            r = REJ_RANGE
        if r != ACCEPTED:
            return _result(st, r)
        return _on_sync(st, cfg, can_id, data)
    return _result(st, IGNORED)


def _on_estop(st: RxState, cfg: RxConfig, can_id: u32, data: Frame) -> Result:
    """STOP is never refused for its counter; RESET only while latched and only with a counter
    1..max_delta after that of the STOP that set or last refreshed the latch (authenticated: its
    MAC over byte 1 and a fresh counter)."""
    cmd: Raw = _unpack(ESTOP, data)
    fv: Ref[u32] = [0]
    r: Result = ACCEPTED
    if cmd.action == ESTOP_STOP:  # never refused for its counter
        _stop(st, cmd.counter)
    elif cmd.action == ESTOP_RESET:
        if not st.estop:
            return _result(st, REJ_REPEATED)  # nothing to release
        if cfg.auth:
            if cmd.mac == 0:
                return _result(st, REJ_NOAUTH)
            r = _fresh(st, cmd.counter, 4, cfg.window, fv)
            if r != ACCEPTED:
                return _result(st, r)
            if not _mac_ok(st, cfg, can_id, fv[0], data[1:], 1, data[2:]):
                return _result(st, REJ_MAC)
            st.fv_last = fv[0]
        else:
            r = _reset_sequence(st, cfg, cmd.counter)
            if r != ACCEPTED:
                return _result(st, r)
        _release(st)
    return _result(st, ACCEPTED)


def _on_sync(st: RxState, cfg: RxConfig, can_id: u32, data: Frame) -> Result:
    """AUTH_SYNC: a valid MAC over the current nonce ends the session (the firmware draws the next)."""
    if not st.session:
        return _result(st, REJ_FRESH)
    if not _mac_ok(st, cfg, can_id, 0, data, 0, data[2:]):
        return _result(st, REJ_MAC)
    _end_session(st)
    return _result(st, ACCEPTED)


def _on_thrust(st: RxState, cfg: RxConfig, now_us: u32, data: Frame) -> Result:
    """A THRUST frame (sequence-checked) waits for its servo frame (authenticated: joins a slot)."""
    cmd: Raw = _unpack(THRUST, data)
    r: Result = _thrust_sequence(st, cfg, cmd.counter)
    if r != ACCEPTED:
        return _result(st, r)
    if cfg.auth:
        return _result(st, _auth_thrust(st, now_us, cmd.counter, data))
    _hold_thrust(st, now_us, cmd.counter)
    st.pend_thrust[0] = cmd.thrust_1  # the spec's THRUST.values, in order
    st.pend_thrust[1] = cmd.thrust_2
    st.pend_thrust[2] = cmd.thrust_3
    st.pend_thrust[3] = cmd.thrust_4
    return _result(st, ACCEPTED)


def _on_servo(st: RxState, cfg: RxConfig, now_us: u32, data: Frame) -> Result:
    """A SERVO frame closes the waiting step: both halves are applied (authenticated: joins the slot
    of its counter, the step's AUTH_CMD applies it)."""
    cmd: Raw = _unpack(SERVO, data)
    r: Result = ACCEPTED
    if cfg.auth:  # the step's AUTH_CMD applies it
        return _result(st, _auth_servo(st, cmd.counter, data))
    r = _pair_servo(st, cfg, now_us, cmd.counter)
    if r == ACCEPTED:
        for k in range(4):
            st.thrust[k] = st.pend_thrust[k]
        st.servo[0] = cmd.servo_1  # the spec's SERVO.values, in order
        st.servo[1] = cmd.servo_2
        st.servo[2] = cmd.servo_3
        st.servo[3] = cmd.servo_4
        _applied(st, now_us)
    return _result(st, r)


def _same_cand(st: RxState, s: uint, k: uint, data: Frame) -> bool:
    """Candidate k of slot s is the frame data."""
    o: uint = s * SLOT_BYTES + k * DLC
    for b in range(DLC):  # noqa: SIM110 (the C subset has no all())
        if st.slot_data[o + b] != data[b]:
            return False
    return True


def _store_cand(st: RxState, s: uint, k: uint, data: Frame) -> None:
    """The frame data becomes candidate k of slot s."""
    o: uint = s * SLOT_BYTES + k * DLC
    for b in range(DLC):
        st.slot_data[o + b] = data[b]


def _auth_thrust(st: RxState, now_us: u32, counter: uint, data: Frame) -> Result:
    """A thrust frame (its sequence checked) joins the slot of its counter, or opens one."""
    found: sint = _find_slot(st, counter)
    s: uint = 0
    n: uint = 0
    if found >= 0:
        s = found
        n = st.slot_nthr[s]
        for k in range(n):
            if _same_cand(st, s, k, data):
                return REJ_REPEATED
        if n == CANDIDATES:
            return REJ_PAIR  # no room: more thrust frames of one step than an honest host sends
    else:
        s = _open_slot(st, now_us, counter)
    _store_cand(st, s, n, data)
    st.slot_thr_us[s * CANDIDATES + n] = now_us
    st.slot_nthr[s] = n + 1
    return ACCEPTED


def _auth_servo(st: RxState, counter: uint, data: Frame) -> Result:
    """A servo frame joins the slot of its counter (opened by a thrust frame younger than the
    timeout: older slots are purged)."""
    found: sint = _find_slot(st, counter)
    if found < 0:
        return REJ_REPEATED if st.synced and counter == st.last_counter else REJ_PAIR
    s: uint = found
    n: uint = st.slot_nsrv[s]
    for k in range(n):
        if _same_cand(st, s, CANDIDATES + k, data):
            return REJ_REPEATED
    if n == CANDIDATES:
        return REJ_PAIR
    _store_cand(st, s, CANDIDATES + n, data)
    st.slot_nsrv[s] = n + 1
    return ACCEPTED


def _pair_mac_ok(
    st: RxState, cfg: RxConfig, can_id: u32, fv: u32, s: uint, i: uint, j: uint, data: Frame
) -> bool:
    """The MAC of AUTH_CMD data is that of slot s's thrust candidate i and servo candidate j."""
    payload: Buf = bytearray(2 * DLC)
    for b in range(DLC):
        payload[b] = st.slot_data[s * SLOT_BYTES + i * DLC + b]
        payload[DLC + b] = st.slot_data[s * SLOT_BYTES + (CANDIDATES + j) * DLC + b]
    return _mac_ok(st, cfg, can_id, fv, payload, 2 * DLC, data[2:])


def _apply_pair(st: RxState, s: uint, i: uint, j: uint) -> None:
    """Slot s's thrust candidate i and servo candidate j become the applied codes."""
    slot: uint = s * SLOT_BYTES  # the slot's frames: thrust candidates, then servo candidates
    thr: Raw = _unpack(THRUST, st.slot_data[slot + i * DLC :])
    srv: Raw = _unpack(SERVO, st.slot_data[slot + (CANDIDATES + j) * DLC :])
    st.thrust[0] = thr.thrust_1  # the spec's THRUST.values, in order
    st.thrust[1] = thr.thrust_2
    st.thrust[2] = thr.thrust_3
    st.thrust[3] = thr.thrust_4
    st.servo[0] = srv.servo_1  # the spec's SERVO.values, in order
    st.servo[1] = srv.servo_2
    st.servo[2] = srv.servo_3
    st.servo[3] = srv.servo_4


def _on_auth(st: RxState, cfg: RxConfig, now_us: u32, can_id: u32, data: Frame) -> Result:
    """AUTH_CMD: tries the candidate pairs of its step, thrust-major in arrival order, within the
    CMAC caps; the first that verifies is applied."""
    cmd: Raw = _unpack(AUTH, data)
    found: sint = _find_slot(st, cmd.counter)
    fv: Ref[u32] = [0]
    r: Result = ACCEPTED
    s: uint = 0
    if found < 0 or st.slot_nsrv[found] == 0:
        return _result(st, REJ_PAIR)
    s = found
    st.slot_tried[s] = 1  # an AUTH_CMD came: a step it fails to apply is counted by its reason only
    r = _fresh(st, cmd.counter | cmd.fresh_hi << 4, FRESH_BITS, cfg.window, fv)
    if r != ACCEPTED:
        return _result(st, r)
    _mac_epoch(st, now_us)
    for i in range(st.slot_nthr[s]):
        if _age(now_us, st.slot_thr_us[s * CANDIDATES + i]) >= cfg.timeout_us:
            continue
        for j in range(st.slot_nsrv[s]):
            if not _spend_mac(st, s):
                return _result(st, REJ_MAC)  # the step's CMAC budget is spent
            if _pair_mac_ok(st, cfg, can_id, fv[0], s, i, j, data):
                _apply_pair(st, s, i, j)
                _auth_applied(st, cfg, now_us, s, fv[0], cmd.counter)
                return _result(st, ACCEPTED)
    return _result(st, REJ_MAC)


def rx_poll(st: RxState, cfg: RxConfig, now_us: u32) -> sint:
    """Run the watchdog at time now_us; returns 1 if the output is live (thrust may be nonzero)."""
    check_timeout(st, cfg, now_us & U32)
    return output_live(st)


def output_live(st: RxState) -> sint:
    return 1 if st.wd_state == WD_ACTIVE and not st.estop else 0


def _rx_output(st: RxState, thrust: Codes, servo: Codes) -> None:
    """The raw thrust and servo codes to drive the actuators with (zero unless live)."""
    live: sint = output_live(st)
    for k in range(4):
        thrust[k] = st.thrust[k] if live else 0
        servo[k] = st.servo[k] if live else 0


def rx_output(st: RxState) -> tuple[list[int], list[int]]:
    """The raw thrust and servo codes to drive the actuators with (zero unless live)."""
    thrust, servo = [0] * 4, [0] * 4
    _rx_output(st, thrust, servo)
    return thrust, servo


def rx_output_physical(st: RxState) -> tuple[list[float], list[float]]:
    """rx_output in N and rad."""
    t, s = rx_output(st)
    return (
        [sig.physical(r) for sig, r in zip(THRUST.values, t, strict=True)],
        [sig.physical(r) for sig, r in zip(SERVO.values, s, strict=True)],
    )


def _rx_status(st: RxState, cfg: RxConfig, data: Out) -> None:
    """The MCU's status frame (CAN id STATUS.can_id(robot)); clears the since-last-status flags."""
    raw: Raw = _raw(STATUS)
    rej: u32 = _sat8(_sat8(st.count[REJ_REPEATED]) + _sat8(st.count[REJ_STALE]))  # every counter reject
    rej = _sat8(rej + _sat8(st.count[REJ_FRESH]))  # (the partial sums saturated: none overflows)
    rej = _sat8(rej + _sat8(st.count[REJ_DELAYED]))
    raw.counter = st.status_counter
    raw.wd_state = st.wd_state
    raw.fault = st.fault
    raw.rej_length = _sat8(st.count[REJ_LENGTH])
    raw.rej_crc = _sat8(st.count[REJ_CRC])
    raw.rej_counter = rej
    raw.rej_range = _sat8(st.count[REJ_RANGE])
    raw.rej_pair = _sat8(st.count[REJ_PAIR])
    _pack(STATUS, raw, data)
    data[0] = frame_crc(STATUS.can_id(cfg.robot), data)
    st.status_counter = (st.status_counter + 1) & 0xF
    st.fault &= ~(FAULT_REJECTED | FAULT_DROPPED)


def rx_status(st: RxState, cfg: RxConfig) -> bytes:
    """The MCU's status frame (CAN id STATUS.can_id(robot)); clears the since-last-status flags."""
    data = bytearray(DLC)
    _rx_status(st, cfg, data)
    return bytes(data)


def _rx_sec_status(st: RxState, cfg: RxConfig, extra_flags: u8, data: Out) -> None:
    """The MCU's SEC_STATUS frame: authentication flags (``extra_flags`` from the firmware, e.g.
    SEC_WEAK_NONCE), the session nonce, MAC and missing-authentication reject counters."""
    raw: Raw = _raw(SEC_STATUS)
    flags: uint = (SEC_AUTH if cfg.auth else 0) | (0 if st.session else SEC_NO_SESSION)
    raw.counter = st.sec_counter
    raw.flags = flags | extra_flags
    raw.nonce = st.nonce if st.session else 0
    raw.rej_mac = _sat8(st.count[REJ_MAC])
    raw.rej_noauth = _sat8(_sat8(st.count[REJ_NOAUTH]) + _sat8(st.unauth))
    _pack(SEC_STATUS, raw, data)
    data[0] = frame_crc(SEC_STATUS.can_id(cfg.robot), data)
    st.sec_counter = (st.sec_counter + 1) & 0xF


def rx_sec_status(st: RxState, cfg: RxConfig, extra_flags: int = 0) -> bytes:
    """The MCU's SEC_STATUS frame (``_rx_sec_status``)."""
    data = bytearray(DLC)
    _rx_sec_status(st, cfg, extra_flags & 0xFF, data)
    return bytes(data)


def _rx_sec_tick(st: RxState, cfg: RxConfig, data: Out) -> None:
    """The SEC_TICK frame of the report whose SEC_STATUS was just made: DELAYED rejects (up to
    15), the tick, FRESH rejects, pairs applied (modulo 256)."""
    raw: Raw = _raw(SEC_TICK)
    raw.counter = (st.sec_counter - 1) & 0xF
    raw.rej_delayed = st.count[REJ_DELAYED] if st.count[REJ_DELAYED] < 15 else 15
    raw.tick = st.tick
    raw.rej_fresh = _sat8(st.count[REJ_FRESH])
    raw.applied = st.applied & 0xFF
    _pack(SEC_TICK, raw, data)
    data[0] = frame_crc(SEC_TICK.can_id(cfg.robot), data)


def rx_sec_tick(st: RxState, cfg: RxConfig) -> bytes:
    """The SEC_TICK frame (``_rx_sec_tick``)."""
    data = bytearray(DLC)
    _rx_sec_tick(st, cfg, data)
    return bytes(data)


def _rx_sec_mac(
    st: RxState, cfg: RxConfig, status: Frame, sec_status: Frame, sec_tick: Frame, data: Out
) -> None:
    """The SEC_MAC frame authenticating the report (STATUS, SEC_STATUS, SEC_TICK just made): the MAC
    of the three frames under the session's nonce and the tick."""
    raw: Raw = _raw(SEC_MAC)
    report: Buf = bytearray(3 * DLC)
    can_id: u32 = SEC_MAC.can_id(cfg.robot)
    nonce: u32 = st.nonce if st.session else 0
    for b in range(DLC):
        report[b] = status[b]
        report[DLC + b] = sec_status[b]
        report[2 * DLC + b] = sec_tick[b]
    raw.counter = (st.sec_counter - 1) & 0xF
    _pack(SEC_MAC, raw, data)
    _secoc_mac(cfg.key, can_id, nonce, st.tick, report, 3 * DLC, data, 2)  # into the mac field, bytes 2..7
    data[0] = frame_crc(can_id, data)


def rx_sec_mac(st: RxState, cfg: RxConfig, status: bytes, sec_status: bytes, sec_tick: bytes) -> bytes:
    """The SEC_MAC frame (``_rx_sec_mac``)."""
    assert cfg.key is not None
    data = bytearray(DLC)
    _rx_sec_mac(st, cfg, status, sec_status, sec_tick, data)
    return bytes(data)


class Receiver:
    """A receiver node: state + config, with the functions above as methods."""

    def __init__(self, cfg: RxConfig) -> None:
        self.cfg = cfg
        self.state = RxState()

    def frame(self, now_us: int, can_id: int, data: bytes) -> int:
        return rx_frame(self.state, self.cfg, now_us & U32, can_id, bytes(data), len(data))

    def poll(self, now_us: int) -> int:
        return rx_poll(self.state, self.cfg, now_us)

    def output(self) -> tuple[list[float], list[float]]:
        return rx_output_physical(self.state)

    def status(self) -> bytes:
        return rx_status(self.state, self.cfg)

    def sec_status(self, extra_flags: int = 0) -> bytes:
        return rx_sec_status(self.state, self.cfg, extra_flags)

    def session(self, nonce: int) -> None:
        rx_session(self.state, nonce)

    def sec_tick(self) -> bytes:
        return rx_sec_tick(self.state, self.cfg)

    def sec_mac(self, status: bytes, sec_status: bytes, sec_tick: bytes) -> bytes:
        return rx_sec_mac(self.state, self.cfg, status, sec_status, sec_tick)

    def report(self, extra_flags: int = 0) -> list[tuple[int, bytes]]:
        """The status report of every 100 ms: STATUS, and authenticated SEC_STATUS, SEC_TICK, SEC_MAC."""
        return status_report(self, extra_flags)


def status_report(rx, extra_flags: int = 0) -> list[tuple[int, bytes]]:
    """A receiver's (``Receiver`` or ``CReceiver``) status report as (CAN id, data) frames."""
    robot = rx.cfg.robot
    status = rx.status()
    out = [(STATUS.can_id(robot), status)]
    if rx.cfg.auth:
        sec = rx.sec_status(extra_flags)
        tick = rx.sec_tick()
        out += [(SEC_STATUS.can_id(robot), sec), (SEC_TICK.can_id(robot), tick)]
        out.append((SEC_MAC.can_id(robot), rx.sec_mac(status, sec, tick)))
    return out
