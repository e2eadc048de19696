"""Leader (virtual structure centre) trajectories of the paper, evaluated in float64."""

from __future__ import annotations

import math

from busr.scenario.schema import Trajectory


def leader_state(traj: Trajectory, t: float) -> tuple[list[float], list[float]]:
    """Position and velocity of the virtual leader at time t (inertial, m and m/s)."""
    v = traj.values
    if traj.type == "line":  # eq. 39
        pos = [s + u * t for s, u in zip(v["start"], v["velocity"], strict=True)]
        return pos, list(v["velocity"])
    if traj.type == "helix":  # eq. 43
        w = 2.0 * math.pi / v["period"]
        r = v["radius"]
        cx, cy = v["center"]
        pos = [cx + r * math.cos(w * t), cy + r * math.sin(w * t), v["z0"] + v["climb_rate"] * t]
        vel = [-r * w * math.sin(w * t), r * w * math.cos(w * t), v["climb_rate"]]
        return pos, vel
    return _rectangle(v, t)


def _rectangle(v: dict, t: float) -> tuple[list[float], list[float]]:
    """Eq. 47-50: one lap per period, counter-clockwise from (+s/2, +s/2) towards -x.

    The paper's speed 16/T_real cannot fit its 0.9 m side; the perimeter over the period
    (4 s / T) does, with t restarting at each segment (docs/equations.md)."""
    half = v["side"] / 2.0
    cx, cy = v["center"]
    quarter = v["period"] / 4.0
    speed = v["side"] / quarter
    lap_t = math.fmod(t, v["period"])
    seg = min(int(lap_t // quarter), 3)
    ts = lap_t - seg * quarter
    d = speed * ts
    if seg == 0:
        x, y, vx, vy = half - d, half, -speed, 0.0
    elif seg == 1:
        x, y, vx, vy = -half, half - d, 0.0, -speed
    elif seg == 2:
        x, y, vx, vy = -half + d, -half, speed, 0.0
    else:
        x, y, vx, vy = half, -half + d, 0.0, speed
    return [cx + x, cy + y, v["z"]], [vx, vy, 0.0]
