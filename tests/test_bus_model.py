"""The firmware's CAN receive path (firmware/common/can_rx_path.c, compiled for the host) on its
own and on the bus model (bus.rx_model): a full fleet on a flooded bus loses no STOP and no
command; the path it replaced loses both."""

from __future__ import annotations

import math

import pytest

from bus.can_timing import MIN_FRAME_BITS
from bus.rx_model import BIT_US, FRAME_TIME_US, STEP_US, Scenario, run
from busr.protocol import codec, spec
from sil import rx_path_build


@pytest.fixture(scope="module")
def c():
    m = rx_path_build.load()
    return m.ffi, m.lib


def _path(c, robot: int):
    ffi, lib = c
    p = ffi.new("can_rx_path_t *")
    lib.can_rx_path_init(p, robot)
    return p


def _pop_all(c, p) -> list[tuple[int, bytes]]:
    ffi, lib = c
    f = ffi.new("can_rx_frame_t *")
    out = []
    while lib.can_rx_pop(p, f):
        out.append((int(f.id), bytes(f.data[0 : f.len])))
    return out


def test_filters_pass_exactly_the_robots_ids_each_to_its_fifo(c) -> None:
    ffi, lib = c
    fifo = ffi.new("unsigned *")
    banks = ffi.new("can_rx_bank_t[]", lib.CAN_RX_BANKS)
    for robot in range(1, spec.MAX_ROBOT + 1):
        lib.can_rx_filter_banks(robot, banks)
        passed = {}
        for can_id in range(0x800):
            if lib.can_rx_filter_match(banks, lib.CAN_RX_BANKS, can_id, fifo):
                passed[can_id] = fifo[0]
        own = (spec.THRUST, spec.SERVO, spec.AUTH, spec.SYNC)
        commands = {m.can_id(robot): lib.CAN_RX_FIFO_CMD for m in own}
        stops = {spec.ESTOP.can_id(robot): lib.CAN_RX_FIFO_ESTOP, spec.ESTOP.can_id(spec.BROADCAST): 1}
        assert passed == {**commands, **stops}, robot
        assert all(b.list_mode == 1 and b.scale32 == 0 for b in banks)  # identifier lists, not masks


def test_the_ring_holds_a_whole_control_period_of_back_to_back_frames(c) -> None:
    _, lib = c
    worst = math.ceil(STEP_US / (MIN_FRAME_BITS * BIT_US))  # 213 frames of 47 bits in 20 ms
    assert worst <= lib.CAN_RX_RING and lib.CAN_RX_RING & (lib.CAN_RX_RING - 1) == 0


def test_a_full_ring_counts_every_lost_frame_and_reports_it_once(c) -> None:
    _, lib = c
    p = _path(c, 1)
    t = codec.encode(spec.THRUST, {f"thrust_{i}": 1.0 for i in range(1, 5)}, 1, 0).data
    results = [lib.can_rx_isr_command(p, spec.THRUST.can_id(1), t, 8) for _ in range(lib.CAN_RX_RING + 5)]
    assert results.count(0) == lib.CAN_RX_RING and results.count(-1) == 5
    lib.can_rx_fifo_overrun(p)
    assert p.overflow == 6
    assert lib.can_rx_overflowed(p) == 1 and lib.can_rx_overflowed(p) == 0  # once per status frame
    assert len(_pop_all(c, p)) == lib.CAN_RX_RING


def test_only_a_valid_stop_takes_the_fast_path(c) -> None:
    _, lib = c
    stop = codec.encode(spec.ESTOP, {"action": spec.ESTOP_STOP}, 0, 3).data
    reset = codec.encode(spec.ESTOP, {"action": spec.ESTOP_RESET}, 0, 4).data
    bad = bytes([stop[0] ^ 1]) + stop[1:]
    broadcast, own, other = spec.ESTOP.can_id(0), spec.ESTOP.can_id(2), spec.ESTOP.can_id(3)
    own_stop = codec.encode(spec.ESTOP, {"action": spec.ESTOP_STOP}, 2, 3).data
    assert lib.can_rx_is_stop(2, broadcast, stop, 8) == 1 and lib.can_rx_is_stop(2, own, own_stop, 8) == 1
    assert lib.can_rx_is_stop(2, broadcast, bad, 8) == 0  # CRC
    assert lib.can_rx_is_stop(2, broadcast, stop, 7) == 0  # length
    assert lib.can_rx_is_stop(2, broadcast, reset, 8) == 0  # action
    assert lib.can_rx_is_stop(3, own, own_stop, 8) == 0 and lib.can_rx_is_stop(2, other, stop, 8) == 0


def test_a_stop_supersedes_the_estop_frames_queued_before_it_not_after(c) -> None:
    ffi, lib = c
    p = _path(c, 1)
    bid = spec.ESTOP.can_id(0)
    stop = codec.encode(spec.ESTOP, {"action": spec.ESTOP_STOP}, 0, 5).data
    early = codec.encode(spec.ESTOP, {"action": spec.ESTOP_RESET}, 0, 4).data
    late = codec.encode(spec.ESTOP, {"action": spec.ESTOP_RESET}, 0, 6).data
    t = codec.encode(spec.THRUST, {f"thrust_{i}": 1.0 for i in range(1, 5)}, 1, 0).data
    assert lib.can_rx_isr_estop(p, bid, early, 8) == 0  # queued
    assert lib.can_rx_isr_command(p, spec.THRUST.can_id(1), t, 8) == 0
    assert lib.can_rx_isr_estop(p, bid, stop, 8) == 1 and p.stop_pending == 1
    assert lib.can_rx_isr_estop(p, bid, late, 8) == 0
    f = ffi.new("can_rx_frame_t *")
    assert lib.can_rx_take_stop(p, f) == 1 and bytes(f.data) == stop and p.stop_pending == 0
    assert lib.can_rx_take_stop(p, f) == 0
    # the RESET sent before the STOP is dropped (in arrival order the STOP would win), the later one stays
    assert _pop_all(c, p) == [(spec.THRUST.can_id(1), t), (bid, late)]


@pytest.mark.parametrize("seed", [1, 7])
def test_15_robots_and_a_30_percent_flood_lose_no_stop_and_no_command(seed: int) -> None:
    sc = Scenario(robots=15, flood=0.30, seconds=4.0, stops=20, seed=seed)
    r = run(sc)
    print(
        f"\nseed {seed}: bus load {100 * r.bus_load:.0f} %, STOP latency {min(r.latency_us):.0f}.."
        f"{r.latency_max:.0f} us (one frame time {FRAME_TIME_US:.0f} us), "
        f"{r.own_lost} of {r.own_sent} own commands lost, ring peak {r.ring_peak}"
    )
    assert r.bus_load > 0.85  # the fleet (about 60 %) and the flood share the bus
    assert len(r.stop_starts) == sc.stops and r.stops_missed == 0
    assert len(r.latency_us) == sc.stops * sc.robots  # every STOP reached every node
    assert r.latency_max <= FRAME_TIME_US  # within one frame time of winning arbitration
    assert r.own_sent == 15 * 3 * 200 and r.own_lost == 0 and r.overflow == 0


def test_the_replaced_path_misses_stops_and_loses_commands() -> None:
    r = run(Scenario(robots=5, seconds=2.0, stops=20, seed=1, path="old"))
    assert r.stops_missed > 0 and r.own_lost > 0 and r.overflow > 0
    assert r.latency_max > STEP_US / 2  # a STOP waits for the next drain
