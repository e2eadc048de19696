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

from busr.constants import constants
from busr.numeric import Backend, Value
from busr.trig import atan2, hypot, sincos

# Sign of each thruster's horizontal offset in eq. 13: (surge, sway).
SURGE_SIGN = (-1, 1, 1, -1)
SWAY_SIGN = (-1, -1, 1, 1)


@dataclass(frozen=True)
class AllocationParams:
    """Typed allocation parameters of one robot."""

    limited: bool
    auto_base: bool
    f_x_base: Value  # used when not auto_base
    f_max: Value
    chi_max: Value
    cot_chi_max: Value
    f_x_min: Value  # floor of every thruster's horizontal component (auto base)


@dataclass
class Allocation:
    thrust: list[Value]  # F_1..F_4 (N)
    servo: list[Value]  # chi_1..chi_4 (rad)
    achieved: list[Value]  # B_X F: the force the thrusters produce (tau_u, tau_v, tau_w)
    saturation: int  # bit i: F_i clipped; bit 4+i: chi_i clipped (fixed base only)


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


def minimal_base(
    b: Backend, cot_chi_max: Value, f_x_min: Value, offsets: Sequence[Value], fz: Value
) -> Value:
    """The smallest f_x_base with base + d_i >= max(cot(chi_max) |f_z|, f_x_min) for all i."""
    need = b.max(b.mul(cot_chi_max, b.abs(fz)), f_x_min)
    base = b.sub(need, offsets[0])
    for d in offsets[1:]:
        base = b.max(base, b.sub(need, d))
    return base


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


def allocate(b: Backend, p: AllocationParams, tau: Sequence[Value]) -> Allocation:
    """Eq. 13-16: thrusts and servo angles for the force demand tau = (tau_u, tau_v, tau_w)."""
    k = constants(b)
    offsets = thruster_offsets(b, tau[0], tau[1])
    fz = b.mul(k.quarter, tau[2])  # eq. 14 with f_z_base = 0
    base = minimal_base(b, p.cot_chi_max, p.f_x_min, offsets, fz) if p.auto_base else p.f_x_base
    thrust = []
    servo = []
    for d in offsets:
        fx = b.add(base, d)
        thrust.append(hypot(b, fx, fz))  # eq. 15
        servo.append(atan2(b, fz, fx))  # eq. 16, with atan2 semantics
    if not p.limited:
        return Allocation(thrust, servo, list(tau), 0)

    saturation = 0
    peak = thrust[0]
    for f in thrust[1:]:
        peak = b.max(peak, f)
    if b.gt(peak, p.f_max):
        scale = b.div(p.f_max, peak)
        for i in range(4):
            if b.gt(thrust[i], p.f_max):
                saturation |= 1 << i
            thrust[i] = b.mul(thrust[i], scale)
    neg_chi_max = b.neg(p.chi_max)
    for i in range(4):
        thrust[i] = b.clamp(thrust[i], k.zero, p.f_max)
        # with the auto base |chi_i| <= chi_max holds by construction: the clamp trims rounding
        if not p.auto_base and (b.gt(servo[i], p.chi_max) or b.lt(servo[i], neg_chi_max)):
            saturation |= 1 << (4 + i)
        servo[i] = b.clamp(servo[i], neg_chi_max, p.chi_max)
    return Allocation(thrust, servo, force_of(b, thrust, servo), saturation)
