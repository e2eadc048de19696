"""A discrete-event model of one CAN bus and the command nodes' receive paths on it.

The bus (500 kbit/s): at every bus-idle the pending frame with the lowest id wins arbitration and
holds the bus for its real length (``bus.can_timing.frame_bits``: stuff bits of its content,
intermission); a receiver has the frame at the end of its end-of-frame field, 3 bit times before
the bus is idle again.  The traffic of an authenticated fleet of N robots: the host sends each
robot's THRUST_CMD, SERVO_CMD and AUTH_CMD at every 50 Hz step, each robot its STATUS and
SEC_STATUS every 100 ms (at its own phase); optionally a flood at the lowest priority (id 0x7FF,
random 8-byte payloads) offering a given share of the bus bits; broadcast STOPs at random times.

Each node is the firmware's receive path (``firmware/common/can_rx_path.c`` compiled for the host,
``sil.rx_path_build``): its acceptance filters (``can_rx_filter_match`` over the banks
``can_rx_filter_banks`` writes), two hardware FIFOs of depth 3 (a frame arriving at a full FIFO
overwrites its last message, as the bxCAN does with RFLM = 0), each FIFO's interrupt running
``ISR_LATENCY_US`` after the frame arrived and emptying it into the C path, and the 50 Hz main
loop (its own phase) taking the STOP slot and draining the ring.  A STOP counts as delivered to
a node when the C path's interrupt latched it (``can_rx_isr_estop`` returned 1); its latency runs
from the STOP winning arbitration (its start of frame).

``path="old"`` models the receive path this replaced: one bank accepting every id into FIFO 0,
its interrupt copying into a 16-frame ring (frames finding it full dropped), the ring drained
once per loop period, a STOP acted on only when drained.

Deterministic: everything random comes from ``random.Random(seed)``; time is the model's own.
"""

from __future__ import annotations

import heapq
import math
import random
from dataclasses import dataclass

from bus.can_timing import IFS_BITS, WORST_FRAME_BITS, frame_bits
from busr.protocol import codec, spec
from sil import rx_path_build

BIT_US = 1e6 / spec.CAN_BITRATE
STEP_US = float(spec.CONTROL_PERIOD_US)
STATUS_US = float(spec.STATUS_PERIOD_US)
FRAME_TIME_US = WORST_FRAME_BITS * BIT_US  # one frame time: the longest 8-byte frame (270 us)
ISR_LATENCY_US = 10.0  # interrupt entry + the STOP check (a CRC-8 over 9 bytes): a few us at 168 MHz
FIFO_DEPTH = 3  # bxCAN receive FIFO (RM0090 32.7.5)
OLD_RING = 16  # the replaced path's software ring
FLOOD_ID = 0x7FF
COMMANDS = ("thrust", "servo", "auth")


@dataclass(frozen=True)
class Scenario:
    robots: int
    flood: float = 0.0  # share of the bus bits the 0x7FF flood offers (0.3 = 30 %)
    seconds: float = 4.0
    stops: int = 20
    seed: int = 1
    path: str = "new"  # "new": the firmware's receive path; "old": accept-all into a 16-frame ring


@dataclass
class _Tx:
    ready: float
    can_id: int
    data: bytes
    kind: str  # thrust, servo, auth, status, sec, flood, stop
    robot: int = 0
    step: int = -1
    stop: int = -1  # index of a STOP
    bits: int = 0
    start: float = math.nan


@dataclass
class Result:
    scenario: Scenario
    stop_starts: list[float]  # when each STOP won arbitration (us)
    latency_us: list[float]  # (STOP, node) pairs delivered: latch time - arbitration won
    stops_missed: int  # (STOP, node) pairs never delivered
    stops_missed_by_any: int  # STOPs that at least one node missed
    own_sent: int  # own command frames (THRUST/SERVO/AUTH_CMD) transmitted to all nodes
    own_lost: int
    steps_lost_max: float  # worst node: share of its steps with a command frame lost
    ring_peak: int  # most frames waiting in a node's ring at a drain
    overflow: int  # frames the nodes counted as lost (the STATUS RX_OVERFLOW bit)
    bus_load: float  # share of the bus bits used
    seed: int = 0

    @property
    def latency_max(self) -> float:
        return max(self.latency_us, default=math.nan)


def _traffic(sc: Scenario, rng: random.Random) -> list[_Tx]:
    end = sc.seconds * 1e6
    out: list[_Tx] = []
    for k in range(int(end // STEP_US)):
        for r in range(1, sc.robots + 1):
            t = codec.encode(spec.THRUST, {f"thrust_{i}": rng.uniform(0, 1) for i in range(1, 5)}, r, k)
            s = codec.encode(spec.SERVO, {f"servo_{i}": rng.uniform(-0.5, 0.5) for i in range(1, 5)}, r, k)
            a = rng.randbytes(8)  # a MAC: uniformly random bits
            out.append(_Tx(k * STEP_US, spec.THRUST.can_id(r), t.data, "thrust", r, k))
            out.append(_Tx(k * STEP_US, spec.SERVO.can_id(r), s.data, "servo", r, k))
            out.append(_Tx(k * STEP_US, spec.AUTH.can_id(r), a, "auth", r, k))
    for r in range(1, sc.robots + 1):
        t = rng.uniform(0, STATUS_US)
        while t < end:
            out.append(_Tx(t, spec.STATUS.can_id(r), rng.randbytes(8), "status", r))
            out.append(_Tx(t, spec.SEC_STATUS.can_id(r), rng.randbytes(8), "sec", r))
            t += STATUS_US
    if sc.flood > 0:
        t = rng.uniform(0, 1000)
        while t < end:
            d = rng.randbytes(8)
            out.append(_Tx(t, FLOOD_ID, d, "flood"))
            t += frame_bits(FLOOD_ID, d) * BIT_US / sc.flood
    times = sorted(rng.uniform(0.05 * end, 0.95 * end) for _ in range(sc.stops))
    for i, t in enumerate(times):
        d = codec.encode(spec.ESTOP, {"action": spec.ESTOP_STOP}, spec.BROADCAST, i).data
        out.append(_Tx(t, spec.ESTOP.can_id(spec.BROADCAST), d, "stop", stop=i))
    for tx in out:
        tx.bits = frame_bits(tx.can_id, tx.data)
    out.sort(key=lambda tx: tx.ready)
    return out


class _Node:
    """One node: hardware FIFOs, their interrupts, the 50 Hz drain (new or old path)."""

    def __init__(self, robot: int, phase: float, old: bool) -> None:
        m = rx_path_build.load()
        self.ffi, self.lib = m.ffi, m.lib
        self.robot, self.old = robot, old
        self.next_tick = phase
        self.fifo: list[list[_Tx]] = [[], []]
        self.isr_at: list[float] = [math.inf, math.inf]
        self.latched: dict[int, float] = {}
        self.delivered: set[tuple[str, int]] = set()
        self.ring_peak = 0
        self.old_ring: list[_Tx] = []
        self.old_lost = 0
        self.p = self.ffi.new("can_rx_path_t *")
        self.lib.can_rx_path_init(self.p, robot)
        self.banks = self.ffi.new("can_rx_bank_t[]", self.lib.CAN_RX_BANKS)
        self.lib.can_rx_filter_banks(robot, self.banks)
        self._fifo_of: dict[int, int | None] = {}
        self._own: dict[tuple[int, bytes], _Tx] = {}
        self._frame = self.ffi.new("can_rx_frame_t *")

    def fifo_of(self, can_id: int) -> int | None:
        if self.old:
            return 0  # one bank in mask mode, mask 0: every id into FIFO 0
        if can_id not in self._fifo_of:
            f = self.ffi.new("unsigned *")
            hit = self.lib.can_rx_filter_match(self.banks, self.lib.CAN_RX_BANKS, can_id, f)
            self._fifo_of[can_id] = int(f[0]) if hit else None
        return self._fifo_of[can_id]

    def advance(self, t: float) -> None:
        """Run the interrupts and loop periods due up to time t, in time order."""
        while True:
            isr = min(self.isr_at)
            nxt = min(isr, self.next_tick)
            if nxt > t:
                return
            if isr <= self.next_tick:
                for f in (1, 0):  # FIFO 1 (e-stops) has the higher priority
                    if self.isr_at[f] == isr:
                        self._isr(f, isr)
            else:
                self._tick(self.next_tick)
                self.next_tick += STEP_US

    def receive(self, tx: _Tx, at: float) -> None:
        self.advance(at)
        f = self.fifo_of(tx.can_id)
        if f is None:
            return
        if tx.kind in COMMANDS and tx.robot == self.robot:
            self._own[(tx.can_id, tx.data)] = tx
        q = self.fifo[f]
        if len(q) == FIFO_DEPTH:  # overrun, RFLM = 0: the new message replaces the last one
            q[-1] = tx
            if self.old:
                self.old_lost += 1
            else:
                self.lib.can_rx_fifo_overrun(self.p)
        else:
            q.append(tx)
        if self.isr_at[f] == math.inf:
            self.isr_at[f] = at + ISR_LATENCY_US

    def _isr(self, f: int, now: float) -> None:
        for tx in self.fifo[f]:
            if self.old:
                if len(self.old_ring) < OLD_RING:
                    self.old_ring.append(tx)
                else:
                    self.old_lost += 1
            elif f == 1:
                if self.lib.can_rx_isr_estop(self.p, tx.can_id, tx.data, len(tx.data)) and tx.stop >= 0:
                    self.latched.setdefault(tx.stop, now)
            else:
                self.lib.can_rx_isr_command(self.p, tx.can_id, tx.data, len(tx.data))
        self.fifo[f] = []
        self.isr_at[f] = math.inf

    def _tick(self, now: float) -> None:
        if self.old:
            self.ring_peak = max(self.ring_peak, len(self.old_ring))
            for tx in self.old_ring:
                if tx.kind in COMMANDS and tx.robot == self.robot:
                    self.delivered.add((tx.kind, tx.step))
                elif tx.stop >= 0 and self.lib.can_rx_is_stop(self.robot, tx.can_id, tx.data, len(tx.data)):
                    self.latched.setdefault(tx.stop, now)
            self.old_ring = []
            return
        self.ring_peak = max(self.ring_peak, (self.p.head - self.p.tail) & 0xFFFFFFFF)
        self.lib.can_rx_take_stop(self.p, self._frame)  # the receiver latches it before the queue
        fr = self._frame
        while self.lib.can_rx_pop(self.p, fr):
            tx = self._own.pop((int(fr.id), bytes(fr.data[0 : fr.len])), None)
            if tx is not None:
                self.delivered.add((tx.kind, tx.step))

    @property
    def overflow(self) -> int:
        return self.old_lost if self.old else int(self.p.overflow)


def ring_size() -> int:
    """Frames the firmware's command ring holds (CAN_RX_RING of can_rx_path.h)."""
    return int(rx_path_build.load().lib.CAN_RX_RING)


def run(sc: Scenario) -> Result:
    """Run one scenario; every node sees the same bus."""
    if sc.path not in ("new", "old"):
        raise ValueError(f"path: 'new' or 'old', not {sc.path!r}")
    rng = random.Random(sc.seed)
    frames = _traffic(sc, rng)
    nodes = [_Node(r, rng.uniform(0, STEP_US), sc.path == "old") for r in range(1, sc.robots + 1)]
    end = sc.seconds * 1e6
    pending: list[tuple[int, float, int, _Tx]] = []
    sent: list[_Tx] = []
    i, t, busy_bits = 0, 0.0, 0
    while t < end:
        while i < len(frames) and frames[i].ready <= t:
            heapq.heappush(pending, (frames[i].can_id, frames[i].ready, i, frames[i]))
            i += 1
        if not pending:
            if i == len(frames):
                break
            t = frames[i].ready
            continue
        tx = heapq.heappop(pending)[3]
        tx.start = t
        arrived = t + (tx.bits - IFS_BITS) * BIT_US  # end of frame: the receivers have it
        t += tx.bits * BIT_US
        busy_bits += tx.bits
        sent.append(tx)
        for n in nodes:
            n.receive(tx, arrived)
    for n in nodes:
        n.advance(t + 2 * STEP_US)  # the last interrupts and drains
    stops = sorted((tx for tx in sent if tx.kind == "stop"), key=lambda tx: tx.stop)
    latency, missed, missed_any = [], 0, 0
    for s in stops:
        miss = [n for n in nodes if s.stop not in n.latched]
        missed += len(miss)
        missed_any += bool(miss)
        latency += [n.latched[s.stop] - s.start for n in nodes if s.stop in n.latched]
    own_sent = own_lost = 0
    worst = 0.0
    for n in nodes:
        mine = [tx for tx in sent if tx.kind in COMMANDS and tx.robot == n.robot]
        lost = [tx for tx in mine if (tx.kind, tx.step) not in n.delivered]
        own_sent += len(mine)
        own_lost += len(lost)
        steps = {tx.step for tx in mine}
        if steps:
            worst = max(worst, len({tx.step for tx in lost}) / len(steps))
    return Result(
        sc,
        [s.start for s in stops],
        latency,
        missed,
        missed_any,
        own_sent,
        own_lost,
        worst,
        max((n.ring_peak for n in nodes), default=0),
        sum(n.overflow for n in nodes),
        busy_bits * BIT_US / max(t, 1.0),
        sc.seed,
    )
