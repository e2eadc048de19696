"""The BUSR plant (busr.sim.plant): eq. 3-4 kinematics, eq. 9/19 dynamics, RK4 with the force held."""

from __future__ import annotations

import math

import numpy as np
import pytest

from busr.scenario.schema import TABLE2_A1, TABLE2_A2, TABLE2_B
from busr.sim.plant import Plant, thruster_force


def no_current(n):
    return lambda t: np.zeros((n, 4))


def current(t):
    """A time-varying current (eq. 44-46 style) on one robot: tests the RK4 stage times."""
    w = 2 * math.pi
    return np.array([[3 * math.sin(w * t / 3 + 0.2), 2 * math.sin(w * t / 1.5), math.sin(w * t), 0.1]])


def hand_derivative(x, tau, omega):
    """eq. 3-4 and eq. 19, written out for one robot: x = (x, y, z, theta, u, v, w, r)."""
    _, _, _, th, u, v, w, r = x
    a1, a2, b = TABLE2_A1, TABLE2_A2, TABLE2_B
    return np.array(
        [
            math.cos(th) * u - math.sin(th) * v,
            math.sin(th) * u + math.cos(th) * v,
            w,
            r,
            a1[0] * u + a2[0] * u * u + b[0] * (tau[0] + omega[0]),
            a1[1] * v + a2[1] * v * v + b[1] * (tau[1] + omega[1]),
            a1[2] * w + a2[2] * w * w + b[2] * (tau[2] + omega[2]),
            a1[3] * r + a2[3] * r * r + b[3] * (tau[3] + omega[3]),
        ]
    )


def reference_solution(x0, tau, t0, h, substeps=400):
    """An independent fine integration (own RK4 on hand_derivative, h / 400)."""
    x = np.array(x0, dtype=float)
    dt = h / substeps
    for k in range(substeps):
        t = t0 + k * dt
        k1 = hand_derivative(x, tau, current(t)[0])
        k2 = hand_derivative(x + dt / 2 * k1, tau, current(t + dt / 2)[0])
        k3 = hand_derivative(x + dt / 2 * k2, tau, current(t + dt / 2)[0])
        k4 = hand_derivative(x + dt * k3, tau, current(t + dt)[0])
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


X0 = [1.0, -2.0, 0.5, 0.7, 0.3, -0.2, 0.1, 0.4]
TAU = [1.5, -0.8, 0.6, 0.05]


def test_derivative_matches_eq_3_4_and_19():
    p = Plant(TABLE2_A1, TABLE2_A2, TABLE2_B, current)
    got = p.derivative(np.array([X0]), np.array([TAU]), 0.37)[0]
    expected = hand_derivative(X0, TAU, current(0.37)[0])
    assert np.max(np.abs(got - expected)) <= 1e-14


def test_rk4_step_agrees_with_fine_integration():
    p = Plant(TABLE2_A1, TABLE2_A2, TABLE2_B, current)
    h = 0.02
    got = p.step(np.array([X0]), np.array([TAU]), 0.3, h)[0]
    ref = reference_solution(X0, TAU, 0.3, h)
    # RK4 local error ~ (lambda h)^5 / 120 |state| with lambda = 11.4/s: about 2e-6 at h = 0.02
    assert np.max(np.abs(got - ref)) <= 5e-6


def test_rk4_local_error_is_fifth_order():
    # halving h must divide the one-step error by ~2**5 = 32 (Euler: 4, midpoint/Heun: 8), which
    # also fails if the disturbance is not evaluated at the stage times t, t + h/2, t + h
    p = Plant(TABLE2_A1, TABLE2_A2, TABLE2_B, current)
    errors = []
    for h in (0.02, 0.01):
        got = p.step(np.array([X0]), np.array([TAU]), 0.3, h)[0]
        errors.append(np.max(np.abs(got - reference_solution(X0, TAU, 0.3, h))))
    ratio = errors[0] / errors[1]
    assert 24.0 <= ratio <= 40.0, ratio


@pytest.mark.parametrize(("tau_u", "tau_v", "tau_w"), [(2.0, -1.0, 0.5), (-3.0, 0.7, -1.8)])
def test_steady_state_under_constant_force(tau_u, tau_v, tau_w):
    """tau constant, no current: u -> the stable root of a1 u + a2 u^2 + b tau = 0 (eq. 9), the
    position grows linearly along J(theta) (u, v, w), the yaw stays where it was (tau_r = 0)."""
    theta0 = 0.3
    p = Plant(TABLE2_A1, TABLE2_A2, TABLE2_B, no_current(1))
    x = np.array([[0.5, -1.0, 2.0, theta0, 0.0, 0.0, 0.0, 0.0]])
    tau = np.array([[tau_u, tau_v, tau_w, 0.0]])
    h = 0.02
    snapshots = {}
    for k in range(250):  # 5 s; time constant 1 / 11.4 s
        if k in (150, 250 - 1):
            snapshots[k] = x.copy()
        x = p.step(x, tau, k * h, h)
    # the quadratic formula by hand: a2 u^2 + a1 u + b tau = 0, root with the minus sign
    # (u ~ -b tau / a1, the stable one: a1 + 2 a2 u < 0); the other root is ~ -a1/a2 ~ 580 m/s
    u_ss = []
    for axis, t in enumerate((tau_u, tau_v, tau_w)):
        a1, a2, b = TABLE2_A1[axis], TABLE2_A2[axis], TABLE2_B[axis]
        root = (-a1 - math.sqrt(a1 * a1 - 4 * a2 * b * t)) / (2 * a2)
        assert abs(a1 * root + a2 * root * root + b * t) <= 1e-12
        assert a1 + 2 * a2 * root < 0
        u_ss.append(root)
    assert abs(u_ss[0] - 2.3742 * tau_u / 11.4387) <= 0.01 * abs(u_ss[0])  # near the linear value
    for axis in range(3):
        assert abs(x[0, 4 + axis] - u_ss[axis]) <= 1e-10
    # yaw: r stays exactly 0 (r' = a1 r + a2 r^2 + b (0 + 0)), so theta is exactly theta0
    assert x[0, 3] == theta0 and x[0, 7] == 0.0
    # linear growth over the last 2 s (steps 150..249): J(theta0) (u, v, w) * 1.98 s
    c, s = math.cos(theta0), math.sin(theta0)
    dt = (249 - 150) * h
    d = snapshots[249][0, 0:3] - snapshots[150][0, 0:3]
    expected = [(c * u_ss[0] - s * u_ss[1]) * dt, (s * u_ss[0] + c * u_ss[1]) * dt, u_ss[2] * dt]
    assert np.max(np.abs(d - expected)) <= 1e-9


def test_robots_are_independent():
    # vectorised over robots: each row evolves as if alone
    omega2 = lambda t: np.vstack([current(t), 0.5 * current(t)])  # noqa: E731
    p2 = Plant(TABLE2_A1, TABLE2_A2, TABLE2_B, omega2)
    x = np.array([X0, [0.0, 0.0, -1.0, -2.0, 0.0, 0.1, 0.0, 0.0]])
    tau = np.array([TAU, [0.2, 0.0, -0.4, 0.0]])
    both = p2.step(x, tau, 1.0, 0.02)
    alone = Plant(TABLE2_A1, TABLE2_A2, TABLE2_B, current).step(x[:1], tau[:1], 1.0, 0.02)
    assert np.array_equal(both[0], alone[0])
    assert not np.array_equal(both[0], both[1])


def test_thruster_force_by_hand():
    # eq. 10-11 with the heave sign of eq. 12/14
    f = [1.0, 2.0, 3.0, 4.0]
    chi = [0.1, -0.2, 0.3, -0.4]
    c = [math.cos(x) for x in chi]
    s = [math.sin(x) for x in chi]
    fu = (-f[0] * c[0] + f[1] * c[1] + f[2] * c[2] - f[3] * c[3]) / math.sqrt(2.0)
    fv = (-f[0] * c[0] - f[1] * c[1] + f[2] * c[2] + f[3] * c[3]) / math.sqrt(2.0)
    fw = f[0] * s[0] + f[1] * s[1] + f[2] * s[2] + f[3] * s[3]
    got = thruster_force(f, chi)
    assert all(abs(x - y) <= 1e-15 for x, y in zip(got, (fu, fv, fw), strict=True))
    # pure surge: thrusters 2 and 3 push forward, 1 and 4 back: (F2 + F3 - F1 - F4) / sqrt 2
    assert thruster_force([0.0, 1.0, 1.0, 0.0], [0.0] * 4) == pytest.approx(
        (math.sqrt(2.0), 0.0, 0.0), abs=1e-15
    )
    # all servos up by 30 deg: heave = sum F sin 30 = 2 N for 1 N each, no horizontal force
    got = thruster_force([1.0] * 4, [math.pi / 6] * 4)
    assert abs(got[0]) <= 1e-15 and abs(got[1]) <= 1e-15 and abs(got[2] - 2.0) <= 1e-15
