"""busr sim and busr sil through the batch backend: the same bits as robot by robot."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from busr.cli.dispatch import main
from busr.control.controller import initial_state, safe_outputs, step
from busr.numeric.backends import Fixed, make_backend
from busr.numeric.batch import make_batch
from busr.numeric.lanes import stack
from busr.scenario.files import EXAMPLES, load_scenario, shipped_scenarios
from busr.scenario.parse import parse_config
from busr.scenario.robot_params import robot_params
from busr.scenario.swarm import ring_config, ring_data
from busr.sim.plant import thruster_force
from busr.sim.simulate import simulate
from busr.sim.world import World, thruster_forces
from sil.build import build_numeric
from sil.fleet import CLanes, FleetRun, run_fleet
from sil.layout import uint_dtype
from sil.runner import run_sil

FIELDS = (
    "pos",
    "yaw",
    "ref",
    "vel_desired",
    "tau",
    "achieved",
    "force",
    "thrust",
    "servo",
    "saturation",
    "fault",
)
SHORT = 150


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


@pytest.mark.parametrize("scenario", shipped_scenarios())
@pytest.mark.parametrize("numeric", ["f64", "f32", "fixed"])
def test_busr_sim_batch_and_scalar_paths_give_the_same_bits(scenario: str, numeric: str) -> None:
    cfg = load_scenario(scenario)
    cfg = replace(cfg, duration=SHORT * cfg.step)
    for controller, actuators in (("adrc", "ideal"), ("adrc", "limited"), ("pid", "limited")):
        a = simulate(cfg, make_backend(numeric), controller, actuators, path="scalar")
        b = simulate(cfg, make_backend(numeric), controller, actuators, path="batch")
        bad = [f for f in FIELDS if not _same_bits(getattr(a, f), getattr(b, f))]
        assert not bad, f"{scenario} {numeric} {controller} {actuators}: {bad} differ"
        assert a.fixed_saturations == b.fixed_saturations


def test_injected_faults_reach_both_paths_and_the_c_alike() -> None:
    data = ring_data(6, duration=6.0)
    data["faults"] = [
        {"step": 3, "robot": 2, "input": "pos[0]", "value": math.nan},
        {"step": 4, "robot": 3, "input": "yaw", "value": math.inf},
        {"step": 5, "robot": 1, "input": "leader_vel[2]", "value": -1e9},
        {"step": 6, "robot": 4, "input": "neighbour_pos[1][2]", "value": 5000.0},
    ]
    cfg = parse_config(data, "faults")
    cfg = replace(cfg, duration=20 * cfg.step)
    a = simulate(cfg, make_backend("f32"), path="scalar")
    b = simulate(cfg, make_backend("f32"), path="batch")
    assert all(_same_bits(getattr(a, f), getattr(b, f)) for f in FIELDS)
    faulted = {(int(k), int(i)) for k, i in zip(*np.nonzero(b.fault), strict=True)}
    assert {(3, 1), (4, 2), (5, 0), (6, 3)} <= faulted
    r = run_sil(cfg, "f32", "adrc", "limited")
    assert r.mismatches == 0 and r.fault_steps >= 4


def test_a_saturating_fixed_run_counts_the_same_clips_in_both_paths() -> None:
    cfg = load_scenario("straight")
    cfg = replace(cfg, duration=60 * cfg.step, pos_limit=60.0, vel_limit=10.0)
    a_b, b_b = Fixed(24), Fixed(24)
    simulate(cfg, a_b, "adrc", "ideal", path="scalar")
    simulate(cfg, b_b, "adrc", "ideal", path="batch")
    assert a_b.saturations > 0
    assert (b_b.saturations, b_b.first_saturation) == (a_b.saturations, a_b.first_saturation)


def test_the_plant_forces_are_libm_cos_and_sin_robot_by_robot() -> None:
    rng = np.random.default_rng(0)
    thrust, servo = rng.uniform(0, 4, (5000, 4)), rng.uniform(-4, 4, (5000, 4))
    got = thruster_forces(thrust, servo)
    want = np.array([thruster_force(t, s) for t, s in zip(thrust, servo, strict=True)])
    assert got.tobytes() == want.tobytes()


def test_a_fleet_of_runs_gives_each_run_its_own_results() -> None:
    """Runs of several scenarios, controllers and actuator modes stepped together report what each
    would alone (values, faults, saturated steps)."""
    build = build_numeric("f64")
    runs = [
        FleetRun(load_scenario(s), c, a, 80 + 10 * k)
        for k, (s, c, a) in enumerate(
            [
                ("straight", "adrc", "limited"),
                ("spiral", "pid", "ideal"),
                ("rectangle", "adrc", "ideal"),
                ("straight", "pid", "limited"),
            ]
        )
    ]
    together = [o.result for o in run_fleet(runs, "f64", build)]
    for r, t in zip(runs, together, strict=True):
        alone = run_sil(
            r.cfg, "f64", r.controller, r.actuators, max_steps=r.max_steps, path="scalar", build=build
        )
        assert t.mismatches == 0
        assert (t.steps, t.values_compared, t.fault_steps, t.saturated_steps) == (
            alone.steps,
            alone.values_compared,
            alone.fault_steps,
            alone.saturated_steps,
        )


def test_swarm1000_is_shipped_as_an_example_and_runs(tmp_path) -> None:
    assert "swarm1000" in EXAMPLES and "swarm1000" not in shipped_scenarios()
    cfg = load_scenario("swarm1000")
    assert cfg.n == 1000 and all(len(row) == 2 for row in cfg.hears) and cfg.steps * cfg.n <= 10**7
    assert cfg.trajectory.type == "line"
    short = replace(cfg, duration=10 * cfg.step, metrics_start=0.0)
    r = simulate(short, make_backend("f64"))
    assert r.pos.shape == (10, 1000, 3) and not r.fault.any()


def test_busr_sim_json_of_a_large_ring_has_the_metrics(tmp_path) -> None:
    from busr.scenario.swarm import to_toml

    path = tmp_path / "ring80.toml"
    path.write_text(to_toml(ring_data(80, duration=6.0)), encoding="utf-8")
    out = tmp_path / "r.json"
    assert main(["sim", "--config", str(path), "--json", str(out), "-q"]) == 0
    d = json.loads(out.read_text())
    assert len(d["mse"]) == 80 and d["formation_error_max"] > 0
    assert max(max(row) for row in d["mse"]) < 0.05


def test_ring_config_parses_edges_like_an_adjacency() -> None:
    cfg = ring_config(5, duration=6.0)
    dense = ring_data(5, duration=6.0)
    adj = [[0.0] * 5 for _ in range(5)]
    for i, j in dense["graph"].pop("edges"):
        adj[i - 1][j - 1] = 1.0
    dense["graph"]["adjacency"] = adj
    assert parse_config(dense, "dense").hears == cfg.hears


@pytest.mark.parametrize("numeric", ["f64", "f32", "fixed"])
def test_the_fleet_comparison_finds_one_flipped_bit_in_any_field_and_lane(numeric: str) -> None:
    """The C comparison of the reference's columns with the structs counts exactly the scalars
    that differ, per lane, for a single bit anywhere in any compared field (lowest and highest
    bit of its last scalar); the reference's uniform values (scalars) reach every lane."""
    cfg = load_scenario("straight")
    b = make_backend(numeric)
    bb = make_batch(b, cfg.n)
    c = CLanes(build_numeric(numeric), [robot_params(cfg, b, i, "adrc", "limited") for i in range(cfg.n)], 2)
    zeros = safe_outputs(bb, 0), initial_state(bb)  # what the zeroed C structs hold
    assert not c.differences(*zeros).any()
    last = cfg.n - 1
    for arr in (c.outputs, c.state):
        for name in arr.dtype.names:
            col = np.ascontiguousarray(arr[name]).reshape(cfg.n, -1)
            raw = col.view(np.uint8).reshape(cfg.n, col.shape[1], -1)
            for bit in (0, 8 * raw.shape[2] - 1):
                raw[last, -1, bit // 8] ^= np.uint8(1 << (bit % 8))
                arr[name] = col.reshape(arr[name].shape)
                assert c.differences(*zeros).tolist() == [0] * last + [1], (name, bit)
                raw[last, -1, bit // 8] ^= np.uint8(1 << (bit % 8))
                arr[name] = col.reshape(arr[name].shape)
                assert not c.differences(*zeros).any()


@pytest.mark.parametrize("numeric", ["f64", "f32", "fixed"])
def test_the_fleet_writes_every_input_lane_and_compares_per_lane_values(numeric: str) -> None:
    """Inputs go into the C structs raw (every scalar, per lane, strided or not); per-lane
    reference values compare equal to the structs they were written from, and one flipped bit
    in one lane's reference value is one difference in that lane."""
    cfg = load_scenario("straight")
    b = make_backend(numeric)
    bb = make_batch(b, cfg.n)
    world = World([cfg], limits=False)
    params = [robot_params(cfg, b, i, "adrc", "limited") for i in range(cfg.n)]
    c = CLanes(build_numeric(numeric), params, world.k_slots)
    m = world.measurements(0)
    m.pos = m.pos + np.arange(cfg.n)[:, None] * 0.125  # distinct lanes
    inp = world.batch_inputs(bb, m)
    c.put_inputs(inp)
    raw = uint_dtype(b)
    want = np.stack([bb.bits(v) for v in inp.pos], axis=1).astype(raw)
    assert np.array_equal(c.inputs["pos"].view(raw), want)
    for j in range(world.k_slots):
        assert c.inputs["neighbour_valid"][:, j].tolist() == np.asarray(inp.neighbour_valid[j]).tolist()
    with bb.quiet():
        out, state = step(bb, stack(bb, params), initial_state(bb), inp)
    c.put_reference(out, state)
    c.outputs[:], c.state[:] = c.py_outputs, c.py_state
    assert not c.differences(out, state).any()
    bits = np.asarray(bb.bits(out.thrust[2])).copy()
    bits[1] ^= 1
    out.thrust[2] = bb.from_bits(bits)
    assert c.differences(out, state).tolist() == [0, 1] + [0] * (cfg.n - 2)
    beyond = np.asarray(out.fault, dtype=np.int64) + 2**32  # the same low 32 bits, not an int32
    assert c.differences(replace(out, fault=beyond), state).tolist() == [1, 2] + [1] * (cfg.n - 2)
    if numeric == "f32":  # a float64 lane array where the build has float: a type leak, refused
        with pytest.raises(TypeError, match="busr_outputs.tau.0. is float32, the value is float64"):
            c.differences(replace(out, tau=[np.zeros(cfg.n)] * 3), state)
