"""Consensus outer loop (eq. 23) and the stability condition of the graph (eq. 33)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from busr.numeric import Backend, Value
from busr.record import block


@block
def desired_velocity(
    b: Backend,
    k1: Sequence[Value],
    alpha: Value,
    n: int,
    weights: Sequence[Value],
    pos: Sequence[Value],
    ref: Sequence[Value],
    ref_vel: Sequence[Value],
    neighbour_pos: Sequence[Sequence[Value]],
    neighbour_ref: Sequence[Sequence[Value]],
) -> list[Value]:
    """Eq. 23, per RG axis a (all vectors in robot i's RG frame):

    v_d[a] = ref_vel[a] + k1[a] * ( -alpha (p[a] - ref[a])
                                    - sum_j a_ij ((p[a] - p_j[a]) - (ref[a] - ref_j[a])) )

    over the n neighbours heard.  (The third line of eq. 23 prints z_rg-di for z_rg-refi: a
    typo, read as the reference.)
    """
    out = []
    for a in range(3):

        def neighbour_term(j: int, acc: Value, a: int = a) -> Value:
            rel = b.sub(b.sub(pos[a], neighbour_pos[j][a]), b.sub(ref[a], neighbour_ref[j][a]))
            return b.sub(acc, b.mul(weights[j], rel))

        acc = b.fori(n, neighbour_term, b.neg(b.mul(alpha, b.sub(pos[a], ref[a]))))
        out.append(b.add(ref_vel[a], b.mul(k1[a], acc)))
    return out


def laplacian(adjacency: np.ndarray) -> np.ndarray:
    """Follower Laplacian L_n: l_ij = -a_ij (i != j), l_ii = sum_j a_ij."""
    a = np.asarray(adjacency, dtype=float)
    return np.diag(a.sum(axis=1)) - a


def unreachable_from_leader(adjacency: np.ndarray, alpha: Sequence[float]) -> list[int]:
    """Robots (0-based) with no directed path from the leader (a_ij > 0: i hears j)."""
    n = len(alpha)
    reached = {i for i in range(n) if alpha[i] > 0}
    frontier = list(reached)
    while frontier:
        j = frontier.pop()
        for i in range(n):
            if adjacency[i][j] > 0 and i not in reached:
                reached.add(i)
                frontier.append(i)
    return [i for i in range(n) if i not in reached]


def hurwitz_margin(adjacency: np.ndarray, alpha: Sequence[float]) -> float:
    """min Re(eig(L + Q)): positive iff -(L + Q) is Hurwitz (eq. 33 converges)."""
    m = laplacian(adjacency) + np.diag(np.asarray(alpha, dtype=float))
    return float(np.min(np.linalg.eigvals(m).real))
