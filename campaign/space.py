"""The campaign's configuration space: random scenarios drawn from documented ranges.

``draw(seed, index)`` is a pure function of (seed, index): the same pair gives the same run on
any machine (numpy's PCG64 seeded with both).  The ranges are the README's table
("Campaigns"): robots, graph (with refusal probes every ``REFUSE_EVERY``-th draw), start,
ADRC and PID gains, currents, trajectory, actuators, controller, numeric, steps, faults and
links (``[comms]``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from busr.control.frames import vertex_offset
from busr.numeric.backends import Fixed, make_backend
from busr.scenario.parse import parse_config
from busr.scenario.robot_params import robot_params
from busr.scenario.schema import TABLE2_B, Config

MAX_ROBOTS = 32
MAX_NEIGHBOURS = MAX_ROBOTS - 1  # the campaign's builds hold every robot a robot can hear
REFUSE_EVERY = 10
HUGE_LIMITS = 0.2  # float runs whose limits.position is a quarter of the type's largest value
EXACT_START = 0.05  # runs that start on their vertices at rest, leader still: zero first demand
NUMERICS = ("f64", "f32", "fixed", "qF")
FAULT_INPUTS = ("pos", "yaw", "vel", "leader_pos", "leader_vel", "neighbour_pos")


@dataclass(frozen=True)
class Draw:
    """One drawn run: the scenario document and the choices that are not part of it."""

    index: int
    data: dict[str, Any]
    numeric: str
    controller: str
    actuators: str
    refused: dict[str, Any] | None = None  # a document validation must refuse (or None)


COMMS_SHARE = 0.5
"""Share of the runs whose messages go through a ``[comms]`` link model (busr.scenario.comms)."""


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return round(float(rng.uniform(lo, hi)), 6)


def _numeric(rng: np.random.Generator) -> str:
    kind = NUMERICS[int(rng.integers(len(NUMERICS)))]
    return f"q{int(rng.integers(8, 27))}" if kind == "qF" else kind


def _scale(numeric: str) -> tuple[float, float]:
    """(limits.position, limits.velocity) that fit the numeric type with room for the run."""
    if numeric in ("f64", "f32"):
        return 1000.0, 50.0
    frac = 19 if numeric == "fixed" else int(numeric[1:])
    top = Fixed(frac).max_real
    return min(1000.0, math.floor(top * 0.45)), min(50.0, math.floor(top * 0.2 * 100) / 100)


def _graph(rng: np.random.Generator, n: int) -> tuple[list[list[float]], list[float]]:
    p = rng.uniform(0.05, 0.6)
    adj = [[_u(rng, 0.1, 2.0) if i != j and rng.random() < p else 0.0 for j in range(n)] for i in range(n)]
    q = rng.uniform(0.1, 1.0)
    pins = [1.0 if rng.random() < q else 0.0 for _ in range(n)]
    if not any(pins):
        pins[int(rng.integers(n))] = 1.0
    reached = reached_from_leader(adj, pins)
    for i in range(n):  # connect every robot the leader cannot reach
        if i not in reached:
            if rng.random() < 0.5 or not reached:
                pins[i] = 1.0
            else:
                adj[i][int(rng.choice(sorted(reached)))] = _u(rng, 0.1, 2.0)
            reached = reached_from_leader(adj, pins)
    return adj, pins


def reached_from_leader(adj: list[list[float]], pins: list[float]) -> set[int]:
    """The robots (0-based) with a path from the leader: pinned ones and those hearing them."""
    n = len(pins)
    reached = {i for i in range(n) if pins[i] > 0}
    grew = True
    while grew:
        grew = False
        for i in range(n):
            if i not in reached and any(adj[i][j] > 0 for j in reached):
                reached.add(i)
                grew = True
    return reached


def _cut(rng: np.random.Generator, adj: list[list[float]], pins: list[float]) -> tuple[list, list]:
    """A graph in which robot ``lost`` has no path from the leader (validation must refuse it)."""
    n = len(pins)
    adj = [row[:] for row in adj]
    pins = pins[:]
    lost = int(rng.integers(n))
    pins[lost] = 0.0
    for j in range(n):
        adj[lost][j] = 0.0
    if not any(pins):
        pins[(lost + 1) % n] = 1.0
    return adj, pins


def _current(rng: np.random.Generator) -> Any:
    kind = rng.random()
    if kind < 0.4:
        return None
    if kind < 0.6:
        return {"amplitude": 0.0, "period": 1.0, "offset": _u(rng, -1.0, 1.0)}
    terms = [
        {
            "amplitude": _u(rng, 0.0, 3.0),
            "period": _u(rng, 1.0, 20.0),
            "phase": _u(rng, -math.pi, math.pi),
            "offset": _u(rng, -1.0, 1.0),
        }
        for _ in range(int(rng.integers(1, 3)))
    ]
    return terms if len(terms) > 1 else terms[0]


def _trajectory(rng: np.random.Generator, size: float) -> dict[str, Any]:
    kind = rng.random()
    if kind < 0.4:
        return {
            "type": "line",
            "start": [0.0, 0.0, 0.0],
            "velocity": [_u(rng, -0.17, 0.17) for _ in range(3)],
        }
    if kind < 0.7:
        return {
            "type": "helix",
            "radius": _u(rng, 0.5, size),
            "period": _u(rng, 20.0, 120.0),
            "climb_rate": _u(rng, -0.05, 0.05),
        }
    return {"type": "rectangle", "side": _u(rng, 0.5, size), "period": _u(rng, 20.0, 120.0)}


def _still() -> dict[str, Any]:
    """The leader at rest at the origin."""
    return {"type": "line", "start": [0.0, 0.0, 0.0], "velocity": [0.0, 0.0, 0.0]}


def _faults(
    rng: np.random.Generator,
    n: int,
    steps: int,
    heard: list[int],
    limits: tuple[float, float],
    floats: bool,
    huge: bool = False,
) -> list[dict[str, Any]]:
    out = []
    for _ in range(int(rng.integers(1, 7))):
        robot = int(rng.integers(n))
        kinds = [k for k in FAULT_INPUTS if k != "neighbour_pos" or heard[robot]]
        name = kinds[int(rng.integers(len(kinds)))]
        if name == "yaw":
            field, limit = "yaw", 4.0
        elif name == "neighbour_pos":
            field, limit = (
                f"neighbour_pos[{int(rng.integers(heard[robot]))}][{int(rng.integers(3))}]",
                limits[0],
            )
        else:
            field = f"{name}[{int(rng.integers(3))}]"
            limit = limits[0] if "pos" in name else limits[1]
        sign = 1.0 if rng.random() < 0.5 else -1.0
        pick = rng.random()
        if huge and "pos" in name and pick < 0.6:  # in range, from 1e-6 of the limit to the limit
            value = sign * limit * 10.0 ** _u(rng, -6.0, 0.0)
        elif pick < 0.25:
            value = math.nan
        elif pick < 0.4:
            value = sign * math.inf
        elif pick < 0.65:
            value = sign * limit * _u(rng, 1.01, 10.0)
        elif pick < 0.9 or not floats:
            value = sign * limit * _u(rng, 0.9, 1.0)
        else:
            value = sign * 1e30
        out.append({"step": int(rng.integers(steps)), "robot": robot + 1, "input": field, "value": value})
    return out


def draw(seed: int, index: int) -> Draw:
    """Run ``index`` of the campaign with seed ``seed``."""
    rng = np.random.default_rng([seed, index])
    n = int(rng.integers(2, MAX_ROBOTS + 1))
    numeric = _numeric(rng)
    pos_limit, vel_limit = _scale(numeric)
    size = min(5.0, pos_limit / 8.0)
    floats = numeric in ("f64", "f32")
    huge = floats and rng.random() < HUGE_LIMITS
    if huge:  # inputs may come near the type's range: overflow inside the step (FAULT_NUMERIC)
        pos_limit = float(np.finfo(np.float32 if numeric == "f32" else np.float64).max) / 4.0
    exact = rng.random() < EXACT_START
    radius = _u(rng, 0.2, size)
    h = 0.01 if rng.random() < 0.3 else 0.02
    steps = int(rng.integers(100, 401))
    adj, pins = _graph(rng, n)
    robots = []
    spread = rng.uniform(0.0, min(1.0, size / 4))
    for i in range(n):
        a = 2.0 * math.pi * i / n
        r: dict[str, Any] = {
            "position": [
                round(radius * math.cos(a) + rng.normal(0, spread), 6),
                round(radius * math.sin(a) + rng.normal(0, spread), 6),
                round(rng.normal(0, spread), 6),
            ],
            "yaw": _u(rng, -math.pi, math.pi),
            "velocity": [_u(rng, -0.2, 0.2) for _ in range(3)],
        }
        if exact:  # on its vertex, at rest: the first demand is exactly zero
            r["position"] = [*vertex_offset(radius, i, n), 0.0]
            r["velocity"] = [0.0, 0.0, 0.0]
        dist = {axis: c for axis in ("u", "v", "w") if (c := _current(rng)) is not None}
        if dist and not exact:
            r["disturbance"] = dist
        robots.append(r)
    base = "auto" if rng.random() < 0.6 else (0.0 if rng.random() < 0.1 else _u(rng, 0.2, 3.0))
    allocation: dict[str, Any] = {
        "f_max": _u(rng, 2.0, 6.0),
        "chi_max_deg": _u(rng, 15.0, 60.0),
        "f_x_base": base,
        "f_x_min": 0.0 if exact or rng.random() < 0.1 else _u(rng, 0.0, 0.3),
    }
    if rng.random() < 0.5:
        allocation["servo_rate_deg_s"] = _u(rng, 100.0, 1000.0)
    data: dict[str, Any] = {
        "name": f"campaign-{seed}-{index}",
        "description": f"busr campaign --seed {seed}, run {index}",
        "simulation": {"duration": round(steps * h, 6), "step": h, "metrics_start": 0.0},
        "formation": {"radius": radius, "yaw": 0.0 if exact else _u(rng, -math.pi, math.pi)},
        "graph": {"adjacency": adj, "leader": pins},
        "trajectory": _still() if exact else _trajectory(rng, size),
        "adrc": {
            "k1": [_u(rng, 0.2, 3.0) for _ in range(3)],
            "td_speed": [_u(rng, 2.0, 25.0) for _ in range(3)],
            "bandwidth": [_u(rng, 5.0, 0.9 / h if h > 0.02 else 45.0) for _ in range(3)],
            "b0": [round(TABLE2_B[a] * _u(rng, 0.6, 1.5), 6) for a in range(3)],
            "beta": [_u(rng, 2.0, 20.0) for _ in range(3)],
        },
        "pid": {
            "kp": [_u(rng, 2.0, 20.0) for _ in range(3)],
            "ki": [_u(rng, 0.0, 5.0) for _ in range(3)],
            "kd": [_u(rng, 0.0, 3.0) for _ in range(3)],
        },
        "allocation": allocation,
        "limits": {"v_max": _u(rng, 0.2, 1.0), "position": pos_limit, "velocity": vel_limit, "yaw": 4.0},
        "robots": robots,
    }
    if rng.random() < 0.5 or huge:
        heard = [sum(1 for w in row if w > 0) for row in adj]
        data["faults"] = _faults(rng, n, steps, heard, (pos_limit, vel_limit), floats, huge)
    refused = None
    if index % REFUSE_EVERY == REFUSE_EVERY - 1:
        bad_adj, bad_pins = _cut(rng, adj, pins)
        refused = {**data, "graph": {"adjacency": bad_adj, "leader": bad_pins}}
        refused.pop("faults", None)
    controller = "adrc" if rng.random() < 0.7 else "pid"
    actuators = "limited" if rng.random() < 0.5 else "ideal"
    crng = np.random.default_rng([seed, index, 1])  # its own stream: the draws above stay as they were
    if crng.random() < COMMS_SHARE:
        data["comms"] = _comms(crng, h, steps, pins)
    return Draw(index, data, numeric, controller, actuators, refused)


def _comms(rng: np.random.Generator, h: float, steps: int, pins: list[float]) -> dict[str, Any]:
    """A ``[comms]`` table: broadcast period, latency, jitter, loss (bursty or not), method, age
    limit and discount, and an outage of a robot that hears the leader (so every graph still
    reaches every robot)."""
    end = steps * h
    out: dict[str, Any] = {
        "seed": int(rng.integers(0, 2**31)),
        "period": round(h * int(rng.integers(1, 11)), 6),
        "latency": _u(rng, 0.0, min(0.5, end / 2)),
        "jitter": _u(rng, 0.0, 0.1) if rng.random() < 0.5 else 0.0,
        "loss": _u(rng, 0.0, 0.6) if rng.random() < 0.7 else 0.0,
        "method": "error" if rng.random() < 0.5 else "position",
        "max_age": _u(rng, 0.1, 3.0),
    }
    if out["loss"] > 0 and rng.random() < 0.5:
        out["burst_length"] = _u(rng, max(1.0, out["loss"] / (1.0 - out["loss"])) + 0.01, 8.0)
    if rng.random() < 0.5:
        out["age_discount"] = _u(rng, 0.2, 3.0)
    pinned = [i for i, w in enumerate(pins) if w > 0]
    if rng.random() < 0.5:
        start = _u(rng, 0.0, end / 2)
        out["outages"] = [
            {"robot": int(rng.choice(pinned)) + 1, "start": start, "end": start + _u(rng, h, end / 2)}
        ]
    return out


def validate(d: Draw, data: dict[str, Any] | None = None) -> Config:
    """The draw's config, checked as ``busr sil`` checks it (ConfigError if refused)."""
    cfg = parse_config(data if data is not None else d.data, d.data["name"])
    b = make_backend(d.numeric)
    for i in range(cfg.n):
        robot_params(cfg, b, i, d.controller, d.actuators)
    return cfg
