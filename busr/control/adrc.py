"""POV-ADRC: one first-order ADRC per surge/sway/heave axis (eq. 25-28)."""

from __future__ import annotations

from busr.numeric.backends import Backend, Value
from busr.numeric.constants import constants
from busr.numeric.record import block


def _bounded(b: Backend, _x: Value) -> Value:
    """Floats: the value saturated at +-adrc_state_limit, ``min(limit, max(-limit, x))`` (NaN
    kept, so the finiteness check still sees it), which makes the state box inductive for a
    static analysis (docs/proof.md); the limit is far beyond any reachable value, so no result
    changes.  Fixed point saturates every op already: the value.  (The underscore: the C names
    the value after the caller's variable.)"""
    if b.kind == "fixed":
        return _x
    k = constants(b)
    return b.min(k.adrc_state_limit, b.max(k.adrc_state_low, _x))


@block
def leso(
    b: Backend, h: Value, l1: Value, l2: Value, b0: Value, z1: Value, z2: Value, y: Value, tau: Value
) -> tuple[Value, Value]:
    """Eq. 26, second-order LESO, one forward-Euler step from t_k to t_k+1, fed the velocity y
    measured at t_k and the force tau applied over [t_k, t_k+1].  l1 = 2 omega, l2 = omega^2.
    Returns the estimates (z1, z2) for t_k+1."""
    e = b.sub(y, z1)
    z1_next = _bounded(b, b.add(z1, b.mul(h, b.add(b.add(z2, b.mul(l1, e)), b.mul(b0, tau)))))
    z2_next = _bounded(b, b.add(z2, b.mul(h, b.mul(l2, e))))
    return z1_next, z2_next


@block
def tracking_differentiator(
    b: Backend, h: Value, speed: Value, x1: Value, target: Value
) -> tuple[Value, Value]:
    """Eq. 25, linear first-order TD: f = -(x1 - target) * speed; x1 += h f.
    Returns (x1, f); f is the feed-forward f_utrans of eq. 27."""
    f = b.neg(b.mul(b.sub(x1, target), speed))
    x1_next = _bounded(b, b.add(x1, b.mul(h, f)))
    return x1_next, f


@block
def state_error_feedback(
    b: Backend, beta: Value, b0: Value, x1: Value, f: Value, z1: Value, z2: Value
) -> Value:
    """Eq. 27-28: tau0 = f + beta (x1 - z1); tau = (tau0 - z2) / b0."""
    tau0 = b.add(f, b.mul(beta, b.sub(x1, z1)))
    return b.div(b.sub(tau0, z2), b0)
