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

from busr.consensus import laplacian


def full_delay_margin(adjacency: np.ndarray, alpha: np.ndarray, k1: float) -> float:
    """s: the largest tau for which v = -k1 (L + Q) e(t - tau) stays stable."""
    lam = np.linalg.eigvals(laplacian(adjacency) + np.diag(np.asarray(alpha, dtype=float)))
    return float(min((math.pi / 2 - abs(np.angle(x))) / (k1 * abs(x)) for x in lam))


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
    ws = np.geomspace(1e-4, w_max, 40000)
    mods, nus = [], []
    for w in ws:
        d = 1j * w * (1.0 + 1j * w * lag) / k1
        nu = np.linalg.eigvals(np.linalg.solve(d * np.eye(n) + m, a))
        order = np.argsort(-np.abs(nu))
        nus.append(nu[order])
        mods.append(np.abs(nu[order]))
    mod, nu = np.array(mods) - 1.0, np.array(nus)
    best = math.inf
    for r in range(n):
        for k in np.nonzero(np.sign(mod[:-1, r]) != np.sign(mod[1:, r]))[0]:
            f = mod[k, r] / (mod[k, r] - mod[k + 1, r])
            w = ws[k] + f * (ws[k + 1] - ws[k])
            phase = np.angle(nu[k, r] + f * (nu[k + 1, r] - nu[k, r])) % (2.0 * math.pi)
            best = min(best, phase / w)
    return best
