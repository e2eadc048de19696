"""One chunk of a campaign: draw its runs, validate them, run them closed loop, report.

``run_chunk(seed, indices)`` is what a Dask task runs (``campaign.distributed``) and returns a
JSON-able ``dict``; ``combine`` adds chunk results up.  Valid runs of one numeric are one SIL
fleet (``sil.fleet``: every robot of every run in one batch step, compared bit for bit with
the C build); a draw that validation refuses is counted, and a draw meant to be refused (a
graph with an unreachable robot) that validation accepts is a ``validation_holes`` entry.  A
run with a mismatch is written out as a scenario document with the replay command and its
step, and shrunk (``campaign.shrink``).
"""

from __future__ import annotations

import copy
import time
from collections.abc import Mapping
from typing import Any

from busr.errors import ConfigError
from busr.scenario.schema import Config
from busr.scenario.swarm import to_toml
from campaign.shrink import shrink_failure
from campaign.space import MAX_NEIGHBOURS, Draw, draw, validate
from sil import coverage as coverage_tools
from sil.build import Build, build_numeric
from sil.cli import _json_values
from sil.fleet import FleetRun, run_fleet


def builder(numeric: str, coverage: bool, perturb: Mapping[str, int] | None) -> Build:
    """The campaign's C build of ``numeric`` (every robot can hear every other one)."""
    if coverage:
        return coverage_tools.coverage_build(numeric, MAX_NEIGHBOURS)
    return build_numeric(numeric, max_neighbours=MAX_NEIGHBOURS, perturb=perturb)


def replay_command(d: Draw, path: str = "FILE") -> str:
    choices = f"--numeric {d.numeric} --controller {d.controller} --actuators {d.actuators}"
    return f"busr sil --config {path} {choices}"


def failing_document(d: Draw, data: dict[str, Any], first: dict[str, Any] | None, note: str = "") -> str:
    """The scenario TOML of a failing run, with how to replay it and where it fails."""
    where = ""
    if first:
        where = f"first mismatch: step {first['step']}, robot {first['robot']}, {first['field']}"
    header = "\n".join(
        line for line in (f"busr campaign run {d.index}{note}", f"replay: {replay_command(d)}", where) if line
    )
    return to_toml(data, header)


def run_chunk(
    seed: int,
    indices: list[int],
    *,
    coverage: bool = False,
    max_steps: int | None = None,
    shrink: bool = True,
    perturb: Mapping[str, int] | None = None,
) -> dict[str, Any]:
    """Runs ``indices`` of campaign ``seed``: counts, failing runs, coverage counts."""
    t0 = time.perf_counter()
    out: dict[str, Any] = {
        "runs": 0,
        "values_compared": 0,
        "mismatches": 0,
        "robot_steps": 0,
        "refused_configs": 0,
        "refused": [],
        "validation_holes": [],
        "diverged": [],
        "fault_runs": 0,
        "fault_steps": 0,
        "saturated_steps": 0,
        "numerics": {},
        "failures": [],
        "coverage": {},
    }
    by_numeric: dict[str, list[tuple[Draw, Config]]] = {}
    for i in indices:
        d = draw(seed, i)
        if d.refused is not None:
            try:
                validate(d, d.refused)
                out["validation_holes"].append({"index": i, "document": to_toml(d.refused)})
            except ConfigError:
                out["refused_configs"] += 1
        try:
            cfg = validate(d)
        except ConfigError as e:
            out["refused_configs"] += 1
            out["refused"].append({"index": i, "reason": str(e)})
            continue
        by_numeric.setdefault(d.numeric, []).append((d, cfg))
    if coverage:
        coverage_tools.reset()
    for numeric, runs in sorted(by_numeric.items()):
        build = builder(numeric, coverage, perturb)
        fleet = [FleetRun(cfg, d.controller, d.actuators, max_steps, d.data["name"]) for d, cfg in runs]
        for (d, cfg), o in zip(runs, run_fleet(fleet, numeric, build, raise_divergence=False), strict=True):
            r = o.result
            out["runs"] += 1
            out["values_compared"] += r.values_compared
            out["mismatches"] += r.mismatches
            out["robot_steps"] += r.steps * r.robots
            out["fault_steps"] += r.fault_steps
            out["saturated_steps"] += r.saturated_steps
            out["fault_runs"] += bool(cfg.faults)
            out["numerics"][numeric] = out["numerics"].get(numeric, 0) + 1
            if o.diverged is not None:
                out["diverged"].append({"index": d.index, "error": str(o.diverged)})
            if r.mismatches:
                first = _json_values(r.first_mismatch.to_dict()) if r.first_mismatch else None
                failure = {
                    "index": d.index,
                    "numeric": numeric,
                    "controller": d.controller,
                    "actuators": d.actuators,
                    "first_mismatch": first,
                    "replay": replay_command(d),
                    "document": failing_document(d, d.data, first),
                }
                if shrink:
                    small = shrink_failure(d, cfg, build, first["step"] if first else r.steps)
                    if small is not None:
                        data, sfirst = small
                        failure["shrunk"] = {
                            "robots": len(data["robots"]),
                            "first_mismatch": sfirst,
                            "document": failing_document(d, data, sfirst, " (shrunk)"),
                        }
                out["failures"].append(failure)
    if coverage:
        out["coverage"] = coverage_tools.collect()
    out["seconds"] = time.perf_counter() - t0
    return out


def combine(total: dict[str, Any] | None, part: dict[str, Any]) -> dict[str, Any]:
    """Chunk results added up."""
    if total is None:
        return copy.deepcopy(part)
    for k, v in part.items():
        if k == "coverage":
            coverage_tools.merge(total["coverage"], v)
        elif k == "numerics":
            for nm, c in v.items():
                total[k][nm] = total[k].get(nm, 0) + c
        elif isinstance(v, list):
            total[k].extend(v)
        else:
            total[k] += v
    return total
