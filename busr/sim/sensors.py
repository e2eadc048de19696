"""The one shared conversion of float64 plant values into a backend's typed controller inputs.

Both the Python reference and the generated C receive exactly these values (SIL and PIL hand
the C the raw bits produced here)."""

from __future__ import annotations

import math
from collections.abc import Sequence

from busr.control.controller import RobotInputs
from busr.numeric.backends import Backend


def wrap_angle(a: float) -> float:
    """Yaw as an IMU reports it: in [-pi, pi).  NaN and +-inf pass through unchanged (there is no
    angle to wrap), so the controller's input check sees them and gives its safe output."""
    if not math.isfinite(a):
        return a
    return math.fmod(math.fmod(a + math.pi, 2.0 * math.pi) + 2.0 * math.pi, 2.0 * math.pi) - math.pi


def make_inputs(
    b: Backend,
    pos: Sequence[float],
    yaw: float,
    vel: Sequence[float],
    leader_pos: Sequence[float],
    leader_vel: Sequence[float],
    neighbour_pos: Sequence[Sequence[float]],
    neighbour_age: Sequence[float] | None = None,
    neighbour_valid: Sequence[int] | None = None,
) -> RobotInputs:
    """Typed inputs of one robot from float64 measurements and messages (ideal links unless
    told: every message received, 0 s old)."""
    f = b.from_input
    k = len(neighbour_pos)
    return RobotInputs(
        pos=[f(x) for x in pos],
        yaw=f(wrap_angle(yaw)),
        vel=[f(x) for x in vel],
        leader_pos=[f(x) for x in leader_pos],
        leader_vel=[f(x) for x in leader_vel],
        neighbour_pos=[[f(x) for x in q] for q in neighbour_pos],
        neighbour_age=[f(x) for x in (neighbour_age if neighbour_age is not None else [0.0] * k)],
        neighbour_valid=[int(v) for v in (neighbour_valid if neighbour_valid is not None else [1] * k)],
    )
