"""Delay margins of the consensus outer loop (eq. 23 on single integrators, v = desired velocity).

Two readings of a delay tau on the messages:

- ``full_delay_margin``: every term of v_i = -k1 [(L + Q) e](t - tau) delayed (the classical
  setting of Olfati-Saber & Murray 2004): stable iff tau < (pi/2 - |arg lambda|) / (k1 |lambda|)
  for every eigenvalue lambda of L + Q (pi / (2 k1 lambda_max) for a symmetric graph).
- ``neighbour_delay_margin``: what eq. 23 with real messages is: a robot knows its own error now
  and only its neighbours' terms are late, de/dt = -k1 (D + Q) e(t) + k1 A e(t - tau).  A root
  s = j w crosses when det(j w I + k1 (D + Q) - k1 A e^{-j w tau}) = 0; scanning theta = w tau
  over [0, 2 pi) for eigenvalues of k1 (A e^{-j theta} - D - Q) on the imaginary axis gives the
  smallest such tau, or none (delay-independent stability, e.g. when alpha_i + d_i > sum_j a_ij).

Both methods of ``[comms]`` have the same margin: a broadcast position differs from a broadcast
error only by the reference's motion, an input of the loop (the naive method's bias), not a
change of its dynamics.  The ADRC inner loop (the TD's lag 1 / td_speed) and the broadcast
period (a message is on average period / 2 older than the latency) eat into it.
"""

from __future__ import annotations

import math

import numpy as np

from busr.errors import ConfigError
from busr.scenario.graph import laplacian

SCAN_POINTS = 40000  # frequencies of the neighbour-delay scan, geometric over 1e-4..w_max rad/s
MAX_SCAN_ROBOTS = 16  # robots: the scan costs SCAN_POINTS n x n eigenvalue problems (16: about a minute)


def full_delay_margin(adjacency: np.ndarray, alpha: np.ndarray, k1: float) -> float:
    """s: the largest tau for which v = -k1 (L + Q) e(t - tau) stays stable."""
    lam = np.linalg.eigvals(laplacian(adjacency) + np.diag(np.asarray(alpha, dtype=float)))
    return float(min((math.pi / 2 - abs(np.angle(x))) / (k1 * abs(x)) for x in lam))


def check_scan_size(n: int, name: str = "the graph") -> None:
    """Refuse (one-line ``ConfigError``) a neighbour-delay scan of more than MAX_SCAN_ROBOTS."""
    if n > MAX_SCAN_ROBOTS:
        raise ConfigError(
            f"margin: {name} has {n} robots; the neighbour-delay margin solves {SCAN_POINTS:,} eigenvalue "
            f"problems of n x n (n^3 each), limited to {MAX_SCAN_ROBOTS} robots (about a minute)"
        )


def neighbour_delay_margin(
    adjacency: np.ndarray, alpha: np.ndarray, k1: float, lag: float = 0.0, w_max: float = 1e3
) -> float:
    """s: the smallest neighbour-term delay at which a root reaches the imaginary axis (inf: none
    up to ``w_max`` rad/s).  ``lag``: the inner loop as a first-order lag 1 / (1 + lag s) between
    the desired and the actual velocity (0: ideal single integrators).

    Per robot s (1 + lag s) e_i = v_i, so roots solve det(d(s) I + M - A e^{-s tau}) = 0 with
    d(s) = s (1 + lag s) / k1 and M = D + Q; on s = j w that holds iff an eigenvalue nu of
    (d I + M)^{-1} A has |nu| = 1, and then tau = arg(nu) / w (mod 2 pi / w)."""
    a = np.asarray(adjacency, dtype=float)
    m = np.diag(a.sum(axis=1) + np.asarray(alpha, dtype=float))
    n = a.shape[0]
    check_scan_size(n)
    ws = np.geomspace(1e-4, w_max, SCAN_POINTS)
    parts = []
    for w in np.array_split(ws, max(1, len(ws) * n * n // 2_000_000)):  # batched LAPACK, bounded memory
        d = 1j * w * (1.0 + 1j * w * lag) / k1
        parts.append(np.linalg.eigvals(np.linalg.solve(d[:, None, None] * np.eye(n) + m, a)))
    nu = np.concatenate(parts)
    nu = np.take_along_axis(nu, np.argsort(-np.abs(nu), axis=1, kind="stable"), axis=1)
    mod = np.abs(nu) - 1.0
    best = math.inf
    for r in range(n):
        for k in np.nonzero(np.sign(mod[:-1, r]) != np.sign(mod[1:, r]))[0]:
            f = mod[k, r] / (mod[k, r] - mod[k + 1, r])
            w = ws[k] + f * (ws[k + 1] - ws[k])
            phase = np.angle(nu[k, r] + f * (nu[k + 1, r] - nu[k, r])) % (2.0 * math.pi)
            best = min(best, phase / w)
    return best
