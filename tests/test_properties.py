"""Property tests, block by block: the generated C against the Python reference, as raw bits.

Random states and inputs plus the edges: fixed-point saturation at both ends, zero and tiny
denominators, angles near +-pi, servo angles at chi_max, huge and subnormal floats, inf and NaN.
Equality is on the raw bit pattern; the one exception is NaN, whose sign and payload are an
ISA property (x86 produces a negative default NaN, Python's math.nan is positive): two NaNs
count as equal here.  The controller step itself never outputs NaN and is compared strictly.
"""

from __future__ import annotations

import math
import tomllib
from functools import cache
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from busr.control import adrc, consensus, frames, pid, trig
from busr.control.allocation import (
    AllocationParams,
    allocate,
    force_of,
    minimal_base,
    thruster_offsets,
)
from busr.control.controller import RobotInputs, RobotState, step
from busr.numeric.backends import INT32_MAX, INT32_MIN, Backend, make_backend, quiet
from busr.scenario.files import scenario_path
from busr.scenario.parse import parse_config
from busr.scenario.robot_params import robot_params
from sil import layout as structs
from sil.build import Build, build_numeric
from sil.compare import StructComparator
from sil.layout import pack
from sil.runner import CController

pytestmark = pytest.mark.usefixtures("host_compiler")

NUMERICS = ("f64", "f32", "fixed")
OP_NUMERICS = (*NUMERICS, "q8", "q28")  # the ops also at the extremes of the Q formats
EXAMPLES = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


class Impl:
    """One backend in Python and its C build, with conversions between the two."""

    def __init__(self, numeric: str) -> None:
        self.b: Backend = make_backend(numeric)
        self.build: Build = build_numeric(numeric)
        self.ffi = self.build.ffi
        self.lib = self.build.lib
        self.fixed = self.b.kind == "fixed"

    def arg(self, v: Any) -> int | float:
        return int(v) if self.fixed else float(v)

    def val(self, x: Any) -> Any:
        """A C result as a backend value."""
        if self.fixed:
            return int(x)
        return np.float32(x) if self.b.bits_width == 32 else float(x)

    def arr(self, values: Any, n: int | None = None) -> Any:
        vals = [self.arg(v) for v in values]
        return self.ffi.new(f"busr_real[{max(n or len(vals), 1)}]", vals)

    def out(self, n: int) -> Any:
        return self.ffi.new(f"busr_real[{n}]")

    def ptr(self) -> Any:
        return self.ffi.new("busr_real *")

    def same(self, py: Any, c: Any) -> bool:
        if not self.fixed and math.isnan(float(py)) and math.isnan(float(c)):
            return True
        return self.b.bits(py) == self.b.bits(self.val(c))

    def check(self, py: Any, c: Any, what: str = "") -> None:
        assert self.same(py, c), (
            f"{self.b.name} {what}: Python {self.b.to_float(py)!r} (0x{self.b.bits(py):x}) != "
            f"C {self.b.to_float(self.val(c))!r} (0x{self.b.bits(self.val(c)):x})"
        )

    def check_all(self, py: Any, c: Any, what: str = "") -> None:
        for k, v in enumerate(py):
            self.check(v, c[k], f"{what}[{k}]")


@cache
def impl(numeric: str) -> Impl:
    return Impl(numeric)


# ----------------------------------------------------------------------------------------
# strategies


def _float_edges(b: Backend) -> list[float]:
    w = b.bits_width
    tiny = 2.0**-1074 if w == 64 else 2.0**-149
    normal = 2.0**-1022 if w == 64 else 2.0**-126
    fmax = b.to_float(b.from_bits(0x7FEFFFFFFFFFFFFF if w == 64 else 0x7F7FFFFF))
    base = [0.0, tiny, normal, normal - tiny, 1.0, 0.5, 2.0**30, fmax, math.inf, 1e-30, 3.0e38]
    near = [math.pi, math.pi / 2, math.pi / 4, math.tan(math.pi / 8), 1.0, 0.5]
    out = [*base, *(b.to_float(v) for x in near for v in _ulps(b, x, 3))]
    return [s * x for x in out for s in (1.0, -1.0)] + [math.nan]


def _ulps(b: Backend, x: float, k: int) -> list[Any]:
    """The k neighbours of x on each side, in the type (fixed: LSBs)."""
    v = b.const(x)
    if b.kind == "fixed":
        return [max(INT32_MIN, min(INT32_MAX, v + d)) for d in range(-k, k + 1)]
    t = np.float64 if b.bits_width == 64 else np.float32
    down, up = [t(v)], [t(v)]
    for _ in range(k):
        down.append(np.nextafter(down[-1], t(-np.inf)))
        up.append(np.nextafter(up[-1], t(np.inf)))
    return [b.const(float(u)) for u in (*reversed(down[1:]), *up)]


def values(b: Backend, magnitude: float = 100.0) -> st.SearchStrategy[Any]:
    """Any value of the type, weighted towards the edges and towards moderate magnitudes."""
    if b.kind == "fixed":
        one = b.from_int(1)
        edges = [INT32_MIN, INT32_MIN + 1, -one, -1, 0, 1, one, INT32_MAX - 1, INT32_MAX, one // 2, -one // 2]
        m = min(INT32_MAX, int(magnitude * one))
        return st.one_of(
            st.sampled_from(edges),
            st.integers(INT32_MIN, INT32_MAX),
            st.integers(-m, m),
            st.integers(-64, 64),
        )
    w = b.bits_width
    return st.one_of(
        st.sampled_from(_float_edges(b)),
        st.floats(width=w),
        st.floats(-magnitude, magnitude, width=w),
    ).map(b.const)


def angles(b: Backend) -> st.SearchStrategy[Any]:
    """Angles inside the sincos precondition |x| < 2^9: near the quadrant edges, +-pi, tiny."""
    near = [
        x * s for x in (0.0, math.pi / 4, math.pi / 2, 3 * math.pi / 4, math.pi, 2 * math.pi) for s in (1, -1)
    ]
    specials = [v for x in near for v in _ulps(b, x, 4)]
    if b.kind == "fixed":
        lim = min(INT32_MAX, 511 * b.from_int(1))
        return st.one_of(st.sampled_from(specials), st.integers(-lim, lim))
    w = b.bits_width
    tiny = [2.0**-1074 if w == 64 else 2.0**-149, 2.0**-1022 if w == 64 else 2.0**-126]
    return st.one_of(
        st.sampled_from(specials + [b.const(s * t) for t in tiny for s in (1, -1)]),
        st.floats(-511.0, 511.0, width=w).map(b.const),
        st.floats(-4.0, 4.0, width=w).map(b.const),
    )


def vec(b: Backend, n: int, magnitude: float = 100.0) -> st.SearchStrategy[list[Any]]:
    return st.lists(values(b, magnitude), min_size=n, max_size=n)


# ----------------------------------------------------------------------------------------
# numeric ops


BINARY = ("add", "sub", "mul", "div", "min", "max")
COMPARE = ("lt", "le", "gt", "ge", "eq")


@pytest.mark.parametrize("numeric", OP_NUMERICS)
@EXAMPLES
@given(data=st.data())
def test_binary_ops(numeric: str, data: st.DataObject) -> None:
    m = impl(numeric)
    b = m.b
    x, y = data.draw(values(b)), data.draw(values(b))
    with quiet(b):
        for op in BINARY:
            m.check(getattr(b, op)(x, y), getattr(m.lib, f"busr_{op}")(m.arg(x), m.arg(y)), f"{op}({x}, {y})")
        for op in COMPARE:
            assert bool(getattr(b, op)(x, y)) == bool(getattr(m.lib, f"busr_{op}")(m.arg(x), m.arg(y))), op


@pytest.mark.parametrize("numeric", OP_NUMERICS)
@EXAMPLES
@given(data=st.data())
def test_unary_ops(numeric: str, data: st.DataObject) -> None:
    m = impl(numeric)
    b = m.b
    x, lo, hi = data.draw(values(b)), data.draw(values(b)), data.draw(values(b))
    k = data.draw(st.one_of(st.integers(-1024, 1024), st.sampled_from([0, 1, -1, 2**20, -(2**20)])))
    with quiet(b):
        m.check(b.neg(x), m.lib.busr_neg(m.arg(x)), "neg")
        m.check(b.abs(x), m.lib.busr_abs(m.arg(x)), "abs")
        m.check(b.sqrt(x), m.lib.busr_sqrt(m.arg(x)), f"sqrt({x})")
        m.check(b.mul_int(x, k), m.lib.busr_mul_int(m.arg(x), k), f"mul_int({x}, {k})")
        m.check(b.clamp(x, lo, hi), m.lib.busr_clamp(m.arg(x), m.arg(lo), m.arg(hi)), "clamp")
        assert bool(b.is_finite_within(x, hi)) == bool(m.lib.busr_within(m.arg(x), m.arg(hi)))


@pytest.mark.parametrize("numeric", ["q8", "q19", "q28"])
def test_the_host_fixed_sqrt_is_the_floor_square_root_at_every_digit_edge(numeric: str) -> None:
    """The host's branch-free digit loop (the Cortex-M4's is the branching one, run by PIL) on
    the raw values whose a 2^F lies just under, on and just over a perfect square, for roots of
    every bit length, the format's ends and random values."""
    m = impl(numeric)
    frac = m.b.frac_bits
    raws = {1, 2, 3, 4, 5, INT32_MAX, INT32_MAX - 1, 0, -1, INT32_MIN}
    for bits in range(1, 32 + (31 - frac) // 2 + 1):
        for r in (2**bits - 1, 2**bits, 2**bits + 1, 3 * 2 ** (bits - 1)):
            for off in (-1, 0, 1):
                raw = (r * r >> frac) + off
                if INT32_MIN <= raw <= INT32_MAX:
                    raws.add(raw)
    raws |= {int(v) for v in np.random.default_rng(frac).integers(1, INT32_MAX, 5000)}
    bad = [a for a in sorted(raws) if m.lib.busr_sqrt(a) != (math.isqrt(a << frac) if a > 0 else 0)]
    assert not bad, f"{numeric}: busr_sqrt({bad[0]}) = {m.lib.busr_sqrt(bad[0])}"


@pytest.mark.parametrize("numeric", OP_NUMERICS)
@EXAMPLES
@given(data=st.data())
def test_round_to_int(numeric: str, data: st.DataObject) -> None:
    m = impl(numeric)
    b = m.b
    if m.fixed:
        x = data.draw(values(b))
    else:  # the reference's precondition |a| < 2^30; ties and their neighbours
        ties = [v for t in (0.5, 1.5, 2.5, 1e6 + 0.5) for v in _ulps(b, t, 2)]
        x = data.draw(
            st.one_of(
                st.sampled_from(ties + [b.neg(v) for v in ties]),
                st.floats(-(2.0**29), 2.0**29, width=b.bits_width).map(b.const),
            )
        )
    assert b.round_to_int(x) == m.lib.busr_round_to_int(m.arg(x))


# ----------------------------------------------------------------------------------------
# trigonometric kernels


@pytest.mark.parametrize("numeric", (*NUMERICS, "q28"))
@EXAMPLES
@given(data=st.data())
def test_sincos(numeric: str, data: st.DataObject) -> None:
    m = impl(numeric)
    x = data.draw(angles(m.b))
    s, c = m.ptr(), m.ptr()
    m.lib.busr_sincos(m.arg(x), s, c)
    ps, pc = trig.sincos(m.b, x)
    m.check(ps, s[0], f"sin({x})")
    m.check(pc, c[0], f"cos({x})")


@pytest.mark.parametrize("numeric", (*NUMERICS, "q28"))
@EXAMPLES
@given(data=st.data())
def test_polar(numeric: str, data: st.DataObject) -> None:
    m = impl(numeric)
    b = m.b
    y, x = data.draw(values(b)), data.draw(values(b))
    length, angle = m.ptr(), m.ptr()
    m.lib.busr_polar(m.arg(x), m.arg(y), length, angle)
    with quiet(b):
        py_length, py_angle = trig.polar(b, x, y)
    m.check(py_length, length[0], f"polar({x}, {y}) length")
    m.check(py_angle, angle[0], f"polar({x}, {y}) angle")


# ----------------------------------------------------------------------------------------
# frames, consensus, ADRC, PID


@pytest.mark.parametrize("numeric", NUMERICS)
@EXAMPLES
@given(data=st.data())
def test_vs_reference_and_to_rg(numeric: str, data: st.DataObject) -> None:
    m = impl(numeric)
    b = m.b
    c, s = data.draw(values(b, 1.0)), data.draw(values(b, 1.0))
    vertex, leader, v = data.draw(vec(b, 2)), data.draw(vec(b, 3)), data.draw(vec(b, 3))
    out = m.out(3)
    with quiet(b):
        m.lib.busr_vs_reference(m.arg(c), m.arg(s), m.arr(vertex), m.arr(leader), out)
        m.check_all(frames.vs_reference(b, c, s, vertex, leader), out, "vs_reference")
        m.lib.busr_to_rg(m.arg(c), m.arg(s), m.arr(v), out)
        m.check_all(frames.to_rg(b, c, s, v), out, "to_rg")


@pytest.mark.parametrize("numeric", NUMERICS)
@EXAMPLES
@given(data=st.data())
def test_desired_velocity(numeric: str, data: st.DataObject) -> None:
    m = impl(numeric)
    b = m.b
    n = data.draw(st.integers(0, m.build.max_neighbours))
    k1, alpha = data.draw(vec(b, 3, 10.0)), data.draw(values(b, 10.0))
    weights = data.draw(vec(b, n, 10.0))
    pos, ref, ref_vel = data.draw(vec(b, 3)), data.draw(vec(b, 3)), data.draw(vec(b, 3))
    npos = [data.draw(vec(b, 3)) for _ in range(n)]
    nref = [data.draw(vec(b, 3)) for _ in range(n)]
    cn = m.ffi.new(f"busr_real[{max(n, 1)}][3]", [[m.arg(v) for v in q] for q in npos])
    cr = m.ffi.new(f"busr_real[{max(n, 1)}][3]", [[m.arg(v) for v in q] for q in nref])
    message = data.draw(st.sampled_from([0, 1]))
    max_age, age_rate = data.draw(values(b, 10.0)), data.draw(values(b, 10.0))
    age = data.draw(vec(b, n, 10.0))
    valid = [data.draw(st.sampled_from([0, 1, 2])) for _ in range(n)]
    cv = m.ffi.new(f"int32_t[{max(n, 1)}]", valid)
    out = m.out(3)
    with quiet(b):
        m.lib.busr_desired_velocity(
            m.arr(k1), m.arg(alpha), n, m.arr(weights, n), m.arr(pos), m.arr(ref), m.arr(ref_vel), cn, cr,
            message, m.arg(max_age), m.arg(age_rate), m.arr(age, n), cv, out,
        )  # fmt: skip
        py = consensus.desired_velocity(
            b, k1, alpha, n, weights, pos, ref, ref_vel, npos, nref, message, max_age, age_rate, age, valid
        )
        used = m.lib.busr_fresh_count(m.arg(max_age), n, m.arr(age, n), cv)
    m.check_all(py, out, "desired_velocity")
    assert used == consensus.fresh_count(b, max_age, n, age, valid)


@pytest.mark.parametrize("numeric", NUMERICS)
@EXAMPLES
@given(data=st.data())
def test_adrc_blocks(numeric: str, data: st.DataObject) -> None:
    m = impl(numeric)
    b = m.b
    h, l1, l2, b0, z1, z2, y, tau = (data.draw(values(b)) for _ in range(8))
    speed, x1, target, beta, f = (data.draw(values(b)) for _ in range(5))
    # zero and tiny b0 (eq. 28 divides by it)
    b0 = data.draw(st.sampled_from([b0, b.const(0.0), b.neg(b.const(0.0)), _ulps(b, 0.0, 1)[2]]))
    p1, p2 = m.ptr(), m.ptr()
    with quiet(b):
        m.lib.busr_leso(*(m.arg(v) for v in (h, l1, l2, b0, z1, z2, y, tau)), p1, p2)
        e1, e2 = adrc.leso(b, h, l1, l2, b0, z1, z2, y, tau)
        m.check(e1, p1[0], "leso z1")
        m.check(e2, p2[0], "leso z2")
        m.lib.busr_tracking_differentiator(m.arg(h), m.arg(speed), m.arg(x1), m.arg(target), p1, p2)
        t1, tf = adrc.tracking_differentiator(b, h, speed, x1, target)
        m.check(t1, p1[0], "td x1")
        m.check(tf, p2[0], "td f")
        c = m.lib.busr_state_error_feedback(*(m.arg(v) for v in (beta, b0, x1, f, z1, z2)))
        m.check(adrc.state_error_feedback(b, beta, b0, x1, f, z1, z2), c, "lsef")


@pytest.mark.parametrize("numeric", NUMERICS)
@EXAMPLES
@given(data=st.data())
def test_pid_axis(numeric: str, data: st.DataObject) -> None:
    m = impl(numeric)
    b = m.b
    h, kp, ki, kd, integral, err, rate = (data.draw(values(b)) for _ in range(7))
    integrate = data.draw(st.booleans())
    p1, p2 = m.ptr(), m.ptr()
    with quiet(b):
        m.lib.busr_pid_axis(*(m.arg(v) for v in (h, kp, ki, kd, integral, err, rate)), int(integrate), p1, p2)
        tau, i2 = pid.pid_axis(b, h, kp, ki, kd, integral, err, rate, integrate)
    m.check(tau, p1[0], "pid tau")
    m.check(i2, p2[0], "pid integral")


# ----------------------------------------------------------------------------------------
# allocation


def alloc_params(b: Backend) -> st.SearchStrategy[AllocationParams]:
    """Limits from tiny to the edges: chi_max up to just below pi/2, f_max from 1e-3 N."""

    def build(
        limited: bool, auto: bool, base: float, f_max: float, chi: float, f_x_min: float, rate: float | None
    ):
        c = b.const
        return AllocationParams(
            limited,
            auto,
            c(base),
            c(f_max),
            c(chi),
            c(1.0 / math.tan(chi)),
            c(f_x_min),
            rate is not None,
            c(rate or 0.0),
        )

    chi = st.one_of(
        st.sampled_from([math.pi / 6, math.radians(89.9), math.radians(0.1)]), st.floats(0.01, 1.55)
    )
    return st.builds(
        build,
        st.booleans(),
        st.booleans(),
        st.floats(0.0, 10.0),
        st.one_of(st.just(3.8), st.floats(1e-3, 50.0)),
        chi,
        st.one_of(st.just(0.1), st.just(0.0), st.floats(0.0, 2.0)),
        st.one_of(st.none(), st.just(0.2094), st.floats(0.0, 1.0)),
    )


def _c_alloc_params(m: Impl, p: AllocationParams) -> Any:
    return m.ffi.new(
        "busr_alloc_params *",
        {
            "limited": int(p.limited),
            "auto_base": int(p.auto_base),
            "rate_limited": int(p.rate_limited),
            **{
                k: m.arg(getattr(p, k))
                for k in ("f_x_base", "f_max", "chi_max", "cot_chi_max", "f_x_min", "servo_step_max")
            },
        },
    )


@pytest.mark.parametrize("numeric", NUMERICS)
@EXAMPLES
@given(data=st.data())
def test_allocation_blocks(numeric: str, data: st.DataObject) -> None:
    m = impl(numeric)
    b = m.b
    tau_u, tau_v, fz, cot, f_x_min = (data.draw(values(b)) for _ in range(5))
    thrust = data.draw(vec(b, 4, 10.0))
    p = data.draw(alloc_params(b))
    # servo angles at and around +-chi_max, and anywhere inside the sincos precondition
    at_limit = [v for x in (b.to_float(p.chi_max), -b.to_float(p.chi_max)) for v in _ulps(b, x, 2)]
    servo = [data.draw(st.one_of(st.sampled_from(at_limit), angles(b))) for _ in range(4)]
    out = m.out(4)
    with quiet(b):
        m.lib.busr_thruster_offsets(m.arg(tau_u), m.arg(tau_v), out)
        offsets = thruster_offsets(b, tau_u, tau_v)
        m.check_all(offsets, out, "thruster_offsets")
        c = m.lib.busr_minimal_base(m.arg(cot), m.arg(f_x_min), out, m.arg(fz))
        m.check(minimal_base(b, cot, f_x_min, offsets, fz), c, "minimal_base")
        force = m.out(3)
        m.lib.busr_force_of(m.arr(thrust), m.arr(servo), force)
        m.check_all(force_of(b, thrust, servo), force, "force_of")


@pytest.mark.parametrize("numeric", NUMERICS)
@EXAMPLES
@given(data=st.data())
def test_allocate(numeric: str, data: st.DataObject) -> None:
    m = impl(numeric)
    b = m.b
    p = data.draw(alloc_params(b))
    tau = data.draw(st.one_of(vec(b, 3, 20.0), vec(b, 3)))
    prev = [data.draw(angles(b)) for _ in range(4)]
    out = m.ffi.new("busr_allocation *")
    with quiet(b):
        m.lib.busr_allocate(_c_alloc_params(m, p), m.arr(tau), m.arr(prev), out)
        al = allocate(b, p, tau, prev)
    m.check_all(al.thrust, out.thrust, "thrust")
    m.check_all(al.servo, out.servo, "servo")
    m.check_all(al.achieved, out.achieved, "achieved")
    assert al.saturation == out.saturation


# ----------------------------------------------------------------------------------------
# the whole controller step, compared strictly (no NaN ever leaves it)


@cache
def _base_config() -> dict:
    return tomllib.loads(scenario_path("straight").read_text(encoding="utf-8"))


@st.composite
def controller_setups(draw: st.DrawFn, b: Backend) -> tuple:
    """Parameters from a config with random gains, limits and graph, for one robot."""
    data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in _base_config().items()}
    gain = st.floats(0.01, 100.0)
    data["adrc"] = {k: [draw(gain) for _ in range(3)] for k in ("k1", "td_speed", "bandwidth", "b0", "beta")}
    data["pid"] = {"kp": draw(gain), "ki": draw(st.floats(0.0, 10.0)), "kd": draw(st.floats(0.0, 10.0))}
    data["allocation"] = {
        "f_max": draw(st.floats(0.1, 20.0)),
        "chi_max_deg": draw(st.one_of(st.just(30.0), st.floats(0.5, 89.5))),
        "f_x_base": draw(st.one_of(st.just("auto"), st.floats(0.0, 5.0))),
        "f_x_min": draw(st.floats(0.0, 1.0)),
    }
    data["limits"] = {"v_max": draw(st.floats(0.05, 5.0)), "position": 1000.0, "velocity": 50.0, "yaw": 4.0}
    data["formation"] = {"radius": draw(st.floats(0.1, 10.0)), "yaw": draw(st.floats(-math.pi, math.pi))}
    if draw(st.booleans()):  # complete graph with random weights: two neighbours each
        w = [[0.0 if i == j else draw(st.floats(0.1, 2.0)) for j in range(3)] for i in range(3)]
        data["graph"] = {"adjacency": w, "leader": [1.0, 1.0, 1.0]}
    if draw(st.booleans()):  # the link model's parameters: method, age limit, age discount
        method = draw(st.sampled_from(["position", "error"]))
        data["comms"] = {"method": method, "max_age": draw(st.floats(0.01, 5.0))}
        if draw(st.booleans()):
            data["comms"]["age_discount"] = draw(st.floats(0.05, 10.0))
    cfg = parse_config(data, "random")
    robot = draw(st.integers(0, cfg.n - 1))
    controller = draw(st.sampled_from(["adrc", "pid"]))
    actuators = draw(st.sampled_from(["ideal", "limited"]))
    return cfg, robot, robot_params(cfg, b, robot, controller, actuators)


def moderate(b: Backend, limit: float) -> st.SearchStrategy[Any]:
    """Values |x| <= limit (rounded to the type), with zero, subnormals and the limit among them."""
    limit = b.to_float(b.const(limit))
    edges = [0.0, limit, -limit, 1e-3, -1e-3]
    if b.kind == "fixed":
        one = b.from_int(1)
        m = int(limit * one)
        return st.one_of(st.sampled_from([b.const(x) for x in edges] + [1, -1]), st.integers(-m, m))
    w = b.bits_width
    tiny = 2.0**-1074 if w == 64 else 2.0**-149
    return st.one_of(
        st.sampled_from([b.const(x) for x in (*edges, tiny, -tiny, -0.0)]),
        st.floats(-limit, limit, width=w).map(b.const),
    )


@pytest.mark.parametrize("numeric", NUMERICS)
@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_step(numeric: str, data: st.DataObject) -> None:
    m = impl(numeric)
    b = m.b
    cfg, robot, p = data.draw(controller_setups(b))
    n = len(p.neighbour_weight)
    # mostly valid inputs and moderate states; sometimes anything (out of range, inf, NaN, saturated)
    wild_inputs, wild_state = data.draw(st.booleans()) and data.draw(st.booleans()), data.draw(st.booleans())
    pos = values(b) if wild_inputs else st.one_of(moderate(b, 20.0), moderate(b, 1000.0))
    vel = values(b) if wild_inputs else st.one_of(moderate(b, 2.0), moderate(b, 50.0))
    yaw_near_pi = [v for x in (math.pi, -math.pi) for v in _ulps(b, x, 3)]
    yaw = st.one_of(st.sampled_from(yaw_near_pi), moderate(b, math.pi), *([values(b)] if wild_inputs else []))
    state = values(b) if wild_state else moderate(b, 50.0)

    def three(x: st.SearchStrategy[Any]) -> list[Any]:
        return data.draw(st.lists(x, min_size=3, max_size=3))

    s = RobotState(
        three(state),
        three(state),
        three(state),
        three(state),
        [data.draw(angles(b)) for _ in range(4)],
        data.draw(st.sampled_from([0, 1])),
    )
    inp = RobotInputs(
        pos=three(pos),
        yaw=data.draw(yaw),
        vel=three(vel),
        leader_pos=three(pos),
        leader_vel=three(vel),
        neighbour_pos=[three(pos) for _ in range(n)],
        neighbour_age=[data.draw(values(b) if wild_inputs else moderate(b, 4.0)) for _ in range(n)],
        neighbour_valid=[data.draw(st.sampled_from([0, 1, 2] if wild_inputs else [0, 1])) for _ in range(n)],
    )
    c = CController(m.build, 1)
    pack(c.params, 0, p)
    pack(c.state, 0, s)
    pack(c.inputs, 0, inp)
    c.step_single()
    out, nxt = step(b, p, s, inp)
    event(f"fault={out.fault} saturation={'yes' if out.saturation else 'no'}")
    for cmp, py, bits in (
        (StructComparator(b, structs.OUTPUTS, "outputs", m.build.max_neighbours), out, c.output_bits()),
        (StructComparator(b, structs.STATE, "state", m.build.max_neighbours), nxt, c.state_bits()),
    ):
        want, got = cmp.python_row(py), cmp.c_rows(bits)[0]
        bad = [cmp.names[k] for k in range(len(want)) if want[k] != got[k]]
        assert not bad, f"{b.name} {cmp.label} differ in {bad} (fault {out.fault}, robot {robot})"
