"""Reference frames: the virtual structure (eq. 20-22) and the rotating global frame (eq. 17)."""

from __future__ import annotations

import math
from collections.abc import Sequence

from busr.numeric.backends import Backend, Value
from busr.numeric.record import block


def vertex_offset(radius: float, index: int, n: int) -> tuple[float, float]:
    """Eq. 21: vertex ``index`` (0-based) of a regular n-gon of circumradius ``radius``.

    Evaluated once, in float64, when parameters are built: the vertices are constants of the
    virtual structure and reach both implementations as exact literals of the backend type.
    """
    angle = 2.0 * math.pi * index / n
    return radius * math.cos(angle), radius * math.sin(angle)


@block
def vs_reference(
    b: Backend,
    cos_g0: Value,
    sin_g0: Value,
    vertex: Sequence[Value],
    leader_pos: Sequence[Value],
) -> list[Value]:
    """Eq. 22: a vertex (x_vs, y_vs, z_vs = 0) rotated by gamma0 and moved to the leader."""
    x = b.add(b.sub(b.mul(cos_g0, vertex[0]), b.mul(sin_g0, vertex[1])), leader_pos[0])
    y = b.add(b.add(b.mul(sin_g0, vertex[0]), b.mul(cos_g0, vertex[1])), leader_pos[1])
    return [x, y, leader_pos[2]]


@block
def to_rg(b: Backend, cos_t: Value, sin_t: Value, v: Sequence[Value]) -> list[Value]:
    """Eq. 17: an inertial vector expressed in the robot's rotating global (RG) frame."""
    x = b.add(b.mul(cos_t, v[0]), b.mul(sin_t, v[1]))
    y = b.add(b.neg(b.mul(sin_t, v[0])), b.mul(cos_t, v[1]))
    return [x, y, v[2]]
