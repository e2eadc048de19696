"""The BUSR plant (eq. 8/9 with the current disturbance forces of eq. 19), float64, RK4.

State per robot: x, y, z, theta (inertial), u, v, w, r (body).  The actuator force is held
over each step (zero-order hold); disturbances are evaluated at the RK4 stage times.

A step whose result is not finite, or (given ``StateLimits``) leaves the positions and
velocities the controller accepts, raises ``DivergenceError`` naming the first robot, the step
and the value: a run never carries on with NaN.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from busr.control.allocation import SURGE_SIGN, SWAY_SIGN
from busr.errors import DivergenceError
from busr.numeric.bits_memo import BitsMemo

STATE_NAMES = ("position x", "position y", "position z", "yaw", "velocity u", "velocity v", "velocity w",
               "yaw rate r")  # fmt: skip
STATE_UNITS = ("m", "m", "m", "rad", "m/s", "m/s", "m/s", "rad/s")


@dataclass(frozen=True)
class StateLimits:
    """What the run may reach: |x|, |y|, |z| <= position, |u|, |v|, |w| <= velocity (the config's
    ``limits``: beyond them the controller only gives its safe output)."""

    position: float
    velocity: float


class Plant:
    """n robots, vectorised over robots."""

    def __init__(
        self,
        a1: Sequence[float],
        a2: Sequence[float],
        b: Sequence[float],
        disturbance: Callable[[float], np.ndarray | None],
        limits: StateLimits | None = None,
    ) -> None:
        self.a1 = np.asarray(a1, dtype=float)  # (4,) per axis u, v, w, r
        self.a2 = np.asarray(a2, dtype=float)
        self.b = np.asarray(b, dtype=float)
        self.disturbance = disturbance  # t -> (n, 4) forces Omega_f (N, N m), or None for none
        self.limits = limits
        self._yaw_trig = BitsMemo(_cos_sin)  # RK4 stages and robots that do not turn: same yaw
        # per-axis coefficients as (4, 1) columns, or (4, n) rows when each robot has its own
        self._rows = tuple(
            np.ascontiguousarray(c.T) if c.ndim == 2 else c[:, None] for c in (self.a1, self.a2, self.b)
        )

    def derivative(self, x: np.ndarray, tau: np.ndarray, t: float) -> np.ndarray:
        """d/dt of the (n, 8) state under body forces tau (n, 4) at time t."""
        return self.rates(np.ascontiguousarray(x.T), np.ascontiguousarray(tau.T), t).T

    def rates(self, xt: np.ndarray, tau_t: np.ndarray, t: float | np.ndarray) -> np.ndarray:
        """``derivative`` with robots along the last axis: the (8, n) state, (4, n) forces (every
        state variable a contiguous row, so numpy runs each op as one loop over the robots)."""
        c, s = self._yaw_trig(xt[3])
        u, v = xt[4], xt[5]
        dx = np.empty_like(xt)
        np.subtract(np.multiply(c, u, out=dx[0]), s * v, out=dx[0])  # eq. 3-4, eta' = J(theta) v
        np.add(np.multiply(s, u, out=dx[1]), c * v, out=dx[1])
        dx[2:4] = xt[6:8]
        vel, out = xt[4:8], dx[4:8]
        a1, a2, b = self._rows
        current = self.disturbance(t)  # None: no current anywhere (the forces stand alone)
        forcing = tau_t if current is None else tau_t + current.T
        # eq. 19, (a1 v + (a2 v) v) + b forcing, each product into a buffer of its own
        np.multiply(a1, vel, out=out)
        term = np.multiply(a2, vel)
        np.add(out, np.multiply(term, vel, out=term), out=out)
        np.add(out, np.multiply(b, forcing, out=term), out=out)
        return dx

    def rk4(
        self, xt: np.ndarray, tau_t: np.ndarray, t: float | np.ndarray, h: float | np.ndarray
    ) -> np.ndarray:
        """One classical RK4 step of the (8, n) state with the (4, n) forces held (``rates``);
        ``h`` and ``t`` may be per robot (n,).  The textbook expression, evaluated in its order
        with one stage buffer: xt + (h/6) (((k1 + 2 k2) + 2 k3) + k4), stages at xt + (h/2) k."""
        with np.errstate(all="ignore"):  # overflow is reported by the caller, as a divergence
            half = 0.5 * h
            k1 = self.rates(xt, tau_t, t)
            stage = np.add(xt, np.multiply(k1, half))
            k2 = self.rates(stage, tau_t, t + half)
            np.add(xt, np.multiply(k2, half, out=stage), out=stage)
            k3 = self.rates(stage, tau_t, t + half)
            np.add(xt, np.multiply(k3, h, out=stage), out=stage)
            k4 = self.rates(stage, tau_t, t + h)
            acc = np.add(k1, np.multiply(k2, 2.0, out=stage), out=stage)
            np.add(acc, np.multiply(k3, 2.0, out=k3), out=acc)
            np.add(acc, k4, out=acc)
            return np.add(xt, np.multiply(acc, h / 6.0, out=acc), out=acc)

    def step(self, x: np.ndarray, tau: np.ndarray, t: float, h: float) -> np.ndarray:
        """One classical RK4 step of length h with tau held; DivergenceError if the new state is
        not finite or leaves ``limits``."""
        nxt = np.ascontiguousarray(self.rk4(np.ascontiguousarray(x.T), np.ascontiguousarray(tau.T), t, h).T)
        check_state(nxt, int(round((t + h) / h)), t + h, self.limits)
        return nxt


def _cos_sin(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.cos(a), np.sin(a)


def check_state(x: np.ndarray, k: int, t: float, limits: StateLimits | None = None) -> None:
    """DivergenceError for the first robot (then field) of the (n, 8) state x at step k that is
    not finite or beyond ``limits``."""
    bad = ~np.isfinite(x)
    if limits is not None:
        with np.errstate(invalid="ignore"):
            bad[:, 0:3] |= np.abs(x[:, 0:3]) > limits.position
            bad[:, 4:7] |= np.abs(x[:, 4:7]) > limits.velocity
    if not bad.any():
        return
    i, f = (int(v) for v in np.argwhere(bad)[0])
    value = float(x[i, f])
    where = ""
    if math.isfinite(value) and limits is not None:
        name, bound = ("limits.position", limits.position) if f < 3 else ("limits.velocity", limits.velocity)
        where = f", beyond {name} = {bound:g} {STATE_UNITS[f]}"
    raise DivergenceError(
        f"diverged: robot {i + 1} at step {k} (t = {t:g} s): {STATE_NAMES[f]} = {value:.6g} {STATE_UNITS[f]}"
        f"{where}; check the plant, the disturbances, the gains and the limits"
    )


def thruster_force(thrust: Sequence[float], servo: Sequence[float]) -> tuple[float, float, float]:
    """The body force (tau_u, tau_v, tau_w) four thrusters produce (eq. 10-11, float64 libm):
    the plant's side of the actuators, with the allocation's sign convention."""
    fu = fv = fw = 0.0
    for i in range(4):
        fx = thrust[i] * math.cos(servo[i])
        fu += SURGE_SIGN[i] * fx
        fv += SWAY_SIGN[i] * fx
        fw += thrust[i] * math.sin(servo[i])
    return fu / math.sqrt(2.0), fv / math.sqrt(2.0), fw
