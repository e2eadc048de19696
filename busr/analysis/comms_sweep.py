"""Formation tracking under imperfect links: many ``[comms]`` variants of a scenario at once.

``run_many`` steps runs side by side (``busr.sim.world.World``, every robot of every run in one
batch controller step per control step, the same bits as ``busr sim`` gives each run alone);
``sweep`` runs the grid latency x loss x method over scenarios and measures each cell:
formation distance error (RMS, max) and mean square tracking error over t >= ``t0``.
``busr comms sweep`` writes the result as JSON and heat maps (``busr.cli.comms_plot``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from busr.analysis.delay_margin import check_scan_size, full_delay_margin, neighbour_delay_margin
from busr.control.controller import initial_state, step
from busr.errors import DivergenceError
from busr.numeric.backends import make_backend
from busr.numeric.batch import BatchFixed, make_batch
from busr.numeric.lanes import reals, stack, take
from busr.scenario.comms import Comms, Phase
from busr.scenario.robot_params import robot_params
from busr.scenario.schema import Config
from busr.scenario.trajectory import leader_state
from busr.sim.metrics import formation_errors, formation_pairs
from busr.sim.simulate import reference_positions
from busr.sim.world import World, thruster_forces

SCENARIOS = ("straight", "spiral", "pentagon")
LATENCIES = (0.0, 0.25, 0.5, 1.0, 1.5, 2.0)
LOSSES = (0.0, 0.2, 0.4, 0.6)
METHODS: dict[str, dict[str, Any]] = {
    "position": {"method": "position"},  # the paper's: the last received position
    "error": {"method": "error"},  # the neighbour's error against its reference, stamped
    "discounted": {"method": "error", "age_discount": 1.0},  # and weights a_ij T / (T + age), T = 1 s
}
"""The sweep's methods: name -> the ``[comms]`` keys that make it."""
T0 = 10.0  # s: the sweep's metrics window starts here (after the transient)
SETTLED = 10.0  # s: the last stretch of a run, where a slow convergence has settled


def with_comms(
    cfg: Config, *, latency: float, loss: float, method: str = "position", period: float = 0.2,
    jitter: float = 0.0, burst_length: float | None = None, max_age: float = 3.0, seed: int = 0,
    age_discount: float | None = None,
) -> Config:  # fmt: skip
    """``cfg`` with a ``[comms]`` table of one latency and loss on every link, its own graph."""
    comms = Comms(
        seed=seed, period=(period,) * cfg.n, phase=(0.0,) * cfg.n, latency=latency, jitter=jitter,
        loss=loss, burst_length=burst_length, max_age=max_age, method=method,
        schedule=(Phase(0.0, cfg.hears),), age_discount=age_discount,
    )  # fmt: skip
    return dataclasses.replace(cfg, comms=comms)


def run_many(
    cfgs: Sequence[Config], numeric: str = "f64", progress: Callable[[int, int], None] | None = None
) -> list[np.ndarray | DivergenceError]:
    """Run every config closed loop (its own controller and actuators), all in one world; per
    run the (steps, n, 3) positions at every t_k, or the divergence that ended it."""
    b = make_backend(numeric)
    world = World(cfgs, limits=True)
    bb = make_batch(b, world.lanes)
    params = stack(bb, [robot_params(c, b, i, c.controller, c.actuators) for c in cfgs for i in range(c.n)])
    state = initial_state(bb)
    out_pos: list[Any] = [np.zeros((c.steps, c.n, 3)) for c in cfgs]
    live = list(range(len(cfgs)))
    n_steps = max(c.steps for c in cfgs)
    for k in range(n_steps):
        if isinstance(bb, BatchFixed):
            bb.tick = k
        m = world.measurements(k)
        for fr, r in enumerate(live):
            if k < cfgs[r].steps:
                out_pos[r][k] = world.x[world.start[fr] : world.start[fr + 1], 0:3]
        with bb.quiet():
            out, state = step(bb, params, state, world.batch_inputs(bb, m))
        lanes = world.lanes
        if world.links.wants_errors:
            world.broadcast(k, np.stack([reals(bb, v, lanes) for v in out.error], axis=1))
        thrust = np.stack([reals(bb, v, lanes) for v in out.thrust], axis=1)
        servo = np.stack([reals(bb, v, lanes) for v in out.servo], axis=1)
        diverged = world.step(k, thruster_forces(thrust, servo))
        if diverged:
            for fr, err in diverged.items():
                out_pos[live[fr]] = err
            keep = [fr for fr in range(len(live)) if fr not in diverged]
            kept = world.keep_runs(keep)
            params, state = take(params, kept), take(state, kept)
            if isinstance(bb, BatchFixed):
                bb.take_lanes(kept)
            bb.lanes = world.lanes
            live = [live[fr] for fr in keep]
            if not live:
                break
        if progress is not None:
            progress(k + 1, n_steps)
    return out_pos


def reference_track(cfg: Config) -> np.ndarray:
    """(steps, n, 3) float64 virtual-structure references at every t_k."""
    leader = [leader_state(cfg.trajectory, k * cfg.step)[0] for k in range(cfg.steps)]
    return np.stack([reference_positions(cfg, lp) for lp in leader])


def cell_metrics(cfg: Config, pos: np.ndarray, ref: np.ndarray, t0: float = T0) -> dict[str, float]:
    """Formation distance error (RMS, max) and mean square tracking error (mean and worst robot
    axis) over t >= t0, and the formation error max over the run's last ``SETTLED`` seconds."""
    t = np.arange(cfg.steps) * cfg.step
    sel = t >= t0 - 1e-9
    fe = formation_errors(pos[sel], ref[sel], formation_pairs(cfg.n, cfg.hears))
    mse = np.mean((pos[sel] - ref[sel]) ** 2, axis=0)
    last = t[sel] >= t[-1] - SETTLED - 1e-9
    return {
        "formation_error_rms": float(np.sqrt(np.mean(fe**2))),
        "formation_error_max": float(np.max(fe)),
        "formation_error_max_settled": float(np.max(fe[last])),
        "mse_mean": float(np.mean(mse)),
        "mse_max": float(np.max(mse)),
    }


def margins(cfg: Config) -> dict[str, float | None]:
    """The delay margins of ``busr.analysis.delay_margin`` for the scenario's graph and surge k1 (None: no
    finite margin)."""
    check_scan_size(cfg.n, cfg.name)
    k1 = cfg.adrc["k1"][0]
    lag = 1.0 / cfg.adrc["td_speed"][0]
    alpha = np.asarray(cfg.leader)
    vals = {
        "full_delay": full_delay_margin(cfg.adjacency, alpha, k1),
        "neighbour_delay": neighbour_delay_margin(cfg.adjacency, alpha, k1),
        "neighbour_delay_td_lag": neighbour_delay_margin(cfg.adjacency, alpha, k1, lag=lag),
    }
    return {k: (v if math.isfinite(v) else None) for k, v in vals.items()}


def sweep(
    scenarios: dict[str, Config], *, latencies: Sequence[float] = LATENCIES, losses: Sequence[float] = LOSSES,
    methods: Sequence[str] = tuple(METHODS), numeric: str = "f64", t0: float = T0,
    progress: Callable[[int, int], None] | None = None, **comms: Any,
) -> dict[str, Any]:  # fmt: skip
    """The grid over every scenario; ``comms``: the other ``with_comms`` settings."""
    grid = [(s, m, lat, loss) for s in scenarios for m in methods for lat in latencies for loss in losses]
    runs = [
        with_comms(scenarios[s], latency=lat, loss=loss, **METHODS[m], **comms) for s, m, lat, loss in grid
    ]
    ideal = list(scenarios.values())
    results = run_many([*ideal, *runs], numeric, progress)
    out: dict[str, Any] = {"t0": t0, "numeric": numeric, "latencies": list(latencies), "losses": list(losses),
                           "methods": list(methods), "comms": comms, "scenarios": {}}  # fmt: skip
    refs = {s: reference_track(c) for s, c in scenarios.items()}
    for idx, (s, cfg) in enumerate(scenarios.items()):
        base = results[idx]
        out["scenarios"][s] = {
            "robots": cfg.n,
            "ideal": cell_metrics(cfg, base, refs[s], t0) if isinstance(base, np.ndarray) else None,
            "margins": margins(cfg),
            "cells": [],
        }
    for (s, m, lat, loss), res in zip(grid, results[len(ideal) :], strict=True):
        cell: dict[str, Any] = {"method": m, "latency": lat, "loss": loss}
        if isinstance(res, np.ndarray):
            cell.update(cell_metrics(scenarios[s], res, refs[s], t0), diverged=None)
        else:
            cell.update(diverged=str(res))
        out["scenarios"][s]["cells"].append(cell)
    return out
