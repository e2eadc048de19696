"""One robot's whole control step: typed inputs + state -> outputs + next state.

Block order: virtual structure, RG rotation, consensus (or PID), TD + LSEF of the three
ADRCs, allocation, then the LESO update with the force the thrusters will produce.  The
structs below are mirrored field for field by the generated C (``codegen``); SIL compares
every field as raw bits.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

from busr import adrc, consensus, frames, pid
from busr.allocation import AllocationParams, allocate
from busr.constants import constants
from busr.numeric import Backend, Value
from busr.trig import sincos

ADRC = 0
PID = 1
CONTROLLERS = {"adrc": ADRC, "pid": PID}

FAULT_INPUT = 1  # an input is NaN, infinite or outside its limit
FAULT_NUMERIC = 2  # an output or state value came out non-finite


@dataclass(frozen=True)
class RobotParams:
    """Typed parameters of one robot (constants of its firmware build)."""

    controller: int  # ADRC or PID
    h: Value  # control step (s)
    vertex: tuple[Value, Value]  # eq. 21, own vertex in the VS frame
    cos_g0: Value  # eq. 22, cos/sin of the VS yaw gamma0
    sin_g0: Value
    alpha: Value  # leader pinning weight alpha_i
    neighbour_weight: tuple[Value, ...]  # a_ij of each neighbour heard
    neighbour_vertex: tuple[tuple[Value, Value], ...]  # their vertices (eq. 21)
    k1: tuple[Value, Value, Value]  # eq. 23 outer-loop gains (surge, sway, heave)
    td_speed: tuple[Value, Value, Value]  # eq. 25 speed factor
    l1: tuple[Value, Value, Value]  # eq. 26, 2 omega
    l2: tuple[Value, Value, Value]  # eq. 26, omega^2
    b0: tuple[Value, Value, Value]  # eq. 26/28 input gain estimate b_u
    beta: tuple[Value, Value, Value]  # eq. 27 LSEF gain
    kp: tuple[Value, Value, Value]  # PID baseline gains
    ki: tuple[Value, Value, Value]
    kd: tuple[Value, Value, Value]
    v_max: Value  # limited mode: |desired velocity| per axis
    pos_limit: Value  # input validity limits
    vel_limit: Value
    yaw_limit: Value
    alloc: AllocationParams

    @property
    def limited(self) -> bool:
        return self.alloc.limited


@dataclass
class RobotState:
    """Controller memory carried from step to step."""

    td_x1: list[Value]  # eq. 25 tracked desired velocity, per axis
    leso_z1: list[Value]  # eq. 26 velocity estimate, predicted for the next step
    leso_z2: list[Value]  # eq. 26 total-disturbance estimate, predicted for the next step
    pid_integral: list[Value]  # PID baseline integrators
    saturated: int  # the last allocation saturated (freezes the PID integrators)


@dataclass
class RobotInputs:
    """One step's measurements and messages, already in the backend type."""

    pos: list[Value]  # own inertial position x, y, z (m)
    yaw: Value  # own yaw theta (rad), in [-pi, pi]
    vel: list[Value]  # own body (= RG) velocity u, v, w (m/s)
    leader_pos: list[Value]  # virtual leader position at t_k (inertial)
    leader_vel: list[Value]  # and velocity
    neighbour_pos: list[list[Value]] = field(default_factory=list)  # as received, inertial


@dataclass
class RobotOutputs:
    vel_desired: list[Value]  # eq. 23 (RG frame)
    tau: list[Value]  # eq. 28 force demand (RG frame)
    thrust: list[Value]  # F_1..F_4 (N)
    servo: list[Value]  # chi_1..chi_4 (rad)
    achieved: list[Value]  # B_X F (what the LESO is fed in limited mode)
    saturation: int  # allocation flags (bit i thrust i, bit 4+i servo i)
    fault: int  # FAULT_* flags; nonzero means the safe output was given


def initial_state(b: Backend) -> RobotState:
    z = constants(b).zero
    return RobotState([z] * 3, [z] * 3, [z] * 3, [z] * 3, 0)


def _inputs_valid(b: Backend, p: RobotParams, inp: RobotInputs) -> bool:
    ok = b.is_finite_within(inp.yaw, p.yaw_limit)
    for v in (*inp.pos, *inp.leader_pos, *(x for n in inp.neighbour_pos for x in n)):
        ok = b.is_finite_within(v, p.pos_limit) and ok
    for v in (*inp.vel, *inp.leader_vel):
        ok = b.is_finite_within(v, p.vel_limit) and ok
    return ok


def _all_finite(b: Backend, values: list[Value]) -> bool:
    fmax = constants(b).finite_max
    ok = True
    for v in values:
        ok = b.is_finite_within(v, fmax) and ok
    return ok


def safe_outputs(b: Backend, fault: int) -> RobotOutputs:
    """Zero thrust, neutral servos."""
    z = constants(b).zero
    return RobotOutputs([z] * 3, [z] * 3, [z] * 4, [z] * 4, [z] * 3, 0, fault)


def step(b: Backend, p: RobotParams, s: RobotState, inp: RobotInputs) -> tuple[RobotOutputs, RobotState]:
    """One control step of one robot.  Does not modify ``s``."""
    with b.quiet():
        return _step(b, p, s, inp)


def _step(b: Backend, p: RobotParams, s: RobotState, inp: RobotInputs) -> tuple[RobotOutputs, RobotState]:
    k = constants(b)
    if not _inputs_valid(b, p, inp):
        return safe_outputs(b, FAULT_INPUT), s

    # 1. virtual structure (eq. 22), own and neighbours' references, inertial
    ref = frames.vs_reference(b, p.cos_g0, p.sin_g0, p.vertex, inp.leader_pos)
    nref = [frames.vs_reference(b, p.cos_g0, p.sin_g0, v, inp.leader_pos) for v in p.neighbour_vertex]

    # 2. everything into this robot's RG frame (eq. 17)
    sin_t, cos_t = sincos(b, inp.yaw)
    pos_rg = frames.to_rg(b, cos_t, sin_t, inp.pos)
    ref_rg = frames.to_rg(b, cos_t, sin_t, ref)
    ref_vel_rg = frames.to_rg(b, cos_t, sin_t, inp.leader_vel)
    npos_rg = [frames.to_rg(b, cos_t, sin_t, q) for q in inp.neighbour_pos]
    nref_rg = [frames.to_rg(b, cos_t, sin_t, q) for q in nref]

    td_x1 = list(s.td_x1)
    z1 = list(s.leso_z1)
    z2 = list(s.leso_z2)
    integral = list(s.pid_integral)
    tau = [k.zero] * 3
    if p.controller == ADRC:
        # 3. consensus outer loop (eq. 23)
        vd = consensus.desired_velocity(
            b, p.k1, p.alpha, p.neighbour_weight, pos_rg, ref_rg, ref_vel_rg, npos_rg, nref_rg
        )
        if p.limited:
            vd = [b.clamp(v, b.neg(p.v_max), p.v_max) for v in vd]
        # 4. three parallel first-order ADRCs (eq. 26, 25, 27-28)
        for a in range(3):
            td_x1[a], f = adrc.tracking_differentiator(b, p.h, p.td_speed[a], td_x1[a], vd[a])
            tau[a] = adrc.state_error_feedback(b, p.beta[a], p.b0[a], td_x1[a], f, z1[a], z2[a])
    else:
        # 3'. VS-POP-PID: position PID straight on the VS reference
        vd = list(ref_vel_rg)
        for a in range(3):
            err = b.sub(ref_rg[a], pos_rg[a])
            rate = b.sub(ref_vel_rg[a], inp.vel[a])
            tau[a], integral[a] = pid.pid_axis(
                b, p.h, p.kp[a], p.ki[a], p.kd[a], integral[a], err, rate, s.saturated == 0
            )

    # 5. X-mode allocation (eq. 13-16)
    al = allocate(b, p.alloc, tau)
    if p.controller == ADRC:
        # 6. LESO (eq. 26): integrate over [t_k, t_k+1] with the measured velocity and the force
        # the thrusters produce over that interval; gives the estimates used at t_k+1.
        for a in range(3):
            z1[a], z2[a] = adrc.leso(
                b, p.h, p.l1[a], p.l2[a], p.b0[a], z1[a], z2[a], inp.vel[a], al.achieved[a]
            )
    out = RobotOutputs(vd, tau, al.thrust, al.servo, al.achieved, al.saturation, 0)
    nxt = RobotState(td_x1, z1, z2, integral, 1 if al.saturation else 0)
    if not _all_finite(b, output_values(out) + state_values(nxt)):
        return safe_outputs(b, FAULT_NUMERIC), s
    return out, nxt


def output_values(o: RobotOutputs) -> list[Value]:
    """The real-valued outputs, in struct order."""
    return [*o.vel_desired, *o.tau, *o.thrust, *o.servo, *o.achieved]


def state_values(s: RobotState) -> list[Value]:
    """The real-valued state fields, in struct order."""
    return [*s.td_x1, *s.leso_z1, *s.leso_z2, *s.pid_integral]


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
