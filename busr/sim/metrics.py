"""Tracking and formation metrics like the paper's Tables 3-5."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from itertools import combinations

import numpy as np

from busr.sim.simulate import SimResult


@dataclass
class Metrics:
    mse: list[list[float]]  # per robot, per inertial axis x, y, z, over t >= metrics_start (m^2)
    formation_error_rms: float  # pairwise | |p_i - p_j| - |r_i - r_j| |, over t >= metrics_start (m)
    formation_error_max: float
    saturated_fraction: float  # robot-steps with a clipped thruster, whole run
    unallocated_peak: float  # max |tau - B_X F| over the run (N)
    fault_steps: int  # robot-steps that gave the safe output
    tracking_error_stats: list[dict[str, float]]  # per robot: Euclidean error min/max/median
    formation_error_stats: dict[str, float]  # min/max/median of the pairwise error
    metrics_start: float
    settling_time: float = 0.0  # s: from here on the run has converged (``settling_time``)
    transient_in_metrics: bool = False  # settling_time > metrics_start: the metrics include the transient

    def to_dict(self) -> dict:
        return asdict(self)


def _stats(x: np.ndarray) -> dict[str, float]:
    return {"min": float(np.min(x)), "max": float(np.max(x)), "median": float(np.median(x))}


ALL_PAIRS_MAX = 64
"""Up to this many robots the formation error is taken over every pair of robots; above, over the
pairs that hear each other (the graph's edges), which keeps it linear in the robot count."""


Hears = tuple[tuple[tuple[int, float], ...], ...]


def formation_pairs(n: int, hears: Hears | None = None) -> list[tuple[int, int]]:
    """The robot pairs (i < j) whose distance errors make the formation error."""
    if n <= ALL_PAIRS_MAX or hears is None:
        return list(combinations(range(n), 2))
    return sorted({(min(i, j), max(i, j)) for i, row in enumerate(hears) for j, _ in row})


def formation_errors(
    pos: np.ndarray, ref: np.ndarray, pairs: list[tuple[int, int]] | None = None
) -> np.ndarray:
    """(N, pairs) distance errors between the robots of each pair (default: every pair)."""
    n = pos.shape[1]
    cols = []
    for i, j in pairs if pairs is not None else combinations(range(n), 2):
        d = np.linalg.norm(pos[:, i] - pos[:, j], axis=1)
        d_ref = np.linalg.norm(ref[:, i] - ref[:, j], axis=1)
        cols.append(np.abs(d - d_ref))
    return np.stack(cols, axis=1)


SETTLE_FACTOR = 2.0  # the band: this many times the error's envelope over the run's last quarter ...
SETTLE_FLOOR = 0.01  # m: ... and never narrower than this
SETTLE_TAIL = 0.25  # share of the run that gives the envelope


def settled_from(t: np.ndarray, e: np.ndarray) -> float:
    """The first time from which ``e`` (>= 0) stays within its band: SETTLE_FACTOR times its peak
    over the last SETTLE_TAIL of the run, at least SETTLE_FLOOR (0.0 if it never leaves it)."""
    band = max(SETTLE_FACTOR * float(np.max(e[int((1 - SETTLE_TAIL) * len(e)) :])), SETTLE_FLOOR)
    out = np.flatnonzero(e > band)
    if out.size == 0:
        return float(t[0])
    return round(float(t[min(out[-1] + 1, len(t) - 1)]), 9)


def settling_time(r: SimResult, pairs: list[tuple[int, int]]) -> float:
    """When the run has converged: the later of the settling times of the worst robot's Euclidean
    tracking error and of the worst pair's formation distance error (``settled_from``)."""
    track = np.max(np.linalg.norm(r.pos - r.ref, axis=2), axis=1)
    form = np.max(formation_errors(r.pos, r.ref, pairs), axis=1) if pairs else np.zeros_like(track)
    return max(settled_from(r.t, track), settled_from(r.t, form))


def compute_metrics(r: SimResult) -> Metrics:
    t0 = r.config.metrics_start
    sel = r.t >= t0 - 1e-9
    err = r.pos[sel] - r.ref[sel]
    mse = np.mean(err**2, axis=0)  # (n, 3)
    pairs = formation_pairs(r.config.n, r.config.hears)
    fe = formation_errors(r.pos[sel], r.ref[sel], pairs)
    settle = settling_time(r, pairs)
    euclid = np.linalg.norm(err, axis=2)  # (N, n)
    unalloc = np.linalg.norm(r.tau - r.achieved, axis=2) if r.actuators == "limited" else np.zeros(1)
    return Metrics(
        mse=mse.tolist(),
        formation_error_rms=float(np.sqrt(np.mean(fe**2))),
        formation_error_max=float(np.max(fe)),
        saturated_fraction=float(np.mean((r.saturation & 0xF) != 0)),
        unallocated_peak=float(np.max(unalloc)),
        fault_steps=int(np.count_nonzero(r.fault)),
        tracking_error_stats=[_stats(euclid[:, i]) for i in range(euclid.shape[1])],
        formation_error_stats=_stats(fe),
        metrics_start=t0,
        settling_time=settle,
        transient_in_metrics=settle > t0 + 1e-9,
    )
