"""The API edge: ``make_inputs``, ``robot_params`` and ``step`` keep the controller's promise (a
fault flag and the safe output for any out-of-range or non-finite input, never NaN out) for
every finite and non-finite value; parameters a backend type cannot hold are refused where
they are made.  Also the plant's divergence check and strict JSON of SIL mismatches."""

from __future__ import annotations

import copy
import json
import math
import tomllib
from functools import cache

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from busr.control.controller import FAULT_INPUT, initial_state, output_values, state_values, step
from busr.errors import ConfigError, DivergenceError
from busr.numeric.backends import make_backend
from busr.scenario.files import scenario_path
from busr.scenario.parse import parse_config
from busr.scenario.robot_params import format_advice, robot_params
from busr.scenario.schema import Config
from busr.sim.plant import Plant, StateLimits
from busr.sim.sensors import make_inputs

BACKENDS = ("f64", "f32", "fixed", "q12")


@cache
def _data() -> dict:
    return tomllib.loads(scenario_path("straight").read_text(encoding="utf-8"))


def straight(**changes: dict) -> Config:
    data = copy.deepcopy(_data())
    for section, values in changes.items():
        data.setdefault(section, {}).update(values)
    return parse_config(data, "straight")


@pytest.mark.parametrize("numeric", BACKENDS)
@pytest.mark.parametrize("yaw", [math.inf, -math.inf, math.nan])
def test_non_finite_yaw_gives_the_safe_output(numeric: str, yaw: float) -> None:
    b = make_backend(numeric)
    p = robot_params(straight(), b, 0, "adrc", "ideal")
    inp = make_inputs(b, [1.0, 0.0, 1.0], yaw, [0.0] * 3, [0.0] * 3, [0.1] * 3, [[3.5, -3.5, -1.0]])
    out, nxt = step(b, p, initial_state(b), inp)
    assert out.fault == FAULT_INPUT
    assert all(b.to_float(v) == 0.0 for v in output_values(out))


ANY_FLOAT = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e300, -1e300, 5e-324, 999.999, 1000.0, 1000.001, 49.99, 50.01]),
)


@pytest.mark.parametrize("numeric", BACKENDS)
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_step_keeps_its_promise_for_every_input(numeric: str, data: st.DataObject) -> None:
    b = make_backend(numeric)
    cfg = straight()
    robot = data.draw(st.integers(0, cfg.n - 1))
    p = robot_params(cfg, b, robot, data.draw(st.sampled_from(["adrc", "pid"])), "limited")
    three = st.lists(ANY_FLOAT, min_size=3, max_size=3)
    args = dict(
        pos=data.draw(three),
        yaw=data.draw(ANY_FLOAT),
        vel=data.draw(three),
        leader_pos=data.draw(three),
        leader_vel=data.draw(three),
        neighbour_pos=[data.draw(three) for _ in cfg.neighbours(robot)],
    )
    inp = make_inputs(b, **args)
    out, nxt = step(b, p, initial_state(b), inp)
    for v in output_values(out) + state_values(nxt):
        assert math.isfinite(b.to_float(v))
    flat = [args["yaw"], *args["pos"], *args["vel"], *args["leader_pos"], *args["leader_vel"]]
    flat += [x for q in args["neighbour_pos"] for x in q]
    if not all(math.isfinite(x) for x in flat):
        assert out.fault == FAULT_INPUT and all(b.to_float(v) == 0.0 for v in output_values(out))


@pytest.mark.parametrize(
    ("numeric", "limits", "named"),
    [
        ("q24", {"position": 1000.0}, "limits.position: 1000 does not fit q24 (|x| < 128)"),
        ("q12", {"yaw": 1e6}, "limits.yaw: 1e+06 does not fit q12"),
        ("q4", {"position": 1e9}, "use f32 or f64 (no fixed-point format holds it)"),
        ("f32", {"position": 1e39}, "limits.position: 1e+39 does not fit f32"),
    ],
)
def test_robot_params_refuses_limits_the_type_cannot_hold(numeric: str, limits: dict, named: str) -> None:
    data = copy.deepcopy(_data())
    data["limits"] = limits
    cfg = parse_config(data, "straight")
    with pytest.raises(ConfigError) as info:
        robot_params(cfg, make_backend(numeric), 0, "adrc", "ideal")
    assert named in str(info.value)


def test_a_saturating_limit_no_longer_lets_inf_pass() -> None:
    """Before: q24 saturated limits.position = 1000 to its largest value, and an infinite position
    (saturated to the same value) passed the input check."""
    cfg = straight()
    b = make_backend("q24")
    with pytest.raises(ConfigError):
        robot_params(cfg, b, 0, "adrc", "ideal")


def test_robot_params_refuses_a_parameter_float32_cannot_hold() -> None:
    cfg = straight(adrc={"k1": 1e39})
    with pytest.raises(ConfigError, match=r"^adrc\.k1: the parameter k1 overflows f32"):
        robot_params(cfg, make_backend("f32"), 0, "adrc", "ideal")
    robot_params(cfg, make_backend("f64"), 0, "adrc", "ideal")  # float64 holds it


@pytest.mark.parametrize(
    ("value", "advice"),
    [
        (1000.0, "q21 or fewer fractional bits"),
        (2632.0, "q19 or fewer fractional bits"),
        (1e9, "f32 or f64 (no fixed-point format holds it)"),
        (1e300, "f32 or f64 (no fixed-point format holds it)"),
        (math.inf, "f32 or f64 (no fixed-point format holds it)"),
    ],
)
def test_format_advice_names_formats_that_exist(value: float, advice: str) -> None:
    assert format_advice(value) == advice


# ---------------------------------------------------------------------------------------- the plant


def _plant(limits: StateLimits | None = None, force: float = 0.0) -> Plant:
    return Plant((-11.4,) * 4, (0.02,) * 4, (2.37,) * 4, lambda t: np.full((2, 4), force), limits)


def test_the_plant_stops_at_the_first_non_finite_state() -> None:
    x = np.zeros((2, 8))
    x[1, 4] = math.inf
    with pytest.raises(DivergenceError, match=r"robot 2 at step 8 \(t = 0\.16 s\): position x = "):
        _plant().step(x, np.zeros((2, 4)), 0.14, 0.02)


def test_the_plant_stops_where_a_robot_leaves_the_limits() -> None:
    p = _plant(StateLimits(position=1000.0, velocity=50.0), force=1e5)
    with pytest.raises(DivergenceError) as info:
        p.step(np.zeros((2, 8)), np.zeros((2, 4)), 0.0, 0.02)
    msg = str(info.value)
    assert msg.startswith("diverged: robot 1 at step 1 (t = 0.02 s): velocity u = ")
    assert "beyond limits.velocity = 50 m/s" in msg


def test_a_healthy_step_is_unchanged_by_the_check() -> None:
    x = np.zeros((2, 8))
    tau = np.ones((2, 4))
    a = _plant().step(x, tau, 0.0, 0.02)
    b = _plant(StateLimits(1000.0, 50.0)).step(x, tau, 0.0, 0.02)
    assert np.array_equal(a, b) and np.all(np.isfinite(a))


# ---------------------------------------------------------------------------------------- SIL JSON


def test_sil_json_writes_a_nan_mismatch_value_as_text() -> None:
    from sil.cli import summarise
    from sil.compare import Mismatch
    from sil.result import RunResult

    m = Mismatch(
        "s", "f32", "adrc", "ideal", 0, 3, "outputs.tau[0]", "0x7fc00000", "0x3f800000", math.nan, 1.0
    )
    r = RunResult("s", "f32", "adrc", "ideal", "batch", 3, 4, 100, 1, 0, 0, 0.1, m)
    text = json.dumps(summarise([r], 0.1), allow_nan=False)
    assert '"c_value": "nan"' in text
