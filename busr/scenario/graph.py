"""The formation graph: its Laplacian, reachability from the leader and the stability
condition of the consensus loop (eq. 33)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np


def laplacian(adjacency: np.ndarray) -> np.ndarray:
    """Follower Laplacian L_n: l_ij = -a_ij (i != j), l_ii = sum_j a_ij."""
    a = np.asarray(adjacency, dtype=float)
    return np.diag(a.sum(axis=1)) - a


def unreachable_from_leader(adjacency: Any, alpha: Sequence[float]) -> list[int]:
    """Robots (0-based) with no directed path from the leader (a_ij > 0: i hears j)."""
    hears = [[(j, float(w)) for j, w in enumerate(row) if w > 0] for row in adjacency]
    return unreachable(hears, alpha)


def unreachable(hears: Sequence[Sequence[tuple[int, float]]], alpha: Sequence[float]) -> list[int]:
    """``unreachable_from_leader`` with the graph given per robot i as the (j, a_ij) it hears."""
    n = len(alpha)
    heard_by: list[list[int]] = [[] for _ in range(n)]  # j -> the robots that hear j
    for i, row in enumerate(hears):
        for j, w in row:
            if w > 0:
                heard_by[j].append(i)
    reached = {i for i in range(n) if alpha[i] > 0}
    frontier = list(reached)
    while frontier:
        j = frontier.pop()
        for i in heard_by[j]:
            if i not in reached:
                reached.add(i)
                frontier.append(i)
    return [i for i in range(n) if i not in reached]


def hurwitz_margin(adjacency: np.ndarray, alpha: Sequence[float]) -> float:
    """min Re(eig(L + Q)): positive iff -(L + Q) is Hurwitz (eq. 33 converges)."""
    m = laplacian(adjacency) + np.diag(np.asarray(alpha, dtype=float))
    return float(np.min(np.linalg.eigvals(m).real))
