"""Closed-loop accuracy on the paper's scenarios (Tables 3, 4 and 5), PID baseline, numeric
backends, limited actuators.  Each scenario runs once per module (module-scoped fixtures)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shipped_runs import shipped_run

from busr.sim.metrics import compute_metrics
from busr.sim.plant import thruster_force

# Table 3 (straight line, VS-C-POV-ADRC), rows robot 1..3, columns X, Y, Z.  The paper prints
# "(m)" but these are mean squares: m^2 (docs/equations.md).
TABLE3 = [[0.0009, 0.0006, 0.0001], [0.0006, 0.0001, 0.0009], [0.0001, 0.0009, 0.0006]]
# Table 4 (spiral), X and Y columns; its Z row (.0001 .0009 .0006) is a copy of Table 3's.
TABLE4_XY = [[0.0353, 0.0155], [0.0089, 0.0092], [0.0140, 0.0735]]
BODY_LENGTH = 0.3  # m: "tracking errors are less than the body length" (section 5.2)


def _run(name, numeric="f64", controller=None, actuators=None):
    r = shipped_run(name, numeric, controller, actuators)  # shared with the other tests of the runs
    return r, compute_metrics(r)


@pytest.fixture(scope="module")
def straight():
    return _run("straight")


@pytest.fixture(scope="module")
def straight_pid():
    return _run("straight", controller="pid")


@pytest.fixture(scope="module")
def straight_f32():
    return _run("straight", "f32")


@pytest.fixture(scope="module")
def straight_fixed():
    return _run("straight", "fixed")


@pytest.fixture(scope="module")
def straight_limited():
    return _run("straight", actuators="limited")


@pytest.fixture(scope="module")
def spiral():
    return _run("spiral")


@pytest.fixture(scope="module")
def spiral_f32():
    return _run("spiral", "f32")


@pytest.fixture(scope="module")
def spiral_fixed():
    return _run("spiral", "fixed")


@pytest.fixture(scope="module")
def rectangle():
    return _run("rectangle")


def _mse_by_hand(r):
    sel = r.t >= r.config.metrics_start - 1e-9
    return np.mean((r.pos[sel] - r.ref[sel]) ** 2, axis=0)


# ----------------------------------------------------------------------------------------
# straight line (section 4.2, Table 3)


def test_straight_reference_is_eq_39_and_22(straight):
    r, _ = straight
    assert r.t.shape == (3000,) and r.pos.shape == (3000, 3, 3)
    k = 500  # t = 10 s: leader at (0.1 t, 0.1 t, -0.05 t) = (1, 1, -0.5)
    assert abs(r.t[k] - 10.0) <= 1e-12
    for i in range(3):
        a = 2 * math.pi * i / 3  # eq. 21, R_vs = 2, gamma0 = 0
        expected = [1.0 + 2 * math.cos(a), 1.0 + 2 * math.sin(a), -0.5]
        assert np.max(np.abs(r.ref[k, i] - expected)) <= 1e-12
    assert r.pos[0].tolist() == [[1.0, 0.0, 1.0], [-3.5, 3.5, 0.0], [3.5, -3.5, -1.0]]


def test_straight_adrc_beats_table_3(straight):
    r, m = straight
    assert m.fault_steps == 0
    mse = np.array(m.mse)
    assert np.allclose(mse, _mse_by_hand(r), rtol=1e-12, atol=0)  # the metric is the MSE over t >= 5 s
    # measured (f64): about 4.3e-5 .. 6.3e-5 m^2 on every robot and axis
    for i in range(3):
        for a in range(3):
            assert mse[i, a] <= TABLE3[i][a], f"robot {i + 1} axis {'XYZ'[a]}: {mse[i, a]:.2e}"
    # the formation holds after 5 s (Figure 13): measured max 0.018 m
    assert m.formation_error_max <= 0.05


def test_straight_ideal_actuators_deliver_the_demand(straight):
    # ideal mode (the paper's simulations): the plant receives exactly the controller's force
    r, m = straight
    assert np.max(np.abs(r.force - r.tau)) <= 1e-9 * (1 + np.max(np.abs(r.tau)))
    assert m.saturated_fraction == 0.0 and m.unallocated_peak == 0.0


def test_straight_pid_is_clearly_worse(straight, straight_pid):
    _, adrc = straight
    r, pid = straight_pid
    assert pid.fault_steps == 0 and r.controller == "pid"
    mean_adrc = float(np.mean(adrc.mse))
    mean_pid = float(np.mean(pid.mse))
    # measured: 5.1e-5 vs 2.1e-2 m^2 (~400x)
    assert mean_pid >= 10 * mean_adrc, (mean_pid, mean_adrc)
    # Figure 13: PID's formation error keeps fluctuating (up to ~0.5 m); measured 0.57 vs 0.018 m
    assert pid.formation_error_max >= 5 * adrc.formation_error_max


@pytest.mark.parametrize("other", ["straight_f32", "straight_fixed"])
def test_straight_other_backends_within_10_percent(straight, other, request):
    _, ref = straight
    r, m = request.getfixturevalue(other)
    assert m.fault_steps == 0
    assert r.fixed_saturations == 0  # no fixed-point op clipped (the q19 range analysis holds)
    mse, mse64 = np.array(m.mse), np.array(ref.mse)
    assert np.all(np.abs(mse - mse64) <= 0.10 * mse64), np.abs(mse - mse64) / mse64
    assert abs(m.formation_error_max - ref.formation_error_max) <= 0.10 * ref.formation_error_max


# ----------------------------------------------------------------------------------------
# spiral (section 4.3, Table 4)


def test_spiral_reference_is_eq_43(spiral):
    r, _ = spiral
    k = 375  # t = 7.5 s: leader at (2 cos(pi/15 t), 2 sin(pi/15 t), -0.05 t) = (0, 2, -0.375)
    expected0 = [2 * math.cos(math.pi / 2) + 2.0, 2 * math.sin(math.pi / 2), -0.375]  # + vertex (2, 0)
    assert np.max(np.abs(r.ref[k, 0] - expected0)) <= 1e-12


def test_spiral_adrc_against_table_4(spiral):
    r, m = spiral
    assert m.fault_steps == 0
    mse = np.array(m.mse)
    assert np.allclose(mse, _mse_by_hand(r), rtol=1e-12, atol=0)
    assert m.formation_error_max <= 0.10  # measured 0.063 m
    # X and Y: beat Table 4.  Measured X/Y: r1 4.5e-4/6.1e-4, r2 6.0e-4/2.6e-4, r3 2.6e-4/4.6e-4
    for i in range(3):
        for a in range(2):
            assert mse[i, a] <= TABLE4_XY[i][a], f"robot {i + 1} axis {'XY'[a]}: {mse[i, a]:.2e}"
    # Z: Table 4 prints .0001 .0009 .0006, a copy of Table 3's Z row (a known erratum: the spiral's
    # heave disturbances are 4x faster than the straight line's).  Measured: r1 2.29e-4,
    # r2 4.26e-4, r3 5.75e-4 m^2.  Robot 1 cannot reach the printed 1e-4: its heave current is
    # sin(2 pi t), and a LESO of bandwidth 30 leaves about 2 omega_d / omega = 40 % of a 6.3 rad/s
    # disturbance (docs/equations.md).  So: robot 1 within 3e-4 (measured + 30 %), robots 2 and 3
    # within the printed row.
    z_bound = [3.0e-4, 0.0009, 0.0006]
    for i in range(3):
        assert mse[i, 2] <= z_bound[i], f"robot {i + 1} axis Z: {mse[i, 2]:.2e}"


@pytest.mark.parametrize("other", ["spiral_f32", "spiral_fixed"])
def test_spiral_other_backends_within_10_percent(spiral, other, request):
    _, ref = spiral
    r, m = request.getfixturevalue(other)
    assert m.fault_steps == 0
    assert r.fixed_saturations == 0
    mse, mse64 = np.array(m.mse), np.array(ref.mse)
    assert np.all(np.abs(mse - mse64) <= 0.10 * mse64), np.abs(mse - mse64) / mse64


# ----------------------------------------------------------------------------------------
# rectangle (section 5, Table 5)


def test_rectangle_table_5_like_stats(rectangle):
    r, m = rectangle
    assert m.fault_steps == 0
    assert m.metrics_start == 70.0
    sel = r.t >= 70.0 - 1e-9
    euclid = np.linalg.norm(r.pos[sel] - r.ref[sel], axis=2)
    # Table 5 (the pool): robot 1 0.0003 / 0.3012 / 0.0829, robot 2 0.0001 / 0.2253 / 0.0412,
    # formation 0.0009 / 0.3560 / 0.0699 (min / max / median, m).  Measured here: robot 1
    # 0.0015 / 0.084 / 0.033, robot 2 0.0007 / 0.075 / 0.030, formation 0.00001 / 0.078 / 0.026.
    assert len(m.tracking_error_stats) == 2
    for i, stats in enumerate(m.tracking_error_stats):
        assert stats["min"] == pytest.approx(float(np.min(euclid[:, i])), abs=1e-15)
        assert stats["max"] == pytest.approx(float(np.max(euclid[:, i])), abs=1e-15)
        assert stats["median"] == pytest.approx(float(np.median(euclid[:, i])), abs=1e-15)
        assert 0.0 <= stats["min"] <= stats["median"] <= stats["max"] < BODY_LENGTH
    d = np.linalg.norm(r.pos[sel, 0] - r.pos[sel, 1], axis=1)
    d_ref = np.linalg.norm(r.ref[sel, 0] - r.ref[sel, 1], axis=1)  # 0.4 m (R_vs = 0.2)
    assert np.allclose(d_ref, 0.4, atol=1e-12)
    fe = np.abs(d - d_ref)
    fs = m.formation_error_stats
    assert fs["max"] == pytest.approx(float(np.max(fe)), abs=1e-15)
    assert fs["median"] == pytest.approx(float(np.median(fe)), abs=1e-15)
    assert 0.0 <= fs["min"] <= fs["median"] <= fs["max"] < BODY_LENGTH
    assert m.formation_error_max == fs["max"]
    # planar: the robots float (z stays 0, no heave current)
    assert np.max(np.abs(r.pos[:, :, 2])) <= 1e-12


# ----------------------------------------------------------------------------------------
# limited actuators (Table 1 limits)


def test_straight_limited_respects_limits(straight_limited):
    r, m = straight_limited
    cfg = r.config
    assert r.actuators == "limited" and m.fault_steps == 0
    assert np.all(r.thrust >= 0.0) and np.all(r.thrust <= cfg.f_max)
    assert np.all(np.abs(r.servo) <= cfg.chi_max)
    # the initial transient asks for far more than 4 x 3.8 N: measured 7.9 % of robot-steps
    # saturated and a peak unallocated force of 1.8 N
    assert 0.0 < m.saturated_fraction < 1.0
    assert m.saturated_fraction == float(np.mean((r.saturation & 0xF) != 0))
    assert m.unallocated_peak > 0.1
    # limited mode also clamps the desired velocity to v_max = 0.5 m/s per axis
    assert np.max(np.abs(r.vel_desired)) <= cfg.v_max


def test_straight_limited_plant_gets_what_the_allocation_reports(straight_limited):
    r, _ = straight_limited
    for k in range(0, r.t.size, 97):
        for i in range(3):
            plant_side = thruster_force(r.thrust[k, i], r.servo[k, i])
            assert np.max(np.abs(np.array(plant_side) - r.force[k, i])) <= 1e-12
            # the controller's B_X F (trig kernels) and the plant's (libm) agree
            assert np.max(np.abs(r.achieved[k, i] - r.force[k, i])) <= 1e-12
    # wherever no thrust was clipped the demand is met; elsewhere it is scaled along itself
    clipped = (r.saturation & 0xF) != 0
    miss = np.linalg.norm(r.tau - r.achieved, axis=2)
    assert np.max(miss[~clipped]) <= 1e-9
    tau, ach = r.tau[clipped], r.achieved[clipped]
    assert tau.shape[0] > 0
    scale = np.sum(tau * ach, axis=1) / np.sum(tau * tau, axis=1)
    assert np.all((scale > 0) & (scale < 1))
    assert np.max(np.linalg.norm(ach - scale[:, None] * tau, axis=1)) <= 1e-9


def test_straight_limited_still_forms(straight_limited):
    # slower to converge (0.5 m/s, 3.8 N) but tracking once formed: measured max 0.026 m after 10 s
    r, _ = straight_limited
    last = r.t >= 20.0
    err = np.linalg.norm(r.pos[last] - r.ref[last], axis=2)
    assert np.max(err) <= 0.05
