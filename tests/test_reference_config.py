"""Scenario configuration (busr.scenario.schema): every error is a ConfigError whose message starts with
the dotted name of the field at fault.  Also busr.analysis.ranges.check_fixed_limits."""

from __future__ import annotations

import copy
import math
import tomllib

import pytest

from busr.analysis.ranges import check_fixed_limits
from busr.errors import ConfigError
from busr.numeric.backends import make_backend
from busr.scenario.files import load_scenario, scenario_path, shipped_scenarios
from busr.scenario.parse import load_config, parse_config


def base() -> dict:
    return tomllib.loads(scenario_path("straight").read_text())


def expect_error(data: dict, field: str) -> str:
    with pytest.raises(ConfigError) as info:
        parse_config(data)
    msg = str(info.value)
    assert msg.startswith(field + ":"), msg
    return msg


def setting(path: str, value):
    """A mutation that sets data[a][b]... = value (path 'a.b' or 'robots.0.position')."""

    def apply(data):
        keys = path.split(".")
        d = data
        for k in keys[:-1]:
            d = d[int(k)] if isinstance(d, list) else d.setdefault(k, {})
        last = keys[-1]
        if isinstance(d, list):
            d[int(last)] = value
        else:
            d[last] = value
        return data

    return apply


def deleting(path: str):
    def apply(data):
        keys = path.split(".")
        d = data
        for k in keys[:-1]:
            d = d[int(k)] if isinstance(d, list) else d[k]
        del d[keys[-1]]
        return data

    return apply


# ----------------------------------------------------------------------------------------
# valid configurations


@pytest.mark.parametrize("name", ["straight", "spiral", "rectangle"])
def test_shipped_scenarios_load(name):
    assert name in shipped_scenarios()
    cfg = load_scenario(name)
    assert cfg.name == name
    assert cfg.step == 0.02


def test_straight_values_and_defaults():
    cfg = parse_config(base())
    assert cfg.n == 3 and cfg.steps == 3000 and cfg.metrics_start == 5.0
    assert cfg.controller == "adrc" and cfg.actuators == "ideal"
    assert cfg.adrc == {
        "k1": (2.0,) * 3,
        "td_speed": (10.0,) * 3,
        "bandwidth": (30.0,) * 3,
        "b0": (2.37,) * 3,
        "beta": (10.0,) * 3,
    }
    assert cfg.neighbours(0) == [2] and cfg.neighbours(1) == [0] and cfg.neighbours(2) == [1]
    # Table 1 defaults: 3.8 N, 30 deg, 0.5 m/s; Table 2 hydrodynamics
    assert cfg.f_max == 3.8 and cfg.chi_max == math.radians(30.0) and cfg.v_max == 0.5
    assert cfg.f_x_base is None
    assert cfg.plant_a1 == (-11.4387, -11.4506, -11.5714, -0.583)
    assert cfg.plant_a2 == (0.0196, 0.0199, 0.0204, 0.001557)
    assert cfg.plant_b == (2.3742, 2.3742, 2.4272, 4.7619)
    assert cfg.robots[0].disturbance["u"][0].amplitude == 3.0
    assert cfg.robots[0].disturbance["u"][0].period == 12.0  # 3 sin(pi/6 t), eq. 40


def test_gain_lists_and_disturbance_lists():
    data = base()
    data["adrc"]["beta"] = [10.0, 8.0, 6.0]
    data["robots"][0]["disturbance"]["v"] = [
        {"amplitude": 2.0, "period": 6.0},
        {"amplitude": 0.5, "period": 1.0, "phase": 1.0, "offset": 0.3},
    ]
    cfg = parse_config(data)
    assert cfg.adrc["beta"] == (10.0, 8.0, 6.0)
    terms = cfg.robots[0].disturbance["v"]
    assert len(terms) == 2 and terms[1].offset == 0.3
    # amplitude * sin(2 pi t / period + phase) + offset
    assert abs(terms[1].at(0.25) - (0.5 * math.sin(2 * math.pi * 0.25 + 1.0) + 0.3)) <= 1e-15


# ----------------------------------------------------------------------------------------
# every error names its field

UNKNOWN_KEYS = [
    (setting("bogus", 1), "bogus"),
    (setting("simulation.bogus", 1), "simulation.bogus"),
    (setting("formation.bogus", 1), "formation.bogus"),
    (setting("graph.bogus", 1), "graph.bogus"),
    (setting("trajectory.radius", 1.0), "trajectory.radius"),  # not a key of type = "line"
    (setting("adrc.omega", 30.0), "adrc.omega"),
    (setting("pid.kf", 1.0), "pid.kf"),
    (setting("allocation.bogus", 1), "allocation.bogus"),
    (setting("limits.bogus", 1), "limits.bogus"),
    (setting("plant.a3", [0.0] * 4), "plant.a3"),
    (setting("robots.1.bogus", 1), "robots[1].bogus"),
    (setting("robots.0.disturbance.r", {"amplitude": 1.0, "period": 1.0}), "robots[0].disturbance.r"),
    (
        setting("robots.2.disturbance.u", {"amplitude": 1.0, "period": 4.0, "freq": 1.0}),
        "robots[2].disturbance.u[0].freq",
    ),
]


@pytest.mark.parametrize(("mutate", "field"), UNKNOWN_KEYS, ids=[f for _, f in UNKNOWN_KEYS])
def test_unknown_key_at_any_level(mutate, field):
    msg = expect_error(mutate(base()), field)
    assert "unknown key" in msg


VALUE_ERRORS = [
    # simulation
    (setting("simulation.step", 0.0), "simulation.step"),
    (setting("simulation.step", -0.02), "simulation.step"),
    (setting("simulation.step", "fast"), "simulation.step"),
    (setting("simulation.step", math.nan), "simulation.step"),
    (deleting("simulation.step"), "simulation.step"),
    (setting("simulation.duration", 0.0), "simulation.duration"),
    (setting("simulation.duration", 0.01), "simulation.duration"),  # shorter than one step
    (setting("simulation.metrics_start", 60.0), "simulation.metrics_start"),
    (setting("simulation.metrics_start", -1.0), "simulation.metrics_start"),
    (setting("simulation.controller", "lqr"), "simulation.controller"),
    (setting("simulation.actuators", "real"), "simulation.actuators"),
    (deleting("simulation"), "simulation"),
    # robots: n >= 2
    (lambda d: {**d, "robots": d["robots"][:1]}, "robots"),
    (lambda d: {**d, "robots": []}, "robots"),
    (setting("robots", {"position": [0.0, 0.0, 0.0]}), "robots"),
    (setting("robots.0.position", [1.0, 0.0]), "robots[0].position"),
    (setting("robots.1.position", [2000.0, 0.0, 0.0]), "robots[1].position"),  # beyond limits.position
    (
        setting("robots.0.disturbance.u", {"amplitude": 1.0, "period": 0.0}),
        "robots[0].disturbance.u[0].period",
    ),
    (setting("robots.0.disturbance.u", {"period": 3.0}), "robots[0].disturbance.u[0].amplitude"),
    (setting("robots.0.disturbance.v", [3.0]), "robots[0].disturbance.v[0]"),
    # formation
    (setting("formation.radius", 0.0), "formation.radius"),
    (setting("formation.radius", -2.0), "formation.radius"),
    # graph
    (setting("graph.adjacency", [[0, 0, 1], [1, 0, 0]]), "graph.adjacency"),  # 2 rows for 3 robots
    (setting("graph.adjacency", [[0, 0], [1, 0], [0, 1]]), "graph.adjacency"),  # rows of 2
    (setting("graph.adjacency", "ring"), "graph.adjacency"),
    (setting("graph.adjacency", [[1, 0, 1], [1, 0, 0], [0, 1, 0]]), "graph.adjacency"),  # diagonal
    (setting("graph.adjacency", [[0, 0, -1], [1, 0, 0], [0, 1, 0]]), "graph.adjacency"),  # negative
    (setting("graph.adjacency", [[0, 0, math.inf], [1, 0, 0], [0, 1, 0]]), "graph.adjacency"),
    (setting("graph.adjacency", [[0, 0, "a"], [1, 0, 0], [0, 1, 0]]), "graph.adjacency"),
    (setting("graph.leader", [1.0, 1.0]), "graph.leader"),
    (setting("graph.leader", [1.0, -1.0, 1.0]), "graph.leader"),
    # adrc: every gain and bandwidth > 0 (Theorem 1)
    (setting("adrc.k1", 0.0), "adrc.k1"),
    (setting("adrc.td_speed", -10.0), "adrc.td_speed"),
    (setting("adrc.bandwidth", 0.0), "adrc.bandwidth"),
    (setting("adrc.bandwidth", [30.0, -30.0, 30.0]), "adrc.bandwidth"),
    (setting("adrc.b0", [2.37, 0.0, 2.37]), "adrc.b0"),
    (setting("adrc.beta", -10.0), "adrc.beta"),
    (setting("adrc.beta", [10.0, 10.0]), "adrc.beta"),
    (deleting("adrc.beta"), "adrc.beta"),
    (deleting("adrc"), "adrc"),
    # pid
    (setting("pid.kp", 0.0), "pid.kp"),
    (setting("pid.ki", -4.0), "pid.ki"),
    (setting("pid.kd", -1.0), "pid.kd"),
    # trajectory
    (setting("trajectory.type", "circle"), "trajectory.type"),
    (setting("trajectory.velocity", [0.1, 0.1]), "trajectory.velocity"),
    (
        lambda d: {**d, "trajectory": {"type": "helix", "radius": 0.0, "period": 30.0}},
        "trajectory.radius",
    ),
    (
        lambda d: {**d, "trajectory": {"type": "rectangle", "side": 0.9, "period": -1.0}},
        "trajectory.period",
    ),
    # allocation and limits
    (setting("allocation.f_max", 0.0), "allocation.f_max"),
    (setting("allocation.chi_max_deg", 0.0), "allocation.chi_max_deg"),
    (setting("allocation.chi_max_deg", 90.0), "allocation.chi_max_deg"),
    (setting("allocation.f_x_base", -1.0), "allocation.f_x_base"),
    (setting("allocation.f_x_base", "big"), "allocation.f_x_base"),
    (setting("allocation.f_x_min", -0.1), "allocation.f_x_min"),
    (setting("limits.v_max", 0.0), "limits.v_max"),
    (setting("limits.position", -1.0), "limits.position"),
    (setting("limits.velocity", 0.0), "limits.velocity"),
    (setting("limits.yaw", 3.0), "limits.yaw"),  # yaw arrives in [-pi, pi): the limit must be >= pi
    # plant
    (setting("plant.b", [2.3742, 2.3742, 0.0, 4.7619]), "plant.b"),
    (setting("plant.a1", [-11.4, -11.4, -11.5]), "plant.a1"),
]


@pytest.mark.parametrize(
    ("mutate", "field"), VALUE_ERRORS, ids=[f"{i}-{f}" for i, (_, f) in enumerate(VALUE_ERRORS)]
)
def test_value_error_names_the_field(mutate, field):
    expect_error(mutate(copy.deepcopy(base())), field)


def test_robot_without_path_to_leader():
    data = base()
    data["graph"]["adjacency"] = [[0, 0, 0], [0, 0, 0], [0, 0, 0]]
    data["graph"]["leader"] = [1.0, 1.0, 0.0]
    msg = expect_error(data, "graph")
    assert "robot 3" in msg and "leader" in msg
    # the same robot reached through a neighbour is fine: 3 hears 2
    data["graph"]["adjacency"] = [[0, 0, 0], [0, 0, 0], [0, 1, 0]]
    assert parse_config(data).n == 3
    # but not if the edge points the other way (2 hears 3)
    data["graph"]["adjacency"] = [[0, 0, 0], [0, 0, 1], [0, 0, 0]]
    assert "robot 3" in expect_error(data, "graph")


def test_no_leader_at_all():
    data = base()
    data["graph"]["leader"] = [0.0, 0.0, 0.0]
    msg = expect_error(data, "graph")
    assert "robot 1" in msg


# ----------------------------------------------------------------------------------------
# files


def test_load_config_reads_a_file(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(scenario_path("straight").read_text())
    cfg = load_config(path)
    assert cfg.name == "straight" and cfg.source == str(path)


def test_unreadable_file(tmp_path):
    missing = tmp_path / "nope.toml"
    with pytest.raises(ConfigError) as info:
        load_config(missing)
    msg = str(info.value)
    assert msg.startswith("config:") and "cannot read" in msg and "nope.toml" in msg
    with pytest.raises(ConfigError) as info:
        load_config(tmp_path)  # a directory
    assert str(info.value).startswith("config:")


def test_invalid_toml(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("[simulation\nstep = 0.02\n")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    msg = str(info.value)
    assert msg.startswith("config:") and "broken.toml" in msg and "not valid TOML" in msg


def test_invalid_value_in_file_names_the_field(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(scenario_path("spiral").read_text().replace("beta = 10.0", "beta = 0.0"))
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert str(info.value).startswith("adrc.beta:")


def test_unknown_shipped_scenario():
    with pytest.raises(ConfigError) as info:
        load_scenario("zigzag")
    assert str(info.value).startswith("scenario:")


# ----------------------------------------------------------------------------------------
# fixed-point formats vs the input limits (busr.analysis.ranges)


def test_check_fixed_limits_default_format_fits():
    cfg = load_scenario("straight")  # limits: 1000 m, 50 m/s
    check_fixed_limits(cfg, make_backend("fixed"))  # q19: |x| < 4096
    check_fixed_limits(cfg, make_backend("q21"))  # |x| < 1024
    check_fixed_limits(cfg, make_backend("f64"))  # floats: nothing to check
    check_fixed_limits(cfg, make_backend("f32"))


def test_check_fixed_limits_too_narrow_position():
    cfg = load_scenario("straight")
    with pytest.raises(ConfigError) as info:
        check_fixed_limits(cfg, make_backend("q22"))  # |x| < 512 < 1000 m
    msg = str(info.value)
    assert msg.startswith("limits.position:") and "q22" in msg


def test_check_fixed_limits_too_narrow_velocity():
    data = base()
    data["limits"] = {"position": 10.0}
    for r in data["robots"]:
        r["position"] = [0.0, 0.0, 0.0]
    cfg = parse_config(data)
    check_fixed_limits(cfg, make_backend("q25"))  # |x| < 64: 10 m and 50 m/s fit
    with pytest.raises(ConfigError) as info:
        check_fixed_limits(cfg, make_backend("q26"))  # |x| < 32 < 50 m/s
    assert str(info.value).startswith("limits.velocity:")
