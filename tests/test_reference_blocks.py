"""Controller blocks against values worked by hand from the paper's equations.

Every expected value below is plain arithmetic on the inputs, with the equation named; nothing
calls the code under test to get an expected value.  Two kinds of cases per block:

* dyadic inputs (multiples of 2**-6 and small powers of two): every op is exact in binary64,
  binary32 and Q12.19, so all three backends must give the hand value bit for bit;
* realistic inputs (the paper's h = 0.02, omega = 30, b = 2.37, ...): f64 within 1e-15..1e-14
  relative (a few roundings), f32 and fixed within their resolution.  For f32 / fixed the hand
  value is computed from the inputs *as the backend rounded them*, so the tolerance only has
  to cover the rounding of the block's own ops.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from busr.control import adrc, consensus, frames, pid
from busr.numeric.backends import make_backend
from busr.scenario import graph
from busr.scenario.files import scenario_path
from busr.scenario.parse import parse_config
from busr.scenario.robot_params import robot_params

BACKENDS = ("f64", "f32", "fixed")
LSB = 2.0**-19


def exact(b, values):
    """Bits of the hand values in backend b (dyadic values are exact there)."""
    return [b.bits(b.const(v)) for v in values]


def bits(b, values):
    return [b.bits(v) for v in values]


def rounded(b, x: float) -> float:
    """The real value the backend holds for the constant x."""
    return b.to_float(b.const(x))


def resolution(name: str, scale: float, ops: int) -> float:
    """Tolerance for `ops` rounded ops on values of magnitude <= scale.

    f64 / f32: half an ulp per op at the scale, doubled for slack; fixed: half an LSB per mul,
    a whole LSB per truncating div, counted as one LSB per op (plus one for slack)."""
    if name == "f64":
        return ops * 2.0**-52 * max(scale, 1.0)
    if name == "f32":
        return ops * 2.0**-23 * max(scale, 1.0)
    return (ops + 1) * LSB


# ----------------------------------------------------------------------------------------
# eq. 21: vertices of the regular polygon


def test_vertex_offset_triangle_of_section_4():
    r3 = math.sqrt(3.0)
    # eq. 21 with R_vs = 2, n = 3: (2 cos 0, 2 sin 0), (2 cos 2pi/3, 2 sin 2pi/3), (2 cos 4pi/3, ...)
    expected = [(2.0, 0.0), (-1.0, r3), (-1.0, -r3)]
    got = [frames.vertex_offset(2.0, i, 3) for i in range(3)]
    for (x, y), (ex, ey) in zip(got, expected, strict=True):
        assert abs(x - ex) <= 1e-15 and abs(y - ey) <= 1e-15
    # section 4.1: an equilateral triangle of side 2 sqrt(3)
    for i, j in ((0, 1), (1, 2), (0, 2)):
        assert abs(math.dist(got[i], got[j]) - 2.0 * r3) <= 1e-14


def test_vertex_offset_square_and_pair():
    for i, (ex, ey) in enumerate([(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0)]):
        x, y = frames.vertex_offset(1.0, i, 4)
        assert abs(x - ex) <= 1e-15 and abs(y - ey) <= 1e-15
    # section 5 (two robots, R_vs = 0.2): 0.4 m apart on the x axis of the VS frame
    (x0, y0), (x1, y1) = frames.vertex_offset(0.2, 0, 2), frames.vertex_offset(0.2, 1, 2)
    assert (x0, y0) == (0.2, 0.0)
    assert abs(x1 + 0.2) <= 1e-16 and abs(y1) <= 1e-16


# ----------------------------------------------------------------------------------------
# eq. 22: vertex rotated by gamma0 and moved to the leader


@pytest.mark.parametrize("name", BACKENDS)
def test_vs_reference_dyadic_exact(name):
    b = make_backend(name)
    c = b.const
    vertex = [c(1.5), c(-0.25)]
    leader = [c(0.5), c(2.0), c(-1.25)]
    # gamma0 = pi/2: cos 0, sin 1 -> x = 0*1.5 - 1*(-0.25) + 0.5, y = 1*1.5 + 0*(-0.25) + 2.0
    got = frames.vs_reference(b, c(0.0), c(1.0), vertex, leader)
    assert bits(b, got) == exact(b, [0 * 1.5 - 1 * (-0.25) + 0.5, 1 * 1.5 + 0 * (-0.25) + 2.0, -1.25])
    # gamma0 = pi: cos -1, sin 0
    got = frames.vs_reference(b, c(-1.0), c(0.0), vertex, leader)
    assert bits(b, got) == exact(b, [-1.5 + 0.5, 0.25 + 2.0, -1.25])


@pytest.mark.parametrize("name", BACKENDS)
def test_vs_reference_rotated_triangle(name):
    b = make_backend(name)
    r3 = math.sqrt(3.0)
    cg, sg = math.cos(math.pi / 6), math.sin(math.pi / 6)
    vx, vy = -1.0, r3  # vertex 2 of the section-4 triangle
    lp = (0.3, -0.2, -0.5)
    # eq. 22 with gamma0 = pi/6 on the rounded inputs
    cgr, sgr, vxr, vyr = (rounded(b, v) for v in (cg, sg, vx, vy))
    lpr = [rounded(b, v) for v in lp]
    expected = [cgr * vxr - sgr * vyr + lpr[0], sgr * vxr + cgr * vyr + lpr[1], lpr[2]]
    got = frames.vs_reference(
        b, b.const(cg), b.const(sg), [b.const(vx), b.const(vy)], [b.const(v) for v in lp]
    )
    for g, e in zip(got, expected, strict=True):
        assert abs(b.to_float(g) - e) <= resolution(name, 2.0, 4)
    if name == "f64":
        # and in closed form: x = -sqrt(3)/2 - sqrt(3)/2 + 0.3, y = -1/2 + 3/2 - 0.2
        assert abs(b.to_float(got[0]) - (0.3 - r3)) <= 1e-15
        assert abs(b.to_float(got[1]) - 0.8) <= 1e-15


# ----------------------------------------------------------------------------------------
# eq. 17: inertial -> rotating global frame


@pytest.mark.parametrize("name", BACKENDS)
def test_to_rg_dyadic_exact(name):
    b = make_backend(name)
    c = b.const
    v = [c(1.5), c(-0.25), c(0.75)]
    # theta = pi/2: x_rg = c x + s y = -0.25, y_rg = -s x + c y = -1.5, z_rg = z
    assert bits(b, frames.to_rg(b, c(0.0), c(1.0), v)) == exact(b, [-0.25, -1.5, 0.75])
    # theta = 0: identity
    assert bits(b, frames.to_rg(b, c(1.0), c(0.0), v)) == exact(b, [1.5, -0.25, 0.75])
    # theta = -pi/2: x_rg = -y, y_rg = x
    assert bits(b, frames.to_rg(b, c(0.0), c(-1.0), v)) == exact(b, [0.25, 1.5, 0.75])


@pytest.mark.parametrize("name", BACKENDS)
def test_to_rg_general_angle(name):
    b = make_backend(name)
    th = 0.3
    ct, st = math.cos(th), math.sin(th)
    v = (1.2, -0.7, 2.5)
    ctr, str_ = rounded(b, ct), rounded(b, st)
    vr = [rounded(b, x) for x in v]
    # eq. 17
    expected = [ctr * vr[0] + str_ * vr[1], -str_ * vr[0] + ctr * vr[1], vr[2]]
    got = frames.to_rg(b, b.const(ct), b.const(st), [b.const(x) for x in v])
    for g, e in zip(got, expected, strict=True):
        assert abs(b.to_float(g) - e) <= resolution(name, 2.0, 3)


def test_to_rg_inverts_the_kinematics_rotation():
    # eq. 17 is the transpose of J(theta) of eq. 4: rotating back gives the inertial vector
    b = make_backend("f64")
    for th in (-3.0, -1.0, 0.3, 2.5):
        c, s = math.cos(th), math.sin(th)
        v = [3.0, -4.0, 1.0]
        xr, yr, zr = frames.to_rg(b, c, s, v)
        assert abs((c * xr - s * yr) - v[0]) <= 1e-14
        assert abs((s * xr + c * yr) - v[1]) <= 1e-14
        assert zr == v[2]
        assert abs(math.hypot(xr, yr) - 5.0) <= 1e-14
    # a 3-4-5 rotation: cos 0.6, sin 0.8 maps (3, 4) to (5, 0)
    x, y, _ = frames.to_rg(b, 0.6, 0.8, [3.0, 4.0, 0.0])
    assert abs(x - 5.0) <= 1e-15 and abs(y) <= 1e-15


# ----------------------------------------------------------------------------------------
# eq. 23: consensus outer loop


def _consensus_case():
    pos = (1.5, -0.5, 0.25)
    ref = (1.0, 0.0, 0.5)
    ref_vel = (0.125, 0.25, -0.0625)
    npos = [(2.0, 1.0, -0.5), (0.5, 0.5, 0.0)]
    nref = [(1.75, 0.75, -0.25), (0.25, 0.0, 0.5)]
    weights = (1.0, 0.5)
    return pos, ref, ref_vel, npos, nref, weights


def _hand_consensus(k1, alpha, pos, ref, ref_vel, npos, nref, weights):
    # eq. 23 per axis a: v_d = ref_vel + k1 ( -alpha (p - r) - sum_j a_ij ((p - p_j) - (r - r_j)) )
    out = []
    for a in range(3):
        s = -alpha * (pos[a] - ref[a])
        for j, w in enumerate(weights):
            s -= w * ((pos[a] - npos[j][a]) - (ref[a] - nref[j][a]))
        out.append(ref_vel[a] + k1[a] * s)
    return out


def _ideal_links(b, n):
    """eq. 23's message arguments for ideal links: positions, 3 s age limit, no discount, every
    message received now."""
    return 0, b.const(3.0), b.const(0.0), [b.const(0.0)] * n, [1] * n


@pytest.mark.parametrize("name", BACKENDS)
def test_desired_velocity_over_fresh_messages_and_broadcast_errors(name):
    """A stale or missing message drops out; with MESSAGE_ERROR the message is e_j, so the term
    is (p - ref) - e_j; age_rate discounts a weight to a_ij / (1 + age_rate age)."""
    b = make_backend(name)
    c = b.const
    pos, ref, ref_vel, npos, nref, weights = _consensus_case()
    k1 = (2.0, 0.5, 4.0)
    vec = lambda xs: [c(x) for x in xs]  # noqa: E731
    args = (vec(k1), c(1.0), 2, vec(weights), vec(pos), vec(ref), vec(ref_vel), [vec(q) for q in npos],
            [vec(q) for q in nref])  # fmt: skip
    # slot 1 too old, slot 0 never received: only the leader term
    alone = consensus.desired_velocity(b, *args, 0, c(1.0), c(0.0), [c(0.0), c(1.5)], [0, 1])
    assert bits(b, alone) == exact(b, [ref_vel[a] - k1[a] * (pos[a] - ref[a]) for a in range(3)])
    assert consensus.fresh_count(b, c(1.0), 2, [c(0.0), c(1.5)], [0, 1]) == 0
    assert consensus.fresh_count(b, c(1.5), 2, [c(0.0), c(1.5)], [1, 1]) == 2
    # the error method: messages read as e_j = npos - nref give eq. 23's own terms
    errors = [[c(p - r) for p, r in zip(q, qr, strict=True)] for q, qr in zip(npos, nref, strict=True)]
    err_args = (*args[:7], errors, args[8])
    got = consensus.desired_velocity(b, *err_args, 1, c(3.0), c(0.0), [c(0.5)] * 2, [1, 1])
    assert bits(b, got) == exact(b, _hand_consensus(k1, 1.0, pos, ref, ref_vel, npos, nref, weights))
    # age 1 s with age_rate 1: half the weights
    half = consensus.desired_velocity(b, *args, 0, c(3.0), c(1.0), [c(1.0)] * 2, [1, 1])
    halved = [w / 2 for w in weights]
    assert bits(b, half) == exact(b, _hand_consensus(k1, 1.0, pos, ref, ref_vel, npos, nref, halved))


@pytest.mark.parametrize("name", BACKENDS)
def test_desired_velocity_with_two_neighbours_dyadic_exact(name):
    b = make_backend(name)
    c = b.const
    pos, ref, ref_vel, npos, nref, weights = _consensus_case()
    k1 = (2.0, 0.5, 4.0)
    # axis x by hand: -1 (1.5 - 1) - 1 ((1.5 - 2) - (1 - 1.75)) - 0.5 ((1.5 - 0.5) - (1 - 0.25))
    #               = -0.5 - 0.25 - 0.125 = -0.875;  v_d = 0.125 + 2 (-0.875) = -1.625
    hand = _hand_consensus(k1, 1.0, pos, ref, ref_vel, npos, nref, weights)
    assert hand[0] == -1.625
    got = consensus.desired_velocity(
        b,
        [c(k) for k in k1],
        c(1.0),
        len(weights),
        [c(w) for w in weights],
        [c(x) for x in pos],
        [c(x) for x in ref],
        [c(x) for x in ref_vel],
        [[c(x) for x in q] for q in npos],
        [[c(x) for x in q] for q in nref],
        *_ideal_links(b, len(weights)),
    )
    assert bits(b, got) == exact(b, hand)


@pytest.mark.parametrize("name", BACKENDS)
def test_desired_velocity_no_neighbours_and_no_leader(name):
    b = make_backend(name)
    c = b.const
    pos, ref, ref_vel, npos, nref, weights = _consensus_case()
    k1 = (2.0, 2.0, 2.0)
    # only the leader term: v_d = ref_vel - k1 alpha (p - r)
    got = consensus.desired_velocity(
        b,
        [c(k) for k in k1],
        c(1.0),
        0,
        [],
        [c(x) for x in pos],
        [c(x) for x in ref],
        [c(x) for x in ref_vel],
        [],
        [],
        *_ideal_links(b, 0),
    )
    assert bits(b, got) == exact(b, [ref_vel[a] - 2.0 * (pos[a] - ref[a]) for a in range(3)])
    # alpha = 0: only the neighbours
    got = consensus.desired_velocity(
        b,
        [c(k) for k in k1],
        c(0.0),
        len(weights),
        [c(w) for w in weights],
        [c(x) for x in pos],
        [c(x) for x in ref],
        [c(x) for x in ref_vel],
        [[c(x) for x in q] for q in npos],
        [[c(x) for x in q] for q in nref],
        *_ideal_links(b, len(weights)),
    )
    assert bits(b, got) == exact(b, _hand_consensus(k1, 0.0, pos, ref, ref_vel, npos, nref, weights))


def test_desired_velocity_at_formation_is_reference_velocity():
    # every robot on its reference (and neighbours on theirs): v_d = ref_vel exactly
    b = make_backend("f64")
    ref = [0.3, -1.7, 2.2]
    nref = [[-1.1, 0.4, 2.2]]
    ideal = _ideal_links(b, 1)
    vel = [0.1, 0.1, -0.05]
    got = consensus.desired_velocity(b, [2.0] * 3, 1.0, 1, [1.0], ref, ref, vel, nref, nref, *ideal)
    assert got == [0.1, 0.1, -0.05]


def test_desired_velocity_realistic_f64():
    b = make_backend("f64")
    r3 = math.sqrt(3.0)
    # section 4.2 at t = 0, robot 1 (hears robot 3), RG = inertial (yaw 0): worked by hand
    pos, ref, ref_vel = [1.0, 0.0, 1.0], [2.0, 0.0, 0.0], [0.1, 0.1, -0.05]
    npos, nref = [[3.5, -3.5, -1.0]], [[-1.0, -r3, 0.0]]
    ideal = _ideal_links(b, 1)
    got = consensus.desired_velocity(b, [2.0] * 3, 1.0, 1, [1.0], pos, ref, ref_vel, npos, nref, *ideal)
    # x: 0.1 + 2 (-(1 - 2) - ((1 - 3.5) - (2 + 1)))            = 13.1
    # y: 0.1 + 2 (-(0 - 0) - ((0 + 3.5) - (0 + sqrt 3)))         = -6.9 + 2 sqrt 3
    # z: -0.05 + 2 (-(1 - 0) - ((1 + 1) - (0 - 0)))             = -6.05
    expected = [13.1, -6.9 + 2 * r3, -6.05]
    for g, e in zip(got, expected, strict=True):
        assert abs(g - e) <= 1e-14


# ----------------------------------------------------------------------------------------
# eq. 25: tracking differentiator


@pytest.mark.parametrize("name", BACKENDS)
def test_td_dyadic_exact(name):
    b = make_backend(name)
    c = b.const
    # f = -(x1 - target) speed = -(0.25 - 0.75) 8 = 4;  x1 = 0.25 + h f = 0.25 + 4/64
    x1, f = adrc.tracking_differentiator(b, c(2.0**-6), c(8.0), c(0.25), c(0.75))
    assert b.bits(f) == b.bits(c(-(0.25 - 0.75) * 8.0))
    assert b.bits(x1) == b.bits(c(0.25 + 2.0**-6 * 4.0))


@pytest.mark.parametrize("name", BACKENDS)
def test_td_paper_gains(name):
    b = make_backend(name)
    h, speed, x1, target = 0.02, 10.0, 0.3, 0.5
    hr, sr, xr, tr = (rounded(b, v) for v in (h, speed, x1, target))
    f_hand = -(xr - tr) * sr  # eq. 25: 2.0 for the exact inputs
    x1_hand = xr + hr * f_hand  # 0.34
    x1_new, f = adrc.tracking_differentiator(b, b.const(h), b.const(speed), b.const(x1), b.const(target))
    assert abs(b.to_float(f) - f_hand) <= resolution(name, 2.0, 2)
    assert abs(b.to_float(x1_new) - x1_hand) <= resolution(name, 1.0, 3)
    if name == "f64":
        assert abs(f - 2.0) <= 1e-15 and abs(x1_new - 0.34) <= 1e-15


def test_td_converges_geometrically():
    # eq. 25 is x1 <- x1 + h speed (target - x1): the error shrinks by (1 - h speed) = 0.8 per step
    b = make_backend("f64")
    x1 = 0.0
    for _ in range(10):
        x1, _f = adrc.tracking_differentiator(b, 0.02, 10.0, x1, 1.0)
    assert abs((1.0 - x1) - 0.8**10) <= 1e-14


# ----------------------------------------------------------------------------------------
# eq. 26: LESO, lambda1 = 2 omega, lambda2 = omega^2


@pytest.mark.parametrize("name", BACKENDS)
def test_leso_dyadic_exact(name):
    b = make_backend(name)
    c = b.const
    omega = 16.0
    h, b0, z1, z2, y, tau = 2.0**-6, 2.5, 0.5, -0.25, 0.625, 1.5
    # eq. 26: e = y - z1;  z1 += h (z2 + 2 omega e + b0 tau);  z2 += h omega^2 e
    e = y - z1
    z1_hand = z1 + h * (z2 + 2 * omega * e + b0 * tau)  # 0.5 + 7.5/64
    z2_hand = z2 + h * omega**2 * e  # -0.25 + 0.5
    got = adrc.leso(b, c(h), c(2 * omega), c(omega**2), c(b0), c(z1), c(z2), c(y), c(tau))
    assert bits(b, got) == exact(b, [z1_hand, z2_hand])
    assert (z1_hand, z2_hand) == (0.6171875, 0.25)


@pytest.mark.parametrize("name", BACKENDS)
def test_leso_paper_gains(name):
    b = make_backend(name)
    omega = 30.0
    h, l1, l2, b0, z1, z2, y, tau = 0.02, 2 * omega, omega**2, 2.37, 0.1, -0.3, 0.15, 1.2
    hr, l1r, l2r, b0r, z1r, z2r, yr, taur = (rounded(b, v) for v in (h, l1, l2, b0, z1, z2, y, tau))
    e = yr - z1r
    z1_hand = z1r + hr * (z2r + l1r * e + b0r * taur)  # eq. 26: 0.1 + 0.02 (-0.3 + 3 + 2.844) = 0.21088
    z2_hand = z2r + hr * l2r * e  # eq. 26: -0.3 + 0.02 * 900 * 0.05 = 0.6
    got = adrc.leso(b, *(b.const(v) for v in (h, l1, l2, b0, z1, z2, y, tau)))
    # intermediates reach 5.5 (the bracket of z1) and 45 (l2 e); both are multiplied by h = 0.02
    # before they reach the result, so their rounding shrinks with them: results-scale bounds
    assert abs(b.to_float(got[0]) - z1_hand) <= resolution(name, 1.0, 6)
    assert abs(b.to_float(got[1]) - z2_hand) <= resolution(name, 1.0, 4)
    if name == "f64":
        assert abs(got[0] - 0.21088) <= 1e-15 and abs(got[1] - 0.6) <= 1e-14


def test_leso_estimates_velocity_and_total_disturbance():
    # constant velocity y and input tau: the fixed point of eq. 26 is z1 = y, z2 = -b0 tau (the
    # "total disturbance" that balances b0 tau).  The error dynamics have the double pole
    # 1 - h omega = 0.4, so 200 steps converge far below 1e-12.
    b = make_backend("f64")
    omega, h, b0 = 30.0, 0.02, 2.37
    z1 = z2 = 0.0
    for _ in range(200):
        z1, z2 = adrc.leso(b, h, 2 * omega, omega**2, b0, z1, z2, 0.4, 1.5)
    assert abs(z1 - 0.4) <= 1e-12
    assert abs(z2 - (-b0 * 1.5)) <= 1e-10


def test_leso_error_has_double_pole_at_one_minus_h_omega():
    # error e_k = y - z1_k with z1_0 = z2_0 = 0, y = 1, tau = 0, b0 arbitrary: with the double pole
    # p = 1 - h omega the solution is e_k = (1 + c k) p^k; from e_0 = 1, e_1 = 1 - h l1 = 1 - 2 h omega:
    # c = (e_1 / p) - 1.  Check step 5 against that closed form.
    b = make_backend("f64")
    omega, h = 30.0, 0.02
    p = 1 - h * omega
    cst = (1 - 2 * h * omega) / p - 1
    z1 = z2 = 0.0
    for _ in range(5):
        z1, z2 = adrc.leso(b, h, 2 * omega, omega**2, 2.37, z1, z2, 1.0, 0.0)
    assert abs((1.0 - z1) - (1 + cst * 5) * p**5) <= 1e-12


def test_leso_gains_from_bandwidth():
    # eq. 26: lambda1 = 2 omega, lambda2 = omega^2, from the scenario's bandwidth (omega = 30)
    import tomllib

    data = tomllib.loads(scenario_path("straight").read_text())
    data["adrc"]["bandwidth"] = [30.0, 20.0, 12.5]
    cfg = parse_config(data)
    b = make_backend("f64")
    p = robot_params(cfg, b, 0, "adrc", "ideal")
    assert p.l1 == (60.0, 40.0, 25.0)
    assert p.l2 == (900.0, 400.0, 156.25)
    assert p.b0 == (2.37, 2.37, 2.37) and p.beta == (10.0,) * 3 and p.td_speed == (10.0,) * 3
    assert p.k1 == (2.0,) * 3 and p.h == 0.02


# ----------------------------------------------------------------------------------------
# eq. 27-28: LSEF


@pytest.mark.parametrize("name", BACKENDS)
def test_lsef_dyadic_exact(name):
    b = make_backend(name)
    c = b.const
    beta, b0, x1, f, z1, z2 = 8.0, 2.0, 0.75, 1.5, 0.5, -0.5
    tau0 = f + beta * (x1 - z1)  # eq. 27: 3.5
    tau = (tau0 - z2) / b0  # eq. 28: 2.0
    got = adrc.state_error_feedback(b, c(beta), c(b0), c(x1), c(f), c(z1), c(z2))
    assert b.bits(got) == b.bits(c(tau))


@pytest.mark.parametrize("name", BACKENDS)
def test_lsef_paper_gains(name):
    b = make_backend(name)
    beta, b0, x1, f, z1, z2 = 10.0, 2.37, 0.34, 2.0, 0.25, -1.5
    br, b0r, x1r, fr, z1r, z2r = (rounded(b, v) for v in (beta, b0, x1, f, z1, z2))
    tau_hand = (fr + br * (x1r - z1r) - z2r) / b0r  # eq. 27-28: (2 + 0.9 + 1.5) / 2.37
    got = adrc.state_error_feedback(b, *(b.const(v) for v in (beta, b0, x1, f, z1, z2)))
    assert abs(b.to_float(got) - tau_hand) <= resolution(name, 4.4, 5)
    if name == "f64":
        assert abs(got - 4.4 / 2.37) <= 1e-15


# ----------------------------------------------------------------------------------------
# VS-POP-PID baseline (section 4)


@pytest.mark.parametrize("name", BACKENDS)
def test_pid_dyadic_exact(name):
    b = make_backend(name)
    c = b.const
    h, kp, ki, kd, integral, e, rate = 2.0**-6, 8.0, 2.0, 0.5, 0.25, 0.5, -0.25
    i_new = integral + h * e  # I += h e
    tau, got_i = pid.pid_axis(b, c(h), c(kp), c(ki), c(kd), c(integral), c(e), c(rate), True)
    assert b.bits(got_i) == b.bits(c(i_new))
    assert b.bits(tau) == b.bits(c(kp * e + ki * i_new + kd * rate))  # 4 + 0.515625 - 0.125
    # integration frozen (the allocation saturated): I unchanged, tau uses the old I
    tau, got_i = pid.pid_axis(b, c(h), c(kp), c(ki), c(kd), c(integral), c(e), c(rate), False)
    assert b.bits(got_i) == b.bits(c(integral))
    assert b.bits(tau) == b.bits(c(kp * e + ki * integral + kd * rate))


@pytest.mark.parametrize("name", BACKENDS)
def test_pid_scenario_gains(name):
    b = make_backend(name)
    h, kp, ki, kd, integral, e, rate = 0.02, 10.0, 4.0, 1.0, 0.5, 0.2, -0.1
    hr, kpr, kir, kdr, ir, er, rr = (rounded(b, v) for v in (h, kp, ki, kd, integral, e, rate))
    i_hand = ir + hr * er  # 0.504
    tau_hand = kpr * er + kir * i_hand + kdr * rr  # 2 + 2.016 - 0.1 = 3.916
    tau, i_new = pid.pid_axis(b, *(b.const(v) for v in (h, kp, ki, kd, integral, e, rate)), True)
    assert abs(b.to_float(i_new) - i_hand) <= resolution(name, 1.0, 2)
    assert abs(b.to_float(tau) - tau_hand) <= resolution(name, 4.0, 6)
    if name == "f64":
        assert abs(tau - 3.916) <= 1e-15


# ----------------------------------------------------------------------------------------
# communication graph (section 3.3.1, eq. 33, eq. 38)

EQ38 = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # 1 hears 3, 2 hears 1, 3 hears 2


def test_laplacian_matches_eq_38():
    # eq. 38 without its leader column: the follower Laplacian l_ii = sum_j a_ij, l_ij = -a_ij
    expected = np.array([[1.0, 0.0, -1.0], [-1.0, 1.0, 0.0], [0.0, -1.0, 1.0]])
    assert np.array_equal(graph.laplacian(EQ38), expected)
    weighted = np.array([[0.0, 0.25], [0.25, 0.0]])
    assert np.array_equal(graph.laplacian(weighted), np.array([[0.25, -0.25], [-0.25, 0.25]]))
    assert np.array_equal(graph.laplacian(EQ38).sum(axis=1), np.zeros(3))


def test_eq38_graph_is_reachable_and_hurwitz():
    assert graph.unreachable_from_leader(EQ38, [1.0, 1.0, 1.0]) == []
    # L + Q = 2 I - P with P the cyclic permutation: eigenvalues 2 - (cube roots of unity),
    # i.e. 1 and 2.5 +- i sqrt(3)/2: the margin is 1
    assert abs(graph.hurwitz_margin(EQ38, [1.0, 1.0, 1.0]) - 1.0) <= 1e-12


def test_eq38_graph_pinned_at_one_robot():
    # only robot 1 hears the leader: 2 hears 1 and 3 hears 2, so everybody is reached
    assert graph.unreachable_from_leader(EQ38, [1.0, 0.0, 0.0]) == []
    # L + Q = [[2, 0, -1], [-1, 1, 0], [0, -1, 1]]: det(M - lambda I) = (2 - l)(1 - l)^2 - 1;
    # with mu = 1 - lambda: mu^3 + mu^2 - 1 = 0, real root mu = 0.75488 -> margin 1 - mu
    mu = max(r.real for r in np.roots([1.0, 1.0, 0.0, -1.0]) if abs(r.imag) < 1e-12)
    assert abs(graph.hurwitz_margin(EQ38, [1.0, 0.0, 0.0]) - (1.0 - mu)) <= 1e-12
    assert abs(1.0 - mu - 0.2451223) <= 1e-6


def test_graph_with_an_unreachable_robot():
    # robots 1 and 2 hear each other, robot 1 hears the leader; robot 3 hears nobody
    adj = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    assert graph.unreachable_from_leader(adj, [1.0, 0.0, 0.0]) == [2]
    # robot 3's row of L + Q is zero: eigenvalue 0, not Hurwitz
    assert graph.hurwitz_margin(adj, [1.0, 0.0, 0.0]) <= 1e-12
    # a closed pair (2 <-> 3) that nobody pinned
    adj = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    assert graph.unreachable_from_leader(adj, [1.0, 0.0, 0.0]) == [1, 2]
    assert graph.hurwitz_margin(adj, [1.0, 0.0, 0.0]) <= 1e-12
    assert graph.unreachable_from_leader(adj, [0.0, 0.0, 0.0]) == [0, 1, 2]


def test_graph_edge_direction():
    # a_ij > 0 means robot i hears robot j.  3 hears 1 (pinned): reached.
    hears_1 = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    assert graph.unreachable_from_leader(hears_1, [1.0, 1.0, 0.0]) == []
    assert graph.hurwitz_margin(hears_1, [1.0, 1.0, 0.0]) > 0.5
    # 1 hears 3, but nobody passes the leader on to 3
    heard_by_1 = hears_1.T
    assert graph.unreachable_from_leader(heard_by_1, [1.0, 1.0, 0.0]) == [2]
    assert graph.hurwitz_margin(heard_by_1, [1.0, 1.0, 0.0]) <= 1e-12


def test_section5_pair_margin():
    # a12 = a21 = 0.25, alpha = 1: L + Q = [[1.25, -0.25], [-0.25, 1.25]], eigenvalues 1 and 1.5
    adj = np.array([[0.0, 0.25], [0.25, 0.0]])
    assert abs(graph.hurwitz_margin(adj, [1.0, 1.0]) - 1.0) <= 1e-12
