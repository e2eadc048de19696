"""A function of one float64 array, kept for the next call on the same bits.

Robots that do not turn keep their yaw bit for bit from step to step (and across the RK4
stages), so the libm work on it (cos, sin, the angle wrap) need not be redone.  The result is
exactly what the function gives (it is the function's own result, reused), shared between
calls: callers read it and never write it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Generic, TypeVar

import numpy as np

R = TypeVar("R")


class BitsMemo(Generic[R]):
    """``fn(a)``, recomputed only when ``a`` differs from the last argument in some bit."""

    def __init__(self, fn: Callable[[np.ndarray], R]) -> None:
        self._fn = fn
        self._key: np.ndarray | None = None
        self._value: R | None = None

    def __call__(self, a: np.ndarray) -> R:
        bits = np.ascontiguousarray(a).view(np.uint64)
        key = self._key
        if key is None or key.shape != bits.shape or not np.array_equal(key, bits):
            self._value = self._fn(a)
            self._key = bits.copy()
        return self._value  # type: ignore[return-value]
