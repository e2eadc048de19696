"""X-mode thrust allocation (eq. 10-16) with the Table 1 limits.

Sign convention: heave force tau_w = sum_i F_i sin(chi_i) (the sign of eq. 12/14; eq. 11's
heave row has the opposite sign, see docs/equations.md), f_z_base = 0 (no net heave).

Horizontal base: ``auto`` takes the smallest common base f_x_base for which every thruster has
f_xi >= max(cot(chi_max) |f_zi|, f_x_min) (so |chi_i| <= chi_max and F_i > 0); at that base the
largest thrust is minimal.  The floor f_x_min keeps every servo angle continuous through
f_z = 0 (without it the thruster at the floor would flip between +chi_max and -chi_max).
If the largest thrust still exceeds F_max (``limited`` only), every F_i is scaled by the
same factor: chi_i is unchanged and the achieved force is the demand shrunk along its own
direction (desaturation).  A number fixes the base as in the paper.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from busr.control.trig import polar, sincos
from busr.numeric.backends import Backend, Value
from busr.numeric.constants import constants
from busr.numeric.record import block
from busr.numeric.structs import INT, REAL, cfield, cstruct

# Sign of each thruster's horizontal offset in eq. 13: (surge, sway).
SURGE_SIGN = (-1, 1, 1, -1)
SWAY_SIGN = (-1, -1, 1, 1)


@cstruct("busr_alloc_params", "Typed allocation parameters of one robot.")
@dataclass(frozen=True)
class AllocationParams:
    """Typed allocation parameters of one robot."""

    limited: bool = cfield(INT, (), "1: per-thruster limits, desaturation, servo clamp")
    auto_base: bool = cfield(INT, (), "1: the smallest feasible common base f_x_base")
    f_x_base: Value = cfield(REAL, (), "fixed horizontal base (N), used when auto_base == 0")
    f_max: Value = cfield(REAL, (), "Table 1 thrust limit (N)")
    chi_max: Value = cfield(REAL, (), "servo limit (rad), eq. 16 constraint")
    cot_chi_max: Value = cfield(REAL, (), "cot(chi_max)")
    f_x_min: Value = cfield(REAL, (), "floor of every thruster's horizontal component (auto base)")
    rate_limited: bool = cfield(INT, (), "1: servo angles slew at most servo_step_max per step (limited)")
    servo_step_max: Value = cfield(REAL, (), "servo slew limit per control step (rad)")


@cstruct("busr_allocation", "Result of the X-mode allocation.")
@dataclass
class Allocation:
    thrust: list[Value] = cfield(REAL, (4,), "F_1..F_4 (N)")
    servo: list[Value] = cfield(REAL, (4,), "chi_1..chi_4 (rad)")
    achieved: list[Value] = cfield(REAL, (3,), "B_X F: the force the thrusters produce (tau_u, tau_v, tau_w)")
    saturation: int = cfield(INT, (), "bit i: F_i clipped; bit 4+i: chi_i clipped (fixed base only)")


@block
def thruster_offsets(b: Backend, tau_u: Value, tau_v: Value) -> list[Value]:
    """Eq. 13 without the base: +-sqrt(2)/4 tau_u +- sqrt(2)/4 tau_v per thruster."""
    k = constants(b)
    du = b.mul(k.sqrt2_over_4, tau_u)
    dv = b.mul(k.sqrt2_over_4, tau_v)
    return [
        b.sub(b.neg(du), dv),
        b.sub(du, dv),
        b.add(du, dv),
        b.add(b.neg(du), dv),
    ]


@block
def minimal_base(
    b: Backend, cot_chi_max: Value, f_x_min: Value, offsets: Sequence[Value], fz: Value
) -> Value:
    """The smallest f_x_base with base + d_i >= max(cot(chi_max) |f_z|, f_x_min) for all i."""
    need = b.max(b.mul(cot_chi_max, b.abs(fz)), f_x_min)
    base = b.sub(need, offsets[0])
    for d in offsets[1:]:
        base = b.max(base, b.sub(need, d))
    return base


@block
def force_of(b: Backend, thrust: Sequence[Value], servo: Sequence[Value]) -> list[Value]:
    """Eq. 10-11: (tau_u, tau_v, tau_w) = B_X F, with the heave sign of eq. 12/14."""
    k = constants(b)
    fu = k.zero
    fv = k.zero
    fw = k.zero
    for i in range(4):
        s, c = sincos(b, servo[i])
        fx = b.mul(thrust[i], c)
        fu = b.add(fu, fx) if SURGE_SIGN[i] > 0 else b.sub(fu, fx)
        fv = b.add(fv, fx) if SWAY_SIGN[i] > 0 else b.sub(fv, fx)
        fw = b.add(fw, b.mul(thrust[i], s))
    return [b.mul(k.inv_sqrt2, fu), b.mul(k.inv_sqrt2, fv), fw]


@block
def allocate(
    b: Backend, p: AllocationParams, tau: Sequence[Value], servo_prev: Sequence[Value]
) -> Allocation:
    """Eq. 13-16: thrusts and servo angles for the force demand tau = (tau_u, tau_v, tau_w);
    servo_prev are the angles commanded one step earlier (for the servo rate limit)."""
    k = constants(b)
    offsets = thruster_offsets(b, tau[0], tau[1])
    fz = b.mul(k.quarter, tau[2])  # eq. 14 with f_z_base = 0
    base = b.cond(
        p.auto_base, lambda: minimal_base(b, p.cot_chi_max, p.f_x_min, offsets, fz), lambda: p.f_x_base
    )
    fx = [b.add(base, d) for d in offsets]
    thrust, servo = [], []
    for f in fx:  # eq. 15 (hypot) and eq. 16 (atan2 semantics), one quotient for both
        force, chi = polar(b, f, fz)  # F_i, chi_i
        thrust.append(force)
        servo.append(chi)
    return b.cond(
        p.limited,
        lambda: apply_limits(b, p, thrust, servo, servo_prev),
        lambda: Allocation(thrust, servo, list(tau), 0),
    )


@block
def apply_limits(
    b: Backend,
    p: AllocationParams,
    thrust: Sequence[Value],
    servo: Sequence[Value],
    servo_prev: Sequence[Value],
) -> Allocation:
    """Table 1 limits: one common scale when the largest thrust exceeds F_max (desaturation),
    then every thrust in [0, F_max] and every servo angle in [-chi_max, chi_max], slewing at
    most servo_step_max from servo_prev when the rate limit is on."""
    k = constants(b)
    peak = thrust[0]
    for f in thrust[1:]:
        peak = b.max(peak, f)

    def desaturate() -> tuple[list[Value], int]:
        scale = b.div(p.f_max, peak)
        flags = 0
        for i in range(4):
            flags = b.ior(flags, b.select(b.gt(thrust[i], p.f_max), 1 << i, 0))
        return [b.mul(f, scale) for f in thrust], flags

    scaled, saturation = b.cond(b.gt(peak, p.f_max), desaturate, lambda: (list(thrust), 0))
    neg_chi_max = b.neg(p.chi_max)

    def servo_flags() -> int:
        flags = 0
        for i in range(4):
            out_of_range = b.lor(b.gt(servo[i], p.chi_max), b.lt(servo[i], neg_chi_max))
            flags = b.ior(flags, b.select(out_of_range, 1 << (4 + i), 0))
        return flags

    # with the auto base |chi_i| <= chi_max holds by construction: the clamp trims rounding
    saturation = b.ior(saturation, b.cond(p.auto_base, lambda: 0, servo_flags))
    limited_thrust = [b.clamp(f, k.zero, p.f_max) for f in scaled]
    limited_servo = [b.clamp(c, neg_chi_max, p.chi_max) for c in servo]
    limited_servo = b.cond(
        p.rate_limited,
        lambda: [
            rate_limit(b, p.servo_step_max, prev, c)
            for prev, c in zip(servo_prev, limited_servo, strict=True)
        ],
        lambda: limited_servo,
    )
    return Allocation(limited_thrust, limited_servo, force_of(b, limited_thrust, limited_servo), saturation)


@block
def rate_limit(b: Backend, step_max: Value, previous: Value, target: Value) -> Value:
    """Servo slew limit: the commanded angle moves towards target by at most step_max per step."""
    return b.clamp(target, b.sub(previous, step_max), b.add(previous, step_max))
