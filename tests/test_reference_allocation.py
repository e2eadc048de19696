"""X-mode thrust allocation (eq. 10-16) with the Table 1 limits (busr.control.allocation).

Hand reference (float64, libm), eq. 13-16 with f_z_base = 0:
    du = sqrt(2)/4 tau_u, dv = sqrt(2)/4 tau_v
    d = (-du - dv, du - dv, du + dv, -du + dv)                      eq. 13 offsets
    f_z = tau_w / 4                                                 eq. 14
    auto base = max_i(max(cot(chi_max) |f_z|, f_x_min) - d_i)       (docs/equations.md)
    F_i = sqrt(f_xi^2 + f_z^2), chi_i = atan2(f_z, f_xi)            eq. 15-16
and B_X F with the heave sign of eq. 12/14:
    tau_u = (-F1 c1 + F2 c2 + F3 c3 - F4 c4) / sqrt 2,  tau_v = (-F1 c1 - F2 c2 + F3 c3 + F4 c4) / sqrt 2,
    tau_w = sum F_i s_i
"""

from __future__ import annotations

import math
import tomllib

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from busr.control.allocation import allocate, force_of
from busr.numeric.backends import make_backend
from busr.scenario.files import scenario_path
from busr.scenario.parse import parse_config
from busr.scenario.robot_params import robot_params
from busr.sim.plant import thruster_force

BACKENDS = ("f64", "f32", "fixed")
F_MAX = 3.8  # N, Table 1
CHI_MAX = math.pi / 6  # Table 1 / section 2.3
F_X_MIN = 0.1  # N, docs/config.md
LSB = 2.0**-19
SQ2 = math.sqrt(2.0)


def alloc_params(b, limited: bool, f_x_base: float | None = None):
    data = tomllib.loads(scenario_path("straight").read_text())
    data["allocation"] = {"f_max": F_MAX, "chi_max_deg": 30.0, "f_x_min": F_X_MIN}
    if f_x_base is not None:
        data["allocation"]["f_x_base"] = f_x_base
    cfg = parse_config(data)
    return robot_params(cfg, b, 0, "adrc", "limited" if limited else "ideal").alloc


def hand_allocation(tau, base=None):
    du = SQ2 / 4 * tau[0]
    dv = SQ2 / 4 * tau[1]
    d = [-du - dv, du - dv, du + dv, -du + dv]  # eq. 13
    fz = tau[2] / 4  # eq. 14
    if base is None:
        need = max(abs(fz) / math.tan(CHI_MAX), F_X_MIN)
        base = max(need - di for di in d)
    fx = [base + di for di in d]
    thrust = [math.sqrt(f * f + fz * fz) for f in fx]  # eq. 15
    servo = [math.atan2(fz, f) for f in fx]  # eq. 16, atan2 semantics
    return thrust, servo


def hand_force(thrust, servo):
    c = [math.cos(x) for x in servo]
    s = [math.sin(x) for x in servo]
    fu = (-thrust[0] * c[0] + thrust[1] * c[1] + thrust[2] * c[2] - thrust[3] * c[3]) / SQ2
    fv = (-thrust[0] * c[0] - thrust[1] * c[1] + thrust[2] * c[2] + thrust[3] * c[3]) / SQ2
    fw = sum(f * x for f, x in zip(thrust, s, strict=True))
    return [fu, fv, fw]


def tol(name: str, thrust) -> float:
    """Round-trip tolerance of B_X F: each component sums four F_i (cos, sin) products.

    f64 / f32: 8 roundings of the sum's scale (1 + sum F); q19: the kernels' errors (sin/cos
    <= 4 LSB, atan2 <= 4 LSB, hypot ~3 LSB) multiplied by F_i, about 12 LSB per newton."""
    total = 1.0 + sum(abs(f) for f in thrust)
    if name == "f64":
        return 8 * 2.0**-52 * total
    if name == "f32":
        return 8 * 2.0**-23 * total
    return 12 * LSB * total


def run(b, p, tau):
    a = allocate(b, p, [b.from_input(t) for t in tau], [b.const(0.0)] * 4)
    f = b.to_float
    return a, [f(v) for v in a.thrust], [f(v) for v in a.servo], [f(v) for v in a.achieved]


def within_limits(b, p, a) -> bool:
    zero = b.const(0.0)
    neg = b.neg(p.chi_max)
    return all(b.le(zero, f) and b.le(f, p.f_max) for f in a.thrust) and all(
        b.le(neg, c) and b.le(c, p.chi_max) for c in a.servo
    )


# ----------------------------------------------------------------------------------------
# worked examples


@pytest.mark.parametrize("name", BACKENDS)
def test_auto_base_worked_example(name):
    b = make_backend(name)
    tau = (1.0, -0.5, 0.4)
    # by hand: du = 0.35355, dv = -0.17678; d = (-0.17678, 0.53033, 0.17678, -0.53033);
    # f_z = 0.1; need = max(0.1 sqrt 3, 0.1) = 0.17321; base = need + 0.53033 = 0.70354
    base = 0.1 * math.sqrt(3.0) + (SQ2 / 4 * 1.0 + SQ2 / 4 * 0.5)
    fx = [
        base - SQ2 / 4 * 1.0 + SQ2 / 4 * 0.5,
        base + SQ2 / 4 * 1.0 + SQ2 / 4 * 0.5,
        base + SQ2 / 4 * 1.0 - SQ2 / 4 * 0.5,
        base - SQ2 / 4 * 1.0 - SQ2 / 4 * 0.5,
    ]
    thrust = [math.sqrt(x * x + 0.01) for x in fx]
    servo = [math.atan(0.1 / x) for x in fx]
    assert abs(servo[3] - CHI_MAX) <= 1e-15  # thruster 4 sits at the servo limit: minimal base
    a, got_f, got_c, _ = run(b, alloc_params(b, limited=False), tau)
    res = {"f64": 1e-15, "f32": 1e-6, "fixed": 8 * LSB}[name]
    for i in range(4):
        assert abs(got_f[i] - thrust[i]) <= res * 2
        assert abs(got_c[i] - servo[i]) <= res * 2
    assert a.saturation == 0


@pytest.mark.parametrize("name", BACKENDS)
def test_zero_demand_uses_the_floor(name):
    # tau = 0: d = 0, f_z = 0, need = f_x_min, so every thruster pushes f_x_min horizontally and
    # the four horizontal forces cancel
    b = make_backend(name)
    a, thrust, servo, achieved = run(b, alloc_params(b, limited=True), (0.0, 0.0, 0.0))
    zero = b.bits(b.const(0.0))
    assert [b.bits(v) for v in a.thrust] == [b.bits(b.const(F_X_MIN))] * 4
    assert [b.bits(v) for v in a.servo] == [zero] * 4
    assert [b.bits(v) for v in force_of(b, a.thrust, a.servo)] == [zero] * 3
    assert a.saturation == 0


@pytest.mark.parametrize("name", BACKENDS)
def test_fixed_base_ideal_worked_example(name):
    # the paper's fixed f_x_base = 1 N: f_xi = 1 + d_i
    b = make_backend(name)
    tau = (1.0, -0.5, 0.4)
    thrust, servo = hand_allocation(tau, base=1.0)
    assert abs(thrust[0] - math.sqrt((1 - SQ2 / 4 + SQ2 / 8) ** 2 + 0.01)) <= 1e-15
    a, got_f, got_c, achieved = run(b, alloc_params(b, limited=False, f_x_base=1.0), tau)
    res = {"f64": 2e-15, "f32": 2e-6, "fixed": 16 * LSB}[name]
    for i in range(4):
        assert abs(got_f[i] - thrust[i]) <= res
        assert abs(got_c[i] - servo[i]) <= res
    assert a.saturation == 0
    assert [b.bits(v) for v in a.achieved] == [b.bits(b.from_input(t)) for t in tau]  # ideal: = tau
    back = [b.to_float(v) for v in force_of(b, a.thrust, a.servo)]
    assert all(abs(x - t) <= tol(name, got_f) for x, t in zip(back, tau, strict=True))


def test_fixed_base_negative_horizontal_component_keeps_its_sign():
    # f_x_base = 0.2 N and tau_u = -2 N: f_x2 = f_x3 = 0.2 - 0.7071 < 0.  eq. 16's arctan would
    # lose the sign; atan2 gives chi near pi, and B_X F = tau still holds (ideal actuators)
    b = make_backend("f64")
    tau = (-2.0, 0.0, 0.4)
    a, thrust, servo, _ = run(b, alloc_params(b, limited=False, f_x_base=0.2), tau)
    fx2 = 0.2 + SQ2 / 4 * -2.0
    assert fx2 < 0
    assert abs(servo[1] - (math.pi - math.atan(0.1 / -fx2))) <= 1e-15
    assert abs(thrust[1] - math.sqrt(fx2 * fx2 + 0.01)) <= 1e-15
    back = force_of(b, a.thrust, a.servo)
    assert all(abs(x - t) <= 1e-14 for x, t in zip(back, tau, strict=True))
    assert all(abs(x - t) <= 1e-14 for x, t in zip(thruster_force(thrust, servo), tau, strict=True))


def test_limited_infeasible_surge_flags_and_scale():
    b = make_backend("f64")
    tau = (20.0, 0.0, 0.0)
    # by hand: d = (-7.071, 7.071, 7.071, -7.071), f_z = 0, need = f_x_min, base = 0.1 + 7.071;
    # F = (0.1, 14.24, 14.24, 0.1): thrusters 2 and 3 exceed 3.8 N; scale = 3.8 / 14.24
    big = 0.1 + 2 * SQ2 / 4 * 20.0
    scale = F_MAX / big
    a, thrust, servo, achieved = run(b, alloc_params(b, limited=True), tau)
    assert a.saturation == 0b0110
    assert abs(thrust[1] - F_MAX) <= 1e-15 and abs(thrust[2] - F_MAX) <= 1e-15
    assert abs(thrust[0] - 0.1 * scale) <= 1e-15 and abs(thrust[3] - 0.1 * scale) <= 1e-15
    assert servo == [0.0] * 4
    # the achieved force is the demand scaled along its own direction
    assert abs(achieved[0] - 20.0 * scale) <= 1e-13
    assert abs(achieved[1]) <= 1e-14 and abs(achieved[2]) <= 1e-14


def test_limited_infeasible_heave_flags_every_thruster():
    b = make_backend("f64")
    # tau_w = 40: f_z = 10, base = 10 cot 30 = 17.32, F = 20 N each: all four thrusts clipped
    a, thrust, servo, achieved = run(b, alloc_params(b, limited=True), (0.0, 0.0, 40.0))
    assert a.saturation & 0xF == 0xF
    assert all(abs(f - F_MAX) <= 1e-15 for f in thrust)
    assert all(abs(c - CHI_MAX) <= 1e-15 for c in servo)
    assert abs(achieved[2] - 40.0 * F_MAX / 20.0) <= 1e-13  # 4 * 3.8 * sin(30 deg) = 7.6 N


def test_limited_fixed_base_servo_clip():
    # f_x_base = 0.5 N, tau_w = 4 N: f_z = 1 N, chi = atan2(1, 0.5) = 63 deg > 30 deg on all four
    # servos; F = sqrt(1.25) N is within 3.8 N.  Clipping the angle leaves 4 F sin(30 deg) of heave.
    b = make_backend("f64")
    a, thrust, servo, achieved = run(b, alloc_params(b, limited=True, f_x_base=0.5), (0.0, 0.0, 4.0))
    assert a.saturation == 0xF0
    assert all(abs(f - math.sqrt(1.25)) <= 1e-15 for f in thrust)
    assert all(abs(c - CHI_MAX) <= 1e-15 for c in servo)
    assert abs(achieved[0]) <= 1e-15 and abs(achieved[1]) <= 1e-15
    assert abs(achieved[2] - 4 * math.sqrt(1.25) * 0.5) <= 1e-14


def test_limited_fixed_base_reversed_thrusters():
    # f_x_base = 0.2 N, tau_u = -2 N: f_x = (0.907, -0.507, -0.507, 0.907), f_z = 0, so chi_2 = chi_3
    # = pi (clipped to +30 deg, flags 5 and 6) while F_i = |f_xi| stays below 3.8 N
    b = make_backend("f64")
    a, thrust, servo, achieved = run(b, alloc_params(b, limited=True, f_x_base=0.2), (-2.0, 0.0, 0.0))
    assert a.saturation == 0b0110_0000
    f_out, f_in = 0.2 + SQ2 / 2, SQ2 / 2 - 0.2
    assert abs(thrust[0] - f_out) <= 1e-15 and abs(thrust[1] - f_in) <= 1e-15
    assert servo == [0.0, CHI_MAX, CHI_MAX, 0.0] or all(
        abs(x - y) <= 1e-15 for x, y in zip(servo, [0.0, CHI_MAX, CHI_MAX, 0.0], strict=True)
    )
    c30 = math.cos(CHI_MAX)
    hand = [(-2 * f_out + 2 * f_in * c30) / SQ2, 0.0, 2 * f_in * math.sin(CHI_MAX)]
    assert all(abs(x - y) <= 1e-14 for x, y in zip(achieved, hand, strict=True))


# ----------------------------------------------------------------------------------------
# properties (hypothesis)

forces = st.floats(min_value=-200.0, max_value=200.0)
small = st.floats(min_value=-5.0, max_value=5.0)


@settings(deadline=None, max_examples=300)
@given(tau=st.tuples(forces, forces, forces), fixed_base=st.sampled_from([None, 0.0, 1.0, 5.0]))
def test_ideal_round_trip_any_demand(tau, fixed_base):
    """Ideal actuators: B_X F = tau for every demand, auto or fixed base (eq. 10-16)."""
    b = make_backend("f64")
    a, thrust, servo, _ = run(b, alloc_params(b, limited=False, f_x_base=fixed_base), tau)
    hand_f, hand_c = hand_allocation(tau, base=fixed_base)
    assert all(abs(x - y) <= 4e-15 * (1 + abs(y)) for x, y in zip(thrust, hand_f, strict=True))
    # servo angles equal eq. 16 (+-pi are the same direction when f_z = -0.0 or +0.0)
    assert all(
        abs(x - y) <= 1e-13 or abs(abs(x) - math.pi) <= 1e-13 for x, y in zip(servo, hand_c, strict=True)
    )
    assert a.saturation == 0
    for back in (force_of(b, a.thrust, a.servo), thruster_force(thrust, servo)):
        assert all(abs(x - t) <= tol("f64", thrust) for x, t in zip(back, tau, strict=True))
    if fixed_base is None:  # auto base: angle and sign limits hold by construction, even when ideal,
        # up to the rounding of f_xi = (need - d_j) + d_i: ulp(200 N) / F_min ~ 1e-13 rad
        assert all(f > 0 for f in thrust)
        assert all(abs(c) <= CHI_MAX + 1e-12 for c in servo)


def _hand_peak(tau):
    return max(hand_allocation(tau)[0])


@pytest.mark.parametrize("name", BACKENDS)
@settings(deadline=None, max_examples=200)
@given(tau=st.tuples(small, small, small))
def test_limited_round_trip_where_feasible(name, tau):
    """Limited mode, demand within the thrusters' reach: B_X F = tau, via the kernels (force_of),
    via the plant's libm (thruster_force) and as reported (achieved)."""
    assume(_hand_peak(tau) < F_MAX * (1 - 1e-4))
    b = make_backend(name)
    p = alloc_params(b, limited=True)
    a, thrust, servo, achieved = run(b, p, tau)
    assert within_limits(b, p, a)
    assert a.saturation & 0xF == 0
    t = [b.to_float(b.from_input(x)) for x in tau]
    eps = tol(name, thrust)
    for back in (
        [b.to_float(v) for v in force_of(b, a.thrust, a.servo)],
        list(thruster_force(thrust, servo)),
        achieved,
    ):
        assert all(abs(x - y) <= eps for x, y in zip(back, t, strict=True)), (back, t)


@pytest.mark.parametrize("name", BACKENDS)
@settings(deadline=None, max_examples=200)
@given(tau=st.tuples(small, small, small))
def test_limited_feasible_demand_sets_no_flag(name, tau):
    """A demand the thrusters can produce is not saturated: no flag at all.  With the auto base the
    servo limit holds by construction (docs/equations.md), so no servo flag either."""
    assume(_hand_peak(tau) < F_MAX * (1 - 1e-4))
    b = make_backend(name)
    a, *_ = run(b, alloc_params(b, limited=True), tau)
    assert a.saturation == 0, f"saturation flags {a.saturation:#x} for a feasible demand {tau}"


@pytest.mark.parametrize("name", BACKENDS)
@settings(deadline=None, max_examples=200)
@given(
    tau=st.tuples(forces, forces, forces) | st.tuples(small, small, small),
    fixed_base=st.sampled_from([None, None, 0.0, 0.5, 2.0]),
)
def test_limited_limits_always_hold(name, tau, fixed_base):
    """0 <= F_i <= f_max and |chi_i| <= chi_max for any demand, feasible or not, any base."""
    b = make_backend(name)
    p = alloc_params(b, limited=True, f_x_base=fixed_base)
    a, thrust, servo, achieved = run(b, p, tau)
    assert within_limits(b, p, a)
    assert all(0.0 <= f <= F_MAX for f in thrust)
    assert all(abs(c) <= b.to_float(p.chi_max) for c in servo)
    # the reported achieved force is what those thrusts and angles produce
    back = [b.to_float(v) for v in force_of(b, a.thrust, a.servo)]
    assert [b.to_float(b.from_input(x)) for x in back] == achieved


@settings(deadline=None, max_examples=300)
@given(tau=st.tuples(forces, forces, forces))
def test_limited_infeasible_is_scaled_along_the_demand(tau):
    """Auto base, demand beyond the thrusters: every F_i is scaled by f_max / peak (chi unchanged),
    so the achieved force is s * tau with s = f_max / peak, and flag i marks F_i > f_max."""
    hand_f, hand_c = hand_allocation(tau)
    peak = max(hand_f)
    assume(peak > F_MAX * (1 + 1e-6))
    assume(all(abs(f - F_MAX) > 1e-9 for f in hand_f))
    b = make_backend("f64")
    a, thrust, servo, achieved = run(b, alloc_params(b, limited=True), tau)
    s = F_MAX / peak
    assert 0 < s < 1
    assert a.saturation & 0xF == sum(1 << i for i, f in enumerate(hand_f) if f > F_MAX)
    assert all(abs(x - s * y) <= 1e-14 * (1 + y) for x, y in zip(thrust, hand_f, strict=True))
    # angles: f_xi = (need - d_j) + d_i cancels offsets of up to 140 N, so chi carries an error of
    # about ulp(140) / F_i ~ 1e-13 rad (also in the hand value); it reaches the force as F_i dchi
    assert all(abs(x - y) <= 1e-12 for x, y in zip(servo, hand_c, strict=True))
    for back in (achieved, list(thruster_force(thrust, servo))):
        assert all(abs(x - s * t) <= 2e-12 for x, t in zip(back, tau, strict=True)), (back, s, tau)
    # and it really is short of the demand: |tau - achieved| = (1 - s) |tau|
    miss = math.dist(tau, achieved)
    assert abs(miss - (1 - s) * math.hypot(*tau)) <= 1e-12
