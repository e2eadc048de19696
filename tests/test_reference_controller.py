"""One robot's control step (busr.control.controller.step): a first step worked by hand, and the safety
contract (faults give zero thrust and neutral servos, leave the state alone, never NaN out)."""

from __future__ import annotations

import copy
import dataclasses
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from busr.control.controller import (
    FAULT_INPUT,
    FAULT_NUMERIC,
    RobotInputs,
    initial_state,
    output_values,
    state_values,
    step,
)
from busr.numeric.backends import make_backend
from busr.scenario.files import load_scenario
from busr.scenario.robot_params import robot_params
from busr.sim.sensors import make_inputs

BACKENDS = ("f64", "f32", "fixed")
CFG = load_scenario("straight")
R3 = math.sqrt(3.0)

# straight, robot 1 at t = 0 (section 4.2): it hears robot 3 (eq. 38)
POS = [1.0, 0.0, 1.0]
VEL = [0.0, 0.0, 0.0]
LEADER = [0.0, 0.0, 0.0]
LEADER_VEL = [0.1, 0.1, -0.05]
NEIGHBOUR = [3.5, -3.5, -1.0]


def params(b, controller="adrc", actuators="ideal"):
    return robot_params(CFG, b, 0, controller, actuators)


def typed_inputs(b, pos=POS, yaw=0.0, vel=VEL, leader=LEADER, leader_vel=LEADER_VEL, neighbour=NEIGHBOUR):
    """RobotInputs straight from float64 values (no yaw wrapping: the controller must check)."""
    f = b.from_input
    return RobotInputs(
        pos=[f(x) for x in pos],
        yaw=f(yaw),
        vel=[f(x) for x in vel],
        leader_pos=[f(x) for x in leader],
        leader_vel=[f(x) for x in leader_vel],
        neighbour_pos=[[f(x) for x in neighbour]],
        neighbour_age=[f(0.0)],
        neighbour_valid=[1],
    )


def state_bits(b, s):
    return [b.bits(v) for v in state_values(s)] + [s.saturated]


def rot(theta, v):
    """eq. 17 by hand."""
    c, s = math.cos(theta), math.sin(theta)
    return [c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2]]


# ----------------------------------------------------------------------------------------
# the first step, by hand


@pytest.mark.parametrize("yaw", [0.0, 0.3, -2.0])
def test_first_adrc_step_by_hand(yaw):
    b = make_backend("f64")
    out, nxt = step(b, params(b), initial_state(b), typed_inputs(b, yaw=yaw))
    assert out.fault == 0
    # eq. 21-23 in inertial axes (worked in test_reference_blocks): (13.1, -6.9 + 2 sqrt 3, -6.05);
    # every term of eq. 23 rotates with eq. 17, so the RG result is that vector rotated
    vd = rot(yaw, [13.1, -6.9 + 2 * R3, -6.05])
    for a in range(3):
        assert abs(out.vel_desired[a] - vd[a]) <= 1e-13
        # eq. 25 from x1 = 0: f = 10 vd, x1 = 0.02 f = 0.2 vd
        assert abs(nxt.td_x1[a] - 0.2 * vd[a]) <= 1e-13
        # eq. 27-28 with z1 = z2 = 0: tau = (f + beta x1) / b0 = (10 + 10 * 0.2) vd / 2.37
        tau = 12.0 * vd[a] / 2.37
        assert abs(out.tau[a] - tau) <= 1e-12
        # ideal actuators: the achieved force is the demand
        assert out.achieved[a] == out.tau[a]
        # eq. 26 after the allocation, y = 0: z1 = h b0 tau = 0.02 * 2.37 * tau, z2 = h omega^2 * 0
        assert abs(nxt.leso_z1[a] - 0.02 * 2.37 * tau) <= 1e-13
        assert nxt.leso_z2[a] == 0.0
    assert nxt.pid_integral == [0.0, 0.0, 0.0]


def test_first_adrc_step_limited_clamps_desired_velocity():
    b = make_backend("f64")
    out, _ = step(b, params(b, actuators="limited"), initial_state(b), typed_inputs(b))
    assert out.fault == 0
    # limits.v_max = 0.5 m/s (Table 1): (13.1, -3.44, -6.05) clamps to (0.5, -0.5, -0.5)
    assert out.vel_desired == [0.5, -0.5, -0.5]
    assert all(0.0 <= f <= 3.8 for f in out.thrust)
    assert all(abs(c) <= math.pi / 6 for c in out.servo)


def test_limited_leso_is_fed_the_achieved_force():
    # first limited step: v_d = (0.5, -0.5, -0.5), tau = 12 v_d / 2.37 = (2.53, -2.53, -2.53) N.
    # Allocation by hand: d = (0, 1.79, 0, -1.79), f_z = -0.63, base = 0.63 cot 30 + 1.79 = 2.89,
    # so F_2 = hypot(4.68, 0.63) = 4.72 N > 3.8 N: the demand is scaled down.  eq. 26 must integrate
    # the force the thrusters produce (docs/equations.md): z1 = h b0 achieved, not h b0 tau.
    b = make_backend("f64")
    out, nxt = step(b, params(b, actuators="limited"), initial_state(b), typed_inputs(b))
    tau = [12.0 * v / 2.37 for v in (0.5, -0.5, -0.5)]
    assert all(abs(x - y) <= 1e-13 for x, y in zip(out.tau, tau, strict=True))
    assert out.saturation & 0b0010  # thruster 2 clipped
    s = 3.8 / math.hypot(2.89 + 1.79, 0.63)  # the scale, to the 2 decimals used above
    for a in range(3):
        assert abs(out.achieved[a] - s * tau[a]) <= 0.01 * abs(tau[a])
        assert abs(nxt.leso_z1[a] - 0.02 * 2.37 * out.achieved[a]) <= 1e-15
        assert abs(nxt.leso_z1[a] - 0.02 * 2.37 * tau[a]) >= 0.01


@pytest.mark.parametrize("yaw", [0.0, 0.7])
def test_first_pid_step_by_hand(yaw):
    b = make_backend("f64")
    out, nxt = step(b, params(b, controller="pid"), initial_state(b), typed_inputs(b, yaw=yaw))
    assert out.fault == 0
    err = rot(yaw, [2.0 - 1.0, 0.0 - 0.0, 0.0 - 1.0])  # vertex (2, 0, 0) of eq. 21-22 minus position
    rate = rot(yaw, LEADER_VEL)  # reference velocity minus the measured (zero) velocity
    for a in range(3):
        integral = 0.02 * err[a]  # I = 0 + h e (not saturated)
        assert abs(nxt.pid_integral[a] - integral) <= 1e-15
        assert abs(out.tau[a] - (10.0 * err[a] + 4.0 * integral + 1.0 * rate[a])) <= 1e-13
        assert abs(out.vel_desired[a] - rate[a]) <= 1e-15
    assert nxt.leso_z1 == [0.0] * 3 and nxt.td_x1 == [0.0] * 3


@pytest.mark.parametrize("name", BACKENDS)
def test_step_does_not_modify_the_state_it_is_given(name):
    b = make_backend(name)
    p = params(b)
    s = initial_state(b)
    for _ in range(3):
        _, s = step(b, p, s, typed_inputs(b))
    before = copy.deepcopy(state_bits(b, s))
    out, nxt = step(b, p, s, typed_inputs(b, yaw=0.2))
    assert out.fault == 0
    assert state_bits(b, s) == before
    assert state_bits(b, nxt) != before


# ----------------------------------------------------------------------------------------
# safety: faults


BAD_INPUTS = [
    ("pos", 0, math.nan),
    ("pos", 1, math.inf),
    ("pos", 2, -math.inf),
    ("pos", 0, 1e4),  # limits.position = 1000 m
    ("vel", 1, math.nan),
    ("vel", 0, 60.0),  # limits.velocity = 50 m/s
    ("vel", 2, -math.inf),
    ("yaw", None, math.nan),
    ("yaw", None, 4.5),  # limits.yaw = 4 rad
    ("yaw", None, -math.inf),
    ("leader", 2, math.nan),
    ("leader", 0, -2000.0),
    ("leader_vel", 0, math.inf),
    ("leader_vel", 2, -51.0),
    ("neighbour", 1, math.nan),
    ("neighbour", 0, 1500.0),
]


def _bad(field, index, value):
    kw = {"pos": list(POS), "vel": list(VEL), "leader": list(LEADER), "leader_vel": list(LEADER_VEL)}
    kw["neighbour"] = list(NEIGHBOUR)
    if field == "yaw":
        kw["yaw"] = value
    else:
        kw[field][index] = value
    return kw


def _assert_safe(b, out, fault):
    zero = b.bits(b.const(0.0))
    assert out.fault & fault
    assert [b.bits(v) for v in out.thrust] == [zero] * 4  # zero thrust
    assert [b.bits(v) for v in out.servo] == [zero] * 4  # neutral servos
    assert [b.bits(v) for v in out.tau + out.achieved + out.vel_desired] == [zero] * 9
    assert out.saturation == 0
    assert all(math.isfinite(b.to_float(v)) for v in output_values(out))


@pytest.mark.parametrize("actuators", ["ideal", "limited"])
@pytest.mark.parametrize("name", BACKENDS)
@pytest.mark.parametrize(("field", "index", "value"), BAD_INPUTS)
def test_bad_input_gives_safe_output_and_keeps_state(name, actuators, field, index, value):
    b = make_backend(name)
    p = params(b, actuators=actuators)
    s = initial_state(b)
    for _ in range(5):  # a state that is not all zeros
        _, s = step(b, p, s, typed_inputs(b, yaw=0.4))
    before = state_bits(b, s)
    with b.quiet():
        inp = typed_inputs(b, **_bad(field, index, value))
    out, nxt = step(b, p, s, inp)
    _assert_safe(b, out, FAULT_INPUT)
    assert state_bits(b, nxt) == before
    assert state_bits(b, s) == before


@pytest.mark.parametrize("name", BACKENDS)
@pytest.mark.parametrize("value", [1e303])
def test_huge_plant_value_through_sensors_gives_fault(name, value):
    """The shared conversion (sensors.make_inputs) of a diverged plant value must end in a fault,
    never an exception: the controller has to keep running and stop the thrusters."""
    b = make_backend(name)
    p = params(b)
    s = initial_state(b)
    with b.quiet():
        inp = make_inputs(b, [value, 0.0, 0.0], 0.0, VEL, LEADER, LEADER_VEL, [NEIGHBOUR])
    out, nxt = step(b, p, s, inp)
    _assert_safe(b, out, FAULT_INPUT)
    assert nxt is s


@pytest.mark.parametrize("name", ["f64", "f32"])
def test_non_finite_result_gives_numeric_fault(name):
    # b_u = 0 makes eq. 28 divide by zero: an inf/NaN force must not reach the thrusters
    b = make_backend(name)
    zero = b.const(0.0)
    p = dataclasses.replace(params(b), b0=(zero, zero, zero))
    s = initial_state(b)
    before = state_bits(b, s)
    out, nxt = step(b, p, s, typed_inputs(b))
    _assert_safe(b, out, FAULT_NUMERIC)
    assert out.fault == FAULT_NUMERIC
    assert state_bits(b, nxt) == before


def test_inputs_exactly_at_the_limits_are_valid():
    b = make_backend("f64")
    out, _ = step(b, params(b), initial_state(b), typed_inputs(b, pos=[1000.0, -1000.0, 0.0], yaw=-4.0))
    assert out.fault == 0
    out, _ = step(b, params(b), initial_state(b), typed_inputs(b, vel=[50.0, -50.0, 0.0]))
    assert out.fault == 0


SPECIAL = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, 1e30, -1e30]),
    st.floats(min_value=-3000.0, max_value=3000.0),
)
FIELDS = [("pos", i) for i in range(3)] + [("vel", i) for i in range(3)] + [("yaw", None)]
FIELDS += [("leader", i) for i in range(3)] + [("leader_vel", i) for i in range(3)]
FIELDS += [("neighbour", i) for i in range(3)]


def _vec(limit):
    return st.lists(st.floats(min_value=-limit, max_value=limit), min_size=3, max_size=3)


@pytest.mark.parametrize("name", BACKENDS)
@settings(deadline=None, max_examples=150)
@given(
    pos=_vec(1000.0),
    yaw=st.floats(min_value=-4.0, max_value=4.0),
    vel=_vec(50.0),
    leader=_vec(1000.0),
    leader_vel=_vec(50.0),
    neighbour=_vec(1000.0),
    corrupt=st.lists(st.tuples(st.sampled_from(FIELDS), SPECIAL), max_size=3),
    actuators=st.sampled_from(["ideal", "limited"]),
    controller=st.sampled_from(["adrc", "pid"]),
)
def test_never_nan_and_fault_iff_input_invalid(
    name, pos, yaw, vel, leader, leader_vel, neighbour, corrupt, actuators, controller
):
    """Random (mostly valid) inputs with up to three fields replaced by NaN, inf or any number:
    outputs and next state are always finite, and the fault is raised exactly when an input,
    as the backend holds it, is non-finite or beyond its limit."""
    b = make_backend(name)
    p = params(b, controller, actuators)
    s = initial_state(b)
    _, s = step(b, p, s, typed_inputs(b, yaw=0.1))
    before = state_bits(b, s)
    kw = {"pos": pos, "vel": vel, "leader": leader, "leader_vel": leader_vel, "neighbour": neighbour}
    kw["yaw"] = yaw
    for (field, index), value in corrupt:
        if field == "yaw":
            kw["yaw"] = value
        else:
            kw[field] = list(kw[field])
            kw[field][index] = value
    with b.quiet():
        inp = typed_inputs(b, **kw)
    out, nxt = step(b, p, s, inp)
    assert all(math.isfinite(b.to_float(v)) for v in output_values(out) + state_values(nxt))

    def ok(v, limit):  # as the backend holds the value: finite and within the limit
        x = b.to_float(v)
        return math.isfinite(x) and abs(x) <= limit

    valid = ok(inp.yaw, 4.0)
    valid &= all(ok(v, 1000.0) for v in inp.pos + inp.leader_pos + inp.neighbour_pos[0])
    valid &= all(ok(v, 50.0) for v in inp.vel + inp.leader_vel)
    if valid:
        assert out.fault == 0
    else:
        _assert_safe(b, out, FAULT_INPUT)
        assert state_bits(b, nxt) == before
