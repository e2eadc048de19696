"""The batch backend is the scalar backends lane by lane: raw bits op by op and block by block."""

from __future__ import annotations

import inspect
import math
import struct
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from busr.control.controller import initial_state, step
from busr.numeric.backends import F32, F64, INT32_MAX, INT32_MIN, Backend, Fixed, make_backend
from busr.numeric.batch import make_batch
from busr.numeric.lanes import lane, stack
from busr.numeric.record import Recorder, Sink, is_block
from busr.scenario.files import load_scenario
from busr.scenario.robot_params import robot_params
from busr.sim.simulate import simulate

NUMERICS = ("f64", "f32", "q19", "q8", "q28")
LANES = 600


def _f64_edges() -> list[float]:
    tiny = 5e-324
    return [
        0.0,
        -0.0,
        tiny,
        -tiny,
        2.2250738585072014e-308,
        1.0,
        -1.0,
        0.5,
        1.5,
        2.5,
        -2.5,
        3.5,
        1e308,
        -1e308,
        1.7976931348623157e308,
        math.inf,
        -math.inf,
        math.nan,
        1e-300,
        2.0**52 + 0.5,
        1e16,
    ]


def _values(b: Backend, rng: np.random.Generator, n: int) -> list[Any]:
    """n values of backend b: random over many magnitudes, with the edge cases mixed in."""
    if isinstance(b, Fixed):
        edges = [
            0,
            1,
            -1,
            INT32_MAX,
            INT32_MIN,
            INT32_MAX - 1,
            INT32_MIN + 1,
            b.one,
            -b.one,
            b.half,
            -b.half,
            b.half + b.one,
            3 * b.half,
            -3 * b.half,
            1 << 30,
            -(1 << 30),
        ]
        mags = rng.integers(0, 32, n)
        rand = [int(x) for x in (rng.integers(-(2**31), 2**31, n) >> mags)]
        return [edges[i % len(edges)] if i % 4 == 0 else rand[i] for i in range(n)]
    edges = _f64_edges()
    rand = list(rng.standard_normal(n) * 10.0 ** rng.integers(-40, 40, n))
    vals = [edges[i % len(edges)] if i % 4 == 0 else float(rand[i]) for i in range(n)]
    if isinstance(b, F32):
        with np.errstate(over="ignore"):
            f32_edges = [
                np.float32(1e-45),
                np.float32(-1e-45),
                np.float32(3.4028235e38),
                np.float32(1.17549435e-38),
            ]
            out = [np.float32(v) for v in vals]
            return [f32_edges[i % 4] if i % 7 == 0 else v for i, v in enumerate(out)]
    return vals


def _bits(b: Backend, v: Any) -> int:
    if isinstance(v, bool | np.bool_):
        return int(v)
    if isinstance(b, Fixed) or isinstance(v, int | np.integer):
        return int(v) & 0xFFFFFFFF if isinstance(b, Fixed) else int(v)
    if isinstance(b, F64):
        return struct.unpack("<Q", struct.pack("<d", float(v)))[0]
    return int(np.float32(v).view(np.uint32))


def _same(b: Backend, scalar: Any, batch: Any) -> bool:
    """Equal raw bits; for NaN results of arithmetic on NaN arguments, where the scalar
    semantics leave the payload to the FPU, any NaN."""
    if _bits(b, scalar) == _bits(b, batch):
        return True
    return b.kind == "float" and math.isnan(float(scalar)) and math.isnan(float(batch))


BINARY = ("add", "sub", "mul", "div", "min", "max", "lt", "le", "gt", "ge", "eq", "is_finite_within")
UNARY = ("neg", "abs", "sqrt")


@pytest.mark.parametrize("numeric", NUMERICS)
@pytest.mark.parametrize(
    "op", BINARY + UNARY + ("clamp", "mul_int", "round_to_int", "select", "from_input", "from_input_in_range")
)
def test_every_op_gives_the_scalar_bits_lane_by_lane(numeric: str, op: str) -> None:
    rng = np.random.default_rng(abs(hash((numeric, op))) % 2**32)
    b = make_backend(numeric)
    bb = make_batch(make_backend(numeric), LANES)
    x, y, z = (_values(b, rng, LANES) for _ in range(3))
    arr = {"float64": np.float64, "float32": np.float32}
    dtype = np.int64 if isinstance(b, Fixed) else arr["float64" if isinstance(b, F64) else "float32"]
    X, Y, Z = (np.array(v, dtype=dtype) for v in (x, y, z))
    with np.errstate(all="ignore"), b.quiet():
        if op in BINARY:
            want = [getattr(b, op)(p, q) for p, q in zip(x, y, strict=True)]
            got = getattr(bb, op)(X, Y)
        elif op in UNARY:
            want = [getattr(b, op)(p) for p in x]
            got = getattr(bb, op)(X)
        elif op == "clamp":
            lo = [b.min(p, q) for p, q in zip(y, z, strict=True)]
            hi = [b.max(p, q) for p, q in zip(y, z, strict=True)]
            want = [b.clamp(p, q, r) for p, q, r in zip(x, lo, hi, strict=True)]
            got = bb.clamp(X, np.array(lo, dtype=dtype), np.array(hi, dtype=dtype))
        elif op == "mul_int":
            k = [int(v) for v in rng.integers(-1100, 1100, LANES)]
            want = [b.mul_int(p, q) for p, q in zip(x, k, strict=True)]
            got = bb.mul_int(X, np.array(k))
        elif op == "round_to_int":  # defined for |a| < 2**30 (the caller keeps it so)
            keep = [p for p in x if b.kind == "fixed" or (math.isfinite(float(p)) and abs(float(p)) < 2**30)]
            want = [b.round_to_int(p) for p in keep]
            got = bb.round_to_int(np.array(keep, dtype=dtype))
        elif op == "select":
            p = rng.random(LANES) < 0.5
            want = [b.select(bool(c), q, r) for c, q, r in zip(p, x, y, strict=True)]
            got = bb.select(p, X, Y)
        elif op == "from_input":  # the float64 measurement conversion
            meas = [float(v) for v in _values(F64(), rng, LANES)]
            want = [b.from_input(v) for v in meas]
            got = bb.from_input(np.array(meas))
        else:  # from_input of finite values inside the format (fixed point: its fast path), ties included
            top = b.max_real if isinstance(b, Fixed) else 1e30
            lsb = b.lsb if isinstance(b, Fixed) else 2.0**-30
            meas = [float(v) for v in rng.uniform(-top, top, LANES)]
            meas[:6] = [top, -top, 0.5 * lsb, -0.5 * lsb, 2.5 * lsb, -0.0]
            want = [b.from_input(v) for v in meas]
            got = bb.from_input(np.array(meas))
    got = np.broadcast_to(got, (len(want),))
    bad = [i for i, w in enumerate(want) if not _same(b, w, got[i])]
    assert not bad, f"{numeric} {op}: lane {bad[0]}: scalar {want[bad[0]]!r}, batch {got[bad[0]]!r}"


@pytest.mark.parametrize("frac", [8, 19, 28])
def test_fixed_sqrt_is_the_floor_integer_square_root_up_to_2_62(frac: int) -> None:
    b, bb = Fixed(frac), make_batch(Fixed(frac), 1)
    rng = np.random.default_rng(frac)
    raw = np.concatenate(
        [[INT32_MAX, INT32_MAX - 1, 1, 2, 3, 0, -1, INT32_MIN], rng.integers(1, 2**31, 20000)]
    )
    squares = np.array([r * r for r in rng.integers(1, 2**15, 200)])  # perfect squares and neighbours
    raw = np.concatenate([raw, squares, squares - 1, squares + 1])
    raw = raw[(raw <= INT32_MAX) & (raw >= INT32_MIN)]
    got = bb.sqrt(raw)
    want = [b.sqrt(int(r)) for r in raw]
    assert [int(g) for g in got] == want


def test_saturations_are_counted_in_taken_lanes_only() -> None:
    """A cond runs both sides over mixed lanes; only the lanes that take a side count its clips."""

    def doubled(b: Backend, v: Any) -> Any:
        return b.add(v, v)

    bb = make_batch(Fixed(19), 4)
    big = np.array([INT32_MAX, INT32_MAX, 5, INT32_MAX])
    take = np.array([True, False, True, False])
    with bb.quiet():
        out = bb.cond(take, lambda: doubled(bb, big), lambda: big)
    scalar = Fixed(19)
    want = [
        scalar.cond(bool(t), lambda v=v: doubled(scalar, int(v)), lambda v=v: int(v))
        for v, t in zip(big, take, strict=True)
    ]
    assert [int(v) for v in out] == want
    assert bb.saturations == scalar.saturations == 1
    assert list(bb.lane_saturations) == [1, 0, 0, 0]
    assert bb.first_saturation == scalar.first_saturation == "doubled"


class _Calls(Sink):
    """Records every block call of a scalar run: (block, arguments, result)."""

    def __init__(self, keep: int) -> None:
        self.calls: dict[str, list[tuple[Any, tuple, Any]]] = {}
        self.keep = keep

    def call(self, rec: Recorder, fn: Any, args: tuple) -> Any:
        result = fn(rec, *args)
        seen = self.calls.setdefault(fn.__name__, [])
        if len(seen) < self.keep:
            seen.append((fn, args, result))
        return result


class _OutsideError(Exception):
    pass


class _Domain(Sink):
    """Refuses what the numeric interface leaves undefined: round_to_int of |a| >= 2**30
    (sincos of an angle beyond 2**9; the C converts to int32_t)."""

    def op(self, name: str, args: tuple, result: Any) -> None:
        if name == "round_to_int" and not isinstance(args[0], int) and not abs(float(args[0])) < 2**30:
            raise _OutsideError


def _leaves(tree: Any) -> list[Any]:
    from dataclasses import fields, is_dataclass

    if is_dataclass(tree) and not isinstance(tree, type):
        return [x for f in fields(tree) for x in _leaves(getattr(tree, f.name))]
    if isinstance(tree, list | tuple):
        return [x for v in tree for x in _leaves(v)]
    return [tree]


def _edge_like(b: Backend, v: Any, rng: np.random.Generator) -> Any:
    """A real argument replaced by an edge value of its type now and then."""
    if (
        isinstance(v, bool | np.bool_)
        or (isinstance(v, int) and not isinstance(b, Fixed))
        or rng.random() > 0.3
    ):
        return v
    pool = _values(b, rng, 16)
    return pool[int(rng.integers(len(pool)))]


def _perturbed(b: Backend, tree: Any, rng: np.random.Generator) -> Any:
    from dataclasses import fields, is_dataclass

    from busr.numeric.structs import REAL, describe, is_cstruct

    if is_cstruct(tree):
        kw = {}
        for f in describe(type(tree)).fields:
            v = getattr(tree, f.name)
            kw[f.name] = _perturbed(b, v, rng) if (f.ctype == REAL or f.nested is not None) else v
        return type(tree)(**kw)
    if is_dataclass(tree) and not isinstance(tree, type):
        return type(tree)(**{f.name: _perturbed(b, getattr(tree, f.name), rng) for f in fields(tree)})
    if isinstance(tree, list | tuple):
        return type(tree)(_perturbed(b, v, rng) for v in tree)
    if isinstance(tree, int) and not isinstance(b, Fixed):
        return tree
    return _edge_like(b, tree, rng)


@pytest.mark.parametrize("numeric", ("f64", "f32", "q19"))
def test_every_block_gives_the_scalar_bits_on_recorded_and_edge_inputs(numeric: str) -> None:
    """Every block reached by a run (recorded through busr.numeric.record), called with the arguments the
    run gave it and with edge values swapped in, once per lane on the scalar backend and once
    over all lanes on the batch backend."""
    cfg = load_scenario("straight")
    cfg = replace(cfg, duration=40 * cfg.step)
    b = make_backend(numeric)
    sinks = []
    for controller, actuators in (
        ("adrc", "limited"),
        ("pid", "ideal"),
        ("adrc", "ideal"),
        ("pid", "limited"),
    ):
        sink = _Calls(keep=12)
        simulate(cfg, Recorder(make_backend(numeric), sink), controller, actuators)
        sinks.append(sink)
    rng = np.random.default_rng(7)
    names = sorted({name for s in sinks for name in s.calls})
    assert {
        "step",
        "sincos",
        "polar",
        "leso",
        "apply_limits",
        "pid_axis",
        "desired_velocity",
    } <= set(names)
    for name in names:
        calls = [c for s in sinks for c in s.calls.get(name, [])]
        fn = calls[0][0]
        lanes_args = []
        counts = [k for k, p in enumerate(list(inspect.signature(fn).parameters)[1:]) if p in ("n", "fault")]
        for _, args, _ in calls:
            lanes_args.append(args)
            for _ in range(3):
                lanes_args.append(
                    tuple(a if k in counts else _perturbed(b, a, rng) for k, a in enumerate(args))
                )
        want, keep = [], []
        for args in lanes_args:
            scalar = Recorder(make_backend(numeric), _Domain())
            try:
                with np.errstate(all="ignore"), scalar.quiet():
                    want.append(fn(scalar, *args))
                keep.append(args)
            except (ValueError, OverflowError, _OutsideError):  # outside the ops' domain (e.g. sincos of NaN)
                continue
        bb = make_batch(make_backend(numeric), len(keep))
        with bb.quiet():
            got = fn(bb, *stack(bb, keep))
        for i, w in enumerate(want):
            g = lane(got, i, bb)
            pairs = list(zip(_leaves(w), _leaves(g), strict=True))
            bad = [k for k, (p, q) in enumerate(pairs) if not _same(b, p, q)]
            assert not bad, f"{numeric} block {name}, lane {i}, leaf {bad[0]}: {pairs[bad[0]]}"


def test_the_recorded_blocks_are_the_reference_blocks() -> None:
    from busr.control import adrc, allocation, consensus, controller, frames, pid, trig

    blocks = {
        n
        for m in (adrc, allocation, consensus, controller, frames, pid, trig)
        for n, f in vars(m).items()
        if is_block(f)
    }
    assert {"step", "inputs_valid", "safe_outputs", "rate_limit", "force_of", "minimal_base"} <= blocks


@pytest.mark.parametrize("numeric", ("f64", "f32", "fixed"))
def test_a_batch_step_of_many_robots_equals_their_scalar_steps(numeric: str) -> None:
    """Random states and inputs over every parameter combination, incl. NaN and out-of-range inputs."""
    from busr.scenario.swarm import ring_config
    from busr.sim.world import World

    cfg = ring_config(24, duration=6.0)
    b = make_backend(numeric)
    combos = [("adrc", "ideal"), ("adrc", "limited"), ("pid", "ideal"), ("pid", "limited")]
    params = [robot_params(cfg, b, i, *combos[i % 4]) for i in range(cfg.n)]
    world = World([cfg], limits=False)
    rng = np.random.default_rng(3)
    world.x[:, 4:7] = rng.normal(0, 0.5, (cfg.n, 3))
    m = world.measurements(0)
    m.pos[3, 1] = math.nan
    m.vel[5, 0] = math.inf
    m.pos[7, 2] = 2e3  # beyond limits.position
    bb = make_batch(make_backend(numeric), cfg.n)
    inputs = world.batch_inputs(bb, m)
    state = initial_state(b)
    out, nxt = step(bb, stack(bb, params), initial_state(bb), inputs)
    for i in range(cfg.n):
        o, s = step(b, params[i], state, lane(inputs, i, bb))
        for w, g in zip(_leaves((o, s)), _leaves(lane((out, nxt), i, bb)), strict=True):
            assert _bits(b, w) == _bits(b, g), f"robot {i}"
    assert int(lane(out, 3, bb).fault) and int(lane(out, 5, bb).fault) and int(lane(out, 7, bb).fault)


def test_a_recording_of_the_batch_backend_sees_every_op_once_per_step() -> None:
    """busr.numeric.record composes with the batch backend: a recorded batch step gives the same bits, and
    the op count of a uniform batch (every lane takes the same branches) is the scalar one."""
    from busr.scenario.swarm import ring_config
    from busr.sim.world import World

    class Count(Sink):
        def __init__(self) -> None:
            self.n = 0

        def op(self, name: str, args: tuple, result: Any) -> None:
            self.n += 1

    cfg = ring_config(8, duration=6.0)
    b = make_backend("f32")
    params = [robot_params(cfg, b, i, "adrc", "limited") for i in range(cfg.n)]
    world = World([cfg], limits=False)
    bb = make_batch(make_backend("f32"), cfg.n)
    inputs = world.batch_inputs(bb, world.measurements(0))
    plain = step(bb, stack(bb, params), initial_state(bb), inputs)
    counted = Count()
    recorded = step(Recorder(bb, counted), stack(bb, params), initial_state(bb), inputs)
    for i in range(cfg.n):
        w, g = _leaves(lane(plain, i, bb)), _leaves(lane(recorded, i, bb))
        assert [_bits(b, x) for x in w] == [_bits(b, x) for x in g]
    one = Count()
    step(Recorder(make_backend("f32"), one), params[0], initial_state(b), lane(inputs, 0, bb))
    assert counted.n >= one.n > 300


@pytest.mark.parametrize("frac", [8, 19, 28])
def test_fixed_division_is_the_truncated_saturating_quotient_of_every_format(frac: int) -> None:
    """The batch divide gives the scalar bits and saturation count for quotients near every
    edge: exact multiples, a hair under an integer, one off either side, the int32 limits,
    huge and tiny divisors, zero divisors, every sign combination."""
    b = Fixed(frac)
    rng = np.random.default_rng(frac)
    a = [int(v) for v in rng.integers(INT32_MIN, INT32_MAX, 3000, endpoint=True)]
    d = [int(v) for v in rng.integers(INT32_MIN, INT32_MAX, 3000, endpoint=True)]
    for q in (1, 3, 2**12 + 1, 2**31 - 2, 2**31 - 1, 2**31, 2**31 + 1, 2**31 + 2, 2**33):
        for x in (1, 3, 1000, 2**20 + 7, INT32_MAX, *a[:20]):  # divisors that put a 2**frac / d near q
            d0 = abs(x << frac) // q
            for dd in (d0 - 1, d0, d0 + 1):
                if 1 <= dd <= INT32_MAX:
                    for sa, sd in ((1, 1), (-1, 1), (1, -1), (-1, -1)):
                        a.append(sa * abs(x))
                        d.append(sd * dd)
    for k in (2**31 - 1, 2**31 - 3, 2**31 + 1, 2**30 + 1, 2**25 + 3):  # a 2**frac = k d - 1: n / d a hair
        d_inv = pow(k, -1, 2**frac)  # under k (a float quotient of such an n rounds up to k)
        if frac >= 20 and d_inv > 1 and (k * d_inv - 1) >> frac <= INT32_MAX:
            for sa, sd in ((1, 1), (-1, 1), (1, -1), (-1, -1)):
                a.append(sa * ((k * d_inv - 1) >> frac))
                d.append(sd * d_inv)
    for j in range(31):  # exact quotients
        a += a[:5]
        d += [2**j] * 5
    a += [INT32_MAX, INT32_MIN, INT32_MIN, 0, 5, -5, 1, -1]
    d += [1, -1, 1, 0, 0, 0, INT32_MAX, INT32_MIN]
    bb = make_batch(b, len(a))
    with np.errstate(all="ignore"):
        got = bb.div(np.array(a, dtype=np.int64), np.array(d, dtype=np.int64))
    want = [b.div(x, y) for x, y in zip(a, d, strict=True)]
    bad = [i for i, w in enumerate(want) if int(got[i]) != w]
    assert not bad, f"q{frac}: {a[bad[0]]} / {d[bad[0]]}: scalar {want[bad[0]]}, batch {int(got[bad[0]])}"
    assert bb.saturations == b.saturations
