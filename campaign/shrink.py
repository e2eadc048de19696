"""Shrinking a failing campaign run to a smaller configuration that still fails.

Greedy, bounded: cut the run after its failing step, drop faults, currents and then robots
(keeping the first m robots and the graph between them, pinning to the leader any robot that
would lose its path), and keep each change that still gives a mismatch.
"""

from __future__ import annotations

import copy
from typing import Any

from busr.errors import ConfigError
from campaign.space import Draw, reached_from_leader, validate
from sil.build import Build
from sil.cli import _json_values
from sil.fleet import FleetRun, run_fleet

MAX_TRIES = 24


def _fails(d: Draw, data: dict[str, Any], build: Build) -> dict[str, Any] | None:
    """The first mismatch of ``data`` run as draw ``d`` (None if it passes or is refused)."""
    try:
        cfg = validate(d, data)
    except ConfigError:
        return None
    o = run_fleet([FleetRun(cfg, d.controller, d.actuators)], d.numeric, build, raise_divergence=False)[0]
    m = o.result.first_mismatch
    return _json_values(m.to_dict()) if m is not None else None


def _fewer_robots(data: dict[str, Any], m: int) -> dict[str, Any]:
    out = copy.deepcopy(data)
    out["robots"] = out["robots"][:m]
    adj = [row[:m] for row in out["graph"]["adjacency"][:m]]
    pins = out["graph"]["leader"][:m]
    reached = reached_from_leader(adj, pins)
    pins = [1.0 if i not in reached else p for i, p in enumerate(pins)]
    out["graph"] = {"adjacency": adj, "leader": pins}
    out["faults"] = [f for f in out.get("faults", []) if f["robot"] <= m and "neighbour" not in f["input"]]
    if not out["faults"]:
        out.pop("faults")
    return out


def shrink_failure(
    d: Draw, cfg: Any, build: Build, step: int
) -> tuple[dict[str, Any], dict[str, Any]] | None:
    """(smaller document, its first mismatch), or None if nothing smaller fails."""
    data = copy.deepcopy(d.data)
    h = data["simulation"]["step"]
    data["simulation"]["duration"] = round((step + 1) * h, 9)
    first = _fails(d, data, build)
    if first is None:
        return None
    tries = 0

    def attempt(candidate: dict[str, Any]) -> bool:
        nonlocal data, first, tries
        tries += 1
        got = _fails(d, candidate, build)
        if got is not None:
            data, first = candidate, got
            return True
        return False

    for k in range(len(data.get("faults", [])) - 1, -1, -1):
        if tries >= MAX_TRIES:
            break
        c = copy.deepcopy(data)
        del c["faults"][k]
        if not c["faults"]:
            c.pop("faults")
        attempt(c)
    for r in range(len(data["robots"])):
        if tries >= MAX_TRIES:
            break
        if "disturbance" in data["robots"][r]:
            c = copy.deepcopy(data)
            c["robots"][r].pop("disturbance")
            attempt(c)
    m = len(data["robots"])
    while m > 2 and tries < MAX_TRIES:
        m = max(2, m // 2)
        if not attempt(_fewer_robots(data, m)):
            break
    return data, first
