"""One robot's whole control step: typed inputs + state -> outputs + next state.

Block order: virtual structure, RG rotation, consensus (or PID), TD + LSEF of the three
ADRCs, allocation, then the LESO update with the force the thrusters will produce.  The
dataclasses below are the struct model of the C interface (``busr.numeric.structs``); SIL compares
every field as raw bits.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from busr.control import adrc, consensus, frames, pid
from busr.control.allocation import Allocation, AllocationParams, allocate
from busr.control.consensus import MESSAGE_ERROR, MESSAGE_POSITION, MESSAGES  # noqa: F401
from busr.control.trig import sincos
from busr.numeric.backends import Backend, Value
from busr.numeric.constants import constants
from busr.numeric.record import block
from busr.numeric.structs import INT, MAXN, REAL, CConstant, cfield, cstruct, describe

ADRC = CConstant(0, "BUSR_CONTROLLER_ADRC", "VS-C-POV-ADRC")
PID = CConstant(1, "BUSR_CONTROLLER_PID", "VS-POP-PID baseline")
CONTROLLERS = {"adrc": ADRC, "pid": PID}

FAULT_INPUT = CConstant(1, "BUSR_FAULT_INPUT", "an input is NaN, infinite or outside its limit")
FAULT_NUMERIC = CConstant(2, "BUSR_FAULT_NUMERIC", "an output or state value came out non-finite")
C_CONSTANTS = (ADRC, PID, MESSAGE_POSITION, MESSAGE_ERROR, FAULT_INPUT, FAULT_NUMERIC)
"""Integer constants the C names (``#define`` in busr_types.h)."""


@cstruct("busr_params", "Typed parameters of one robot (constants of its firmware build).")
@dataclass(frozen=True)
class RobotParams:
    """Typed parameters of one robot (constants of its firmware build)."""

    controller: int = cfield(INT, (), "BUSR_CONTROLLER_ADRC or BUSR_CONTROLLER_PID")
    h: Value = cfield(REAL, (), "control step (s)")
    vertex: tuple[Value, Value] = cfield(REAL, (2,), "eq. 21, own vertex in the VS frame")
    cos_g0: Value = cfield(REAL, (), "eq. 22, cos of the VS yaw gamma0")
    sin_g0: Value = cfield(REAL, (), "eq. 22, sin of the VS yaw gamma0")
    alpha: Value = cfield(REAL, (), "leader pinning weight alpha_i")
    n_neighbours: int = cfield(INT, (), "neighbours heard (<= BUSR_MAX_NEIGHBOURS)")
    neighbour_weight: tuple[Value, ...] = cfield(REAL, (MAXN,), "a_ij of each neighbour heard")
    neighbour_vertex: tuple[tuple[Value, Value], ...] = cfield(REAL, (MAXN, 2), "their vertices (eq. 21)")
    message: int = cfield(INT, (), "BUSR_MESSAGE_POSITION or BUSR_MESSAGE_ERROR: what neighbours broadcast")
    max_age: Value = cfield(REAL, (), "a message older than this (s) drops out of eq. 23")
    age_rate: Value = cfield(REAL, (), "eq. 23 weight a_ij / (1 + age_rate age), 1/s (0: no discount)")
    k1: tuple[Value, Value, Value] = cfield(REAL, (3,), "eq. 23 outer-loop gains (surge, sway, heave)")
    td_speed: tuple[Value, Value, Value] = cfield(REAL, (3,), "eq. 25 speed factor")
    l1: tuple[Value, Value, Value] = cfield(REAL, (3,), "eq. 26, 2 omega")
    l2: tuple[Value, Value, Value] = cfield(REAL, (3,), "eq. 26, omega^2")
    b0: tuple[Value, Value, Value] = cfield(REAL, (3,), "eq. 26/28 input gain estimate b_u")
    beta: tuple[Value, Value, Value] = cfield(REAL, (3,), "eq. 27 LSEF gain")
    kp: tuple[Value, Value, Value] = cfield(REAL, (3,), "PID baseline gains")
    ki: tuple[Value, Value, Value] = cfield(REAL, (3,), "")
    kd: tuple[Value, Value, Value] = cfield(REAL, (3,), "")
    v_max: Value = cfield(REAL, (), "limited mode: |desired velocity| per axis")
    pos_limit: Value = cfield(REAL, (), "input validity limits")
    vel_limit: Value = cfield(REAL, (), "")
    yaw_limit: Value = cfield(REAL, (), "")
    alloc: AllocationParams = cfield(AllocationParams, (), "")

    @property
    def limited(self) -> bool:
        return self.alloc.limited


@cstruct("busr_state", "Controller memory carried from step to step.")
@dataclass
class RobotState:
    """Controller memory carried from step to step."""

    td_x1: list[Value] = cfield(REAL, (3,), "eq. 25 tracked desired velocity, per axis")
    leso_z1: list[Value] = cfield(REAL, (3,), "eq. 26 velocity estimate, predicted for the next step")
    leso_z2: list[Value] = cfield(
        REAL, (3,), "eq. 26 total-disturbance estimate, predicted for the next step"
    )
    pid_integral: list[Value] = cfield(REAL, (3,), "PID baseline integrators")
    servo: list[Value] = cfield(REAL, (4,), "chi_1..chi_4 commanded last step (servo rate limit)")
    saturated: int = cfield(INT, (), "the last allocation saturated (freezes the PID integrators)")


@cstruct("busr_inputs", "One step's measurements and messages, already in the backend type.")
@dataclass
class RobotInputs:
    """One step's measurements and messages, already in the backend type."""

    pos: list[Value] = cfield(REAL, (3,), "own inertial position x, y, z (m)")
    yaw: Value = cfield(REAL, (), "own yaw theta (rad), in [-pi, pi]")
    vel: list[Value] = cfield(REAL, (3,), "own body (= RG) velocity u, v, w (m/s)")
    leader_pos: list[Value] = cfield(REAL, (3,), "virtual leader position at t_k (inertial)")
    leader_vel: list[Value] = cfield(REAL, (3,), "and velocity")
    neighbour_pos: list[list[Value]] = cfield(
        REAL, (MAXN, 3), "last message received, inertial: position, or error (BUSR_MESSAGE_ERROR)"
    )
    neighbour_age: list[Value] = cfield(REAL, (MAXN,), "its age: now minus its send time stamp (s), >= 0")
    neighbour_valid: list[int] = cfield(INT, (MAXN,), "1: a message was received, 0: none yet")


@cstruct("busr_outputs", "Everything one step produces.")
@dataclass
class RobotOutputs:
    vel_desired: list[Value] = cfield(REAL, (3,), "eq. 23 (RG frame)")
    tau: list[Value] = cfield(REAL, (3,), "eq. 28 force demand (RG frame)")
    thrust: list[Value] = cfield(REAL, (4,), "F_1..F_4 (N)")
    servo: list[Value] = cfield(REAL, (4,), "chi_1..chi_4 (rad)")
    achieved: list[Value] = cfield(REAL, (3,), "B_X F (what the LESO is fed in limited mode)")
    error: list[Value] = cfield(
        REAL, (3,), "own position minus own VS reference, inertial (the BUSR_MESSAGE_ERROR broadcast)"
    )
    saturation: int = cfield(INT, (), "allocation flags (bit i thrust i, bit 4+i servo i)")
    neighbours_used: int = cfield(INT, (), "neighbours whose message was fresh enough for eq. 23")
    fault: int = cfield(INT, (), "BUSR_FAULT_* flags; nonzero means the safe output was given")


STRUCTS = (AllocationParams, Allocation, RobotParams, RobotState, RobotInputs, RobotOutputs)
"""Every struct of the controller's C interface, in declaration order."""


@block
def initial_state(b: Backend) -> RobotState:
    """The state before the first step: every field zero."""
    z = constants(b).zero
    return RobotState([z] * 3, [z] * 3, [z] * 3, [z] * 3, [z] * 4, 0)


@block
def inputs_valid(b: Backend, p: RobotParams, inp: RobotInputs) -> bool:
    """Every input finite and within its limit (all are checked)."""
    ok = b.is_finite_within(inp.yaw, p.yaw_limit)
    for v in (*inp.pos, *inp.leader_pos):
        ok = b.land(ok, b.is_finite_within(v, p.pos_limit))

    c = constants(b)

    def neighbour_ok(j: int, ok: bool) -> bool:
        for v in inp.neighbour_pos[j]:
            ok = b.land(ok, b.is_finite_within(v, p.pos_limit))
        age, valid = inp.neighbour_age[j], inp.neighbour_valid[j]
        ok = b.land(ok, b.land(b.ge(age, c.zero), _all_finite(b, [age])))
        return b.land(ok, b.lor(b.ieq(valid, 0), b.ieq(valid, 1)))

    ok = b.fori(p.n_neighbours, neighbour_ok, ok)
    for v in (*inp.vel, *inp.leader_vel):
        ok = b.land(ok, b.is_finite_within(v, p.vel_limit))
    return ok


def _fields_once(*objs: RobotOutputs | RobotState) -> list[Value]:
    """The real-valued fields of ``objs`` in struct order, a field holding the very list an
    earlier one holds (the state's servo angles are the outputs') taken once, so the finiteness
    check reads each value once.  By field, not by value: the same in every backend and the C."""
    seen: list[list[Value]] = []
    out: list[Value] = []
    for obj in objs:
        for f in (f for f in describe(type(obj)).fields if f.ctype == REAL):
            field = getattr(obj, f.name)
            if not f.dims:
                out.append(field)
            elif not any(field is other for other in seen):
                seen.append(field)
                out.extend(field)
    return out


def _all_finite(b: Backend, values: list[Value]) -> bool:
    """Every value finite, branch-free in two ops per value: x - x is 0 for every finite x and
    NaN for an infinity or a NaN, so the sum of the differences is 0 exactly when all are finite
    (the check's terms cannot overflow).  In fixed point every int32 is a number: the check is
    true by construction, so the fixed-point C has none."""
    if b.kind == "fixed":
        return True
    zero_if_finite = b.sub(values[0], values[0])
    for v in values[1:]:
        zero_if_finite = b.add(zero_if_finite, b.sub(v, v))
    return b.eq(zero_if_finite, constants(b).zero)


@block
def safe_outputs(b: Backend, fault: int) -> RobotOutputs:
    """Zero thrust, neutral servos."""
    z = constants(b).zero
    return RobotOutputs([z] * 3, [z] * 3, [z] * 4, [z] * 4, [z] * 3, [z] * 3, 0, 0, fault)


@block(writes={"s": 1})
def step(b: Backend, p: RobotParams, s: RobotState, inp: RobotInputs) -> tuple[RobotOutputs, RobotState]:
    """One control step of one robot: outputs and the next state; on a fault the safe output
    and the state unchanged.

    Block order: virtual structure, RG rotation, consensus (or PID), TD + LSEF of the three
    ADRCs, allocation, then the LESO update with the force the thrusters will produce."""
    with b.quiet():
        return b.cond(
            inputs_valid(b, p, inp),
            lambda: _checked_step(b, p, s, inp),
            lambda: (safe_outputs(b, FAULT_INPUT), s),
        )


def _checked_step(
    b: Backend, p: RobotParams, s: RobotState, inp: RobotInputs
) -> tuple[RobotOutputs, RobotState]:
    n = p.n_neighbours
    # 1. virtual structure (eq. 22), own and neighbours' references, inertial
    ref = frames.vs_reference(b, p.cos_g0, p.sin_g0, p.vertex, inp.leader_pos)
    nref = b.map_slots(
        n, lambda j: frames.vs_reference(b, p.cos_g0, p.sin_g0, p.neighbour_vertex[j], inp.leader_pos)
    )

    # 2. everything into this robot's RG frame (eq. 17)
    sin_t, cos_t = sincos(b, inp.yaw)
    pos_rg = frames.to_rg(b, cos_t, sin_t, inp.pos)
    ref_rg = frames.to_rg(b, cos_t, sin_t, ref)
    ref_vel_rg = frames.to_rg(b, cos_t, sin_t, inp.leader_vel)
    npos_rg = b.map_slots(n, lambda j: frames.to_rg(b, cos_t, sin_t, inp.neighbour_pos[j]))
    nref_rg = b.map_slots(n, lambda j: frames.to_rg(b, cos_t, sin_t, nref[j]))

    def adrc_demand() -> tuple[list[Value], list[Value], list[Value], list[Value]]:
        # 3. consensus outer loop (eq. 23), over the neighbours whose last message is fresh
        vd = consensus.desired_velocity(
            b, p.k1, p.alpha, n, p.neighbour_weight, pos_rg, ref_rg, ref_vel_rg, npos_rg, nref_rg,
            p.message, p.max_age, p.age_rate, inp.neighbour_age, inp.neighbour_valid,
        )  # fmt: skip
        vd = b.cond(p.limited, lambda: [b.clamp(v, b.neg(p.v_max), p.v_max) for v in vd], lambda: vd)
        # 4. three parallel first-order ADRCs (eq. 25, 27-28)
        td_x1, tau = [], []
        for a in range(3):
            x1, f = adrc.tracking_differentiator(b, p.h, p.td_speed[a], s.td_x1[a], vd[a])
            td_x1.append(x1)
            tau.append(adrc.state_error_feedback(b, p.beta[a], p.b0[a], x1, f, s.leso_z1[a], s.leso_z2[a]))
        return vd, tau, td_x1, list(s.pid_integral)

    def pid_demand() -> tuple[list[Value], list[Value], list[Value], list[Value]]:
        # 3'. VS-POP-PID: position PID straight on the VS reference
        integrate = b.ieq(s.saturated, 0)
        tau, integral = [], []
        for a in range(3):
            err = b.sub(ref_rg[a], pos_rg[a])
            rate = b.sub(ref_vel_rg[a], inp.vel[a])
            axis_tau, axis_integral = pid.pid_axis(
                b, p.h, p.kp[a], p.ki[a], p.kd[a], s.pid_integral[a], err, rate, integrate
            )
            tau.append(axis_tau)
            integral.append(axis_integral)
        return list(ref_vel_rg), tau, list(s.td_x1), integral

    is_adrc = b.ieq(p.controller, ADRC)
    vd, tau, td_x1, integral = b.cond(is_adrc, adrc_demand, pid_demand)

    # 5. X-mode allocation (eq. 13-16)
    al = allocate(b, p.alloc, tau, s.servo)

    def leso_update() -> tuple[list[Value], list[Value]]:
        # 6. LESO (eq. 26): integrate over [t_k, t_k+1] with the measured velocity and the force
        # the thrusters produce over that interval; gives the estimates used at t_k+1.
        z1, z2 = [], []
        for a in range(3):
            new_z1, new_z2 = adrc.leso(
                b, p.h, p.l1[a], p.l2[a], p.b0[a], s.leso_z1[a], s.leso_z2[a], inp.vel[a], al.achieved[a]
            )
            z1.append(new_z1)
            z2.append(new_z2)
        return z1, z2

    z1, z2 = b.cond(is_adrc, leso_update, lambda: (list(s.leso_z1), list(s.leso_z2)))
    error = [b.sub(inp.pos[a], ref[a]) for a in range(3)]
    used = consensus.fresh_count(b, p.max_age, n, inp.neighbour_age, inp.neighbour_valid)
    out = RobotOutputs(vd, tau, al.thrust, al.servo, al.achieved, error, al.saturation, used, 0)
    nxt = RobotState(td_x1, z1, z2, integral, al.servo, b.select(b.ieq(al.saturation, 0), 0, 1))
    return b.cond(
        _all_finite(b, _fields_once(out, nxt)),
        lambda: (out, nxt),
        lambda: (safe_outputs(b, FAULT_NUMERIC), s),
    )


def real_values(obj: RobotOutputs | RobotState) -> list[Value]:
    """The real-valued fields of a struct-model instance, in struct order (from the model)."""
    out: list[Value] = []
    for f in describe(type(obj)).fields:
        if f.ctype == REAL:
            v = getattr(obj, f.name)
            out.extend(v if f.dims else [v])
    return out


output_values = state_values = real_values


def named_fields(obj: RobotOutputs | RobotState) -> list[tuple[str, Value | int]]:
    """(C-style field name, value) for every scalar of a struct, in struct order."""
    out: list[tuple[str, Value | int]] = []
    for f in fields(obj):
        v = getattr(obj, f.name)
        if isinstance(v, list):
            out.extend((f"{f.name}[{i}]", x) for i, x in enumerate(v))
        else:
            out.append((f.name, v))
    return out
