"""The VS-POP-PID baseline of section 4: a parallel PID on each RG position axis."""

from __future__ import annotations

from busr.numeric.backends import Backend, Value
from busr.numeric.record import block


@block
def pid_axis(
    b: Backend,
    h: Value,
    kp: Value,
    ki: Value,
    kd: Value,
    integral: Value,
    error: Value,
    error_rate: Value,
    integrate: bool | Value,
) -> tuple[Value, Value]:
    """tau = kp e + ki I + kd de/dt, I += h e (frozen while the actuators saturate).

    ``error`` is x_ref - x, ``error_rate`` is the reference velocity minus the measured one.
    Returns (tau, integral)."""
    integral = b.cond(integrate, lambda: b.add(integral, b.mul(h, error)), lambda: integral)
    tau = b.add(b.add(b.mul(kp, error), b.mul(ki, integral)), b.mul(kd, error_rate))
    return tau, integral
