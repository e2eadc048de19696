"""Large formations: n robots on a ring graph following a line (``busr/scenarios/swarm1000.toml``).

``ring_data(n)`` is the scenario document (what ``swarm1000.toml`` holds for n = 1000): the
robots on a regular n-gon of about 1 m spacing, each hearing its two ring neighbours, every
fifth robot also the virtual leader, started a little off its vertex with its own heading.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from busr.scenario.parse import parse_config
from busr.scenario.schema import Config

SPACING = 1.0  # m between ring neighbours


def ring_data(n: int, duration: float = 30.0, seed: int = 1000) -> dict[str, Any]:
    """The TOML document of an n-robot ring formation following a line."""
    rng = np.random.default_rng(seed)
    radius = max(1.0, n * SPACING / (2.0 * math.pi))
    robots = []
    for i in range(n):
        a = 2.0 * math.pi * i / n
        off = rng.uniform(-0.3, 0.3, 3)
        robots.append(
            {
                "position": [round(radius * math.cos(a) + off[0], 3), round(radius * math.sin(a) + off[1], 3),
                             round(off[2], 3)],
                "yaw": round(float(rng.uniform(-math.pi, math.pi)), 3),
            }
        )  # fmt: skip
    edges = [[i + 1, (i - 1) % n + 1] for i in range(n)] + [[i + 1, (i + 1) % n + 1] for i in range(n)]
    return {
        "name": f"swarm{n}",
        "description": f"{n} robots on a ring graph following a line",
        "simulation": {"duration": duration, "step": 0.02, "metrics_start": 5.0, "controller": "adrc",
                       "actuators": "limited"},
        "formation": {"radius": round(radius, 6), "yaw": 0.0},
        "graph": {"edges": sorted(edges), "leader": [1.0 if i % 5 == 0 else 0.0 for i in range(n)]},
        "trajectory": {"type": "line", "start": [0.0, 0.0, 0.0], "velocity": [0.1, 0.05, 0.0]},
        "adrc": {"k1": 1.0, "td_speed": 10.0, "bandwidth": 10.0, "b0": 2.37, "beta": 10.0},
        "robots": robots,
    }  # fmt: skip


def ring_config(n: int, duration: float = 30.0, seed: int = 1000) -> Config:
    """``ring_data`` parsed and validated."""
    return parse_config(ring_data(n, duration, seed), f"swarm{n}")


def to_toml(data: dict[str, Any], header: str = "") -> str:
    """A scenario document as TOML text (the subset scenario files use)."""
    lines = [f"# {line}" for line in header.splitlines()]
    tables = []
    for k, v in data.items():
        if isinstance(v, dict):
            tables.append((k, v))
        elif not (isinstance(v, list) and v and isinstance(v[0], dict)):
            lines.append(f"{k} = {_value(v)}")
    for k, v in tables:
        lines += ["", f"[{k}]"] + [f"{kk} = {_wrapped(vv)}" for kk, vv in v.items()]
    for k, v in data.items():
        if isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                lines += ["", f"[[{k}]]"] + [f"{kk} = {_value(vv)}" for kk, vv in item.items()]
    return "\n".join(lines) + "\n"


def _wrapped(v: Any, width: int = 100) -> str:
    """A long array over several lines (items packed up to ``width`` characters)."""
    text = _value(v)
    if len(text) <= width or not isinstance(v, list | tuple):
        return text
    rows, row = [], ""
    for item in (_value(x) for x in v):
        if row and len(row) + len(item) + 2 > width - 4:
            rows.append(row)
            row = ""
        row = f"{row}, {item}" if row else item
    rows.append(row)
    return "[\n    " + ",\n    ".join(rows) + ",\n]"


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(float(v))
    if isinstance(v, int):
        return str(v)
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")
