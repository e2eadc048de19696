"""Inter-robot links ([comms]): the link model, eq. 23 over real messages, topology checks."""

from __future__ import annotations

import dataclasses
import math
import tomllib

import numpy as np
import pytest
from shipped_runs import shipped_run

from busr.analysis.comms_sweep import cell_metrics, reference_track, run_many, with_comms
from busr.analysis.delay_margin import full_delay_margin, neighbour_delay_margin
from busr.cli.dispatch import main
from busr.errors import ConfigError
from busr.numeric.backends import make_backend
from busr.scenario.comms import Comms, Phase, link_deliveries, send_steps
from busr.scenario.files import load_scenario, scenario_path, shipped_scenarios
from busr.scenario.parse import parse_config
from busr.sim.metrics import formation_errors
from busr.sim.simulate import simulate

H, STEPS = 0.02, 30000  # a 600 s link for the statistics


def _comms(**kw) -> Comms:
    base = dict(seed=3, period=(0.2,) * 2, phase=(0.0,) * 2, latency=0.0, jitter=0.0, loss=0.0,
                burst_length=None, max_age=3.0, method="position",
                schedule=(Phase(0.0, (((1, 1.0),), ((0, 1.0),))),))  # fmt: skip
    base.update(kw)
    return Comms(**base)


def _fresh_sends(sent: np.ndarray) -> np.ndarray:
    """The send steps of the messages that were received (each new one in use)."""
    return np.unique(sent[sent >= 0])


def test_deliveries_are_reproducible_from_the_seed_and_differ_between_seeds() -> None:
    c = _comms(loss=0.3, jitter=0.3, latency=0.5)
    a, b = link_deliveries(c, 0, 1, H, 3000), link_deliveries(c, 0, 1, H, 3000)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, link_deliveries(dataclasses.replace(c, seed=4), 0, 1, H, 3000))
    assert not np.array_equal(a, link_deliveries(c, 1, 0, H, 3000))  # each link its own stream


def test_independent_loss_rate_and_latency() -> None:
    c = _comms(loss=0.3, latency=0.5)
    sent = link_deliveries(c, 0, 1, H, STEPS)
    sends = send_steps(0.2, 0.0, H, STEPS)
    got = _fresh_sends(sent)
    assert abs(1.0 - len(got) / len(sends) - 0.3) < 0.02
    k = np.arange(STEPS)
    age = (k - sent)[sent >= 0] * H
    assert age.min() == pytest.approx(0.5)  # fixed latency: never fresher than 0.5 s
    first = np.searchsorted(sent, got)  # the step each message was first in use
    assert np.allclose((first - got) * H, 0.5)


def test_gilbert_elliott_loss_rate_and_burst_length() -> None:
    c = _comms(loss=0.3, burst_length=5.0, period=(H, H))
    sent = link_deliveries(c, 0, 1, H, STEPS)
    received = np.zeros(STEPS, dtype=bool)
    received[_fresh_sends(sent)] = True
    lost = ~received[:-1]
    assert abs(lost.mean() - 0.3) < 0.05
    edges = np.flatnonzero(np.diff(np.r_[0, lost.astype(int), 0]))
    bursts = edges[1::2] - edges[::2]
    assert abs(bursts.mean() - 5.0) < 0.6  # independent losses at 30 % would give 1.43


def test_jitter_spreads_latency_within_its_bound() -> None:
    c = _comms(latency=0.2, jitter=0.4, period=(1.0, 1.0))
    sent = link_deliveries(c, 0, 1, H, STEPS)
    got = _fresh_sends(sent)
    delay = (np.searchsorted(sent, got, side="left") - got) * H
    assert delay.min() >= 0.2 - 1e-9 and delay.max() <= 0.6 + H + 1e-9
    assert delay.std() > 0.08


def test_an_outage_and_a_graph_switch_take_the_link_down() -> None:
    two = _comms(schedule=(Phase(0.0, (((1, 1.0),), ((0, 1.0),))), Phase(10.0, ((), ((0, 1.0),)))))
    sent = link_deliveries(two, 0, 1, H, 1000)
    assert sent[499] >= 490 and sent[999] < 500  # after 10 s robot 1 no longer hears robot 2
    from busr.scenario.comms import Outage

    out = _comms(outages=(Outage(5.0, 8.0, 0, None),))
    sent = link_deliveries(out, 0, 1, H, 1000)
    assert sent[399] < 250 and sent[420] >= 400


def _cfg(name: str, comms_toml: str) -> dict:
    doc = tomllib.loads(scenario_path(name).read_text())
    doc.update(tomllib.loads(comms_toml))
    return doc


def test_comms_with_its_defaults_is_bit_identical_to_ideal_links() -> None:
    cfg = parse_config(_cfg("straight", "[comms]\n"))
    for numeric in ("f64", "fixed"):
        a, b = shipped_run("straight", numeric), simulate(cfg, make_backend(numeric))
        for field in ("pos", "thrust", "servo", "vel_desired"):
            assert np.array_equal(getattr(a, field), getattr(b, field))
        assert (a.neighbours_used == 1).all()


def test_batched_runs_give_the_bits_of_single_runs() -> None:
    st = load_scenario("straight")
    cfgs = [st, with_comms(st, latency=0.5, loss=0.3, burst_length=5.0, method="error", seed=1)]
    pos = run_many(cfgs)
    assert np.array_equal(pos[0], shipped_run("straight").pos)
    assert np.array_equal(pos[1], simulate(cfgs[1], make_backend("f64")).pos)


def test_the_naive_method_lags_by_the_delay_and_the_compensated_one_holds_the_formation() -> None:
    """straight, 5 Hz broadcasts, 1 s latency: a message is 1.0 to 1.18 s old (1.09 s on
    average).  Naive (position): in steady state every robot lags its reference by
    a_ij v tau / alpha_i = |v| 1.09 s = 0.164 m (the ring is symmetric, so the triangle shifts
    as a whole).  The discounted error broadcast keeps the formation error max (t >= 10 s)
    within twice the ideal links' and removes the lag."""
    st = load_scenario("straight")
    shipped = load_scenario("straight_delay")
    naive = dataclasses.replace(shipped, comms=dataclasses.replace(shipped.comms, method="position",
                                                                   age_discount=None))  # fmt: skip
    ideal, comp, pos = run_many([st, shipped, naive])
    ref = reference_track(st)
    late = np.arange(st.steps) * st.step >= 10.0
    speed = float(np.linalg.norm(st.trajectory.values["velocity"]))
    lag = np.median(np.linalg.norm(pos - ref, axis=2)[late])
    assert lag == pytest.approx(speed * 1.09, rel=0.08)
    m_ideal, m_comp = cell_metrics(st, ideal, ref), cell_metrics(st, comp, ref)
    assert m_comp["formation_error_max"] <= 2.0 * m_ideal["formation_error_max"]
    assert np.median(np.linalg.norm(comp - ref, axis=2)[late]) < 0.1 * lag


def test_bursty_loss_with_half_a_second_latency() -> None:
    st = load_scenario("straight")
    cfg = with_comms(st, latency=0.5, loss=0.3, burst_length=5.0, method="error", age_discount=1.0)
    naive = with_comms(st, latency=0.5, loss=0.3, burst_length=5.0)
    comp, pos = run_many([cfg, naive])
    ref = reference_track(st)
    assert cell_metrics(st, comp, ref)["formation_error_max"] < 0.08
    assert cell_metrics(st, pos, ref)["formation_error_max"] > 0.08  # the naive method does not


@pytest.mark.parametrize("scenario", ["straight_outage", "pentagon_outage"])
def test_robot_3_deaf_for_10_s_recovers_within_10_s(scenario: str) -> None:
    """Robot 3 hears nobody over [20, 30) s: in `pentagon_outage` it (and robots 4 and 5 behind
    it) then has no path from the leader and the formation error rises; within 10 s of the links
    returning it is back under 0.05 m for good."""
    r = simulate(load_scenario(scenario), make_backend("f64"))
    t = r.t
    deaf = (t >= 21.0) & (t < 30.0)  # its last message aged out 1 s into the outage
    others = np.delete(np.arange(r.pos.shape[1]), 2)
    assert (r.neighbours_used[deaf, 2] == 0).all() and (r.neighbours_used[deaf][:, others] == 1).all()
    assert (r.neighbours_used[t >= 31.0, 2] == 1).all()
    fe = formation_errors(r.pos, r.ref).max(axis=1)
    assert fe[t >= 40.0].max() < 0.05  # back under 0.05 m within 10 s of the links returning
    if scenario == "pentagon_outage":
        assert fe[deaf].max() > 0.055 > fe[(t >= 10.0) & (t < 20.0)].max()


def _refusal(tmp_path, capsys, comms_toml: str) -> str:
    path = tmp_path / "s.toml"
    text = scenario_path("pentagon").read_text() + "\n" + comms_toml
    path.write_text(text)
    assert main(["sim", "--config", str(path), "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err
    return err


def test_a_schedule_that_disconnects_a_robot_is_refused(tmp_path, capsys) -> None:
    outage = "[comms]\n{}[[comms.outages]]\nrobot = 3\nstart = {}\nend = {}\n"
    err = _refusal(tmp_path, capsys, outage.format("", "20.0", "30.0"))
    assert err.startswith("busr: error: comms.schedule: robot 3 has no path from the leader over [20, 30) s")
    err = _refusal(tmp_path, capsys, outage.format("dwell = 5.0\n", "20.0", "30.0"))
    assert err.startswith("busr: error: comms.dwell: robot 3 has no path")
    err = _refusal(tmp_path, capsys, outage.format("dwell = 30.0\n", "0.0", "60.0"))
    assert "robot 3 is never reachable from the leader" in err
    text = scenario_path("pentagon").read_text() + outage.format("dwell = 12.0\n", "20.0", "30.0")
    cfg = parse_config(tomllib.loads(text))
    assert cfg.comms.dwell == 12.0  # jointly reachable over every 12 s window: accepted


@pytest.mark.parametrize(
    "table, message",
    [
        ("loss = 1.0", "comms.loss: must be < 1"),
        ("period = 0.01", "comms.period: robot 1 broadcasts every 0.01 s"),
        ('method = "guess"', "comms.method: expected one of position, error"),
        ("burst_length = 0.5", "comms.burst_length: mean messages per burst must be >= 1"),
        ("latency = -1", "comms.latency: must be >= 0"),
        ("colour = 1", "comms.colour: unknown key"),
    ],
)
def test_bad_comms_keys_are_one_line_errors(table: str, message: str) -> None:
    with pytest.raises(ConfigError, match=f"^{message}"):
        parse_config(_cfg("straight", f"[comms]\n{table}\n"))


def test_a_link_keeps_one_weight_across_graphs() -> None:
    toml = "[comms]\n[[comms.schedule]]\nstart = 10.0\nedges = [[1, 3, 0.5], [2, 1], [3, 2]]\n"
    with pytest.raises(ConfigError, match=r"^comms.schedule\[0\]: robot 1 hears robot 3 with weight 0.5"):
        parse_config(_cfg("straight", toml))


def test_the_comms_examples_stay_out_of_all() -> None:
    examples = {"straight_delay", "straight_lossy", "straight_outage", "pentagon", "pentagon_outage"}
    assert examples.isdisjoint(shipped_scenarios())


def test_delay_margins() -> None:
    # one robot, x' = -a x - b x(t - tau): tau* = arccos(-a / b) / sqrt(b^2 - a^2)
    k1, a, b = 2.0, 1.0, 3.0
    tau = neighbour_delay_margin(np.array([[-b]]), [a + b], k1)
    assert tau == pytest.approx(math.acos(-a / b) / (k1 * math.sqrt(b * b - a * a)), rel=1e-4)
    ring = np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0]])
    # L + Q = 2 I - P: |lambda| = sqrt(7), arg = atan(sqrt(3) / 5)
    expected = (math.pi / 2 - math.atan(math.sqrt(3) / 5)) / (2 * math.sqrt(7))
    assert full_delay_margin(ring, [1, 1, 1], 2.0) == pytest.approx(expected)
    assert neighbour_delay_margin(ring, [1, 1, 1], 2.0) == math.inf  # own term undelayed: rho(M^-1 A) < 1


def test_a_bad_schedule_graph_names_its_entry() -> None:
    toml = "[comms]\n[[comms.schedule]]\nstart = 5.0\nedges = [[1, 1]]\n"
    with pytest.raises(ConfigError, match=r"^comms.schedule\[0\].edges\[0\]: robot 1 cannot hear itself"):
        parse_config(_cfg("straight", toml))
    entry = "[[comms.schedule]]\nstart = {}\nedges = [[1, 3], [2, 1], [3, 2]]\n"
    toml = "[comms]\n" + entry.format(5.0) + entry.format(4.0)
    with pytest.raises(ConfigError, match=r"^comms.schedule\[1\].start: graphs must start in increasing"):
        parse_config(_cfg("straight", toml))


def test_the_sweep_writes_its_json_and_figures_into_a_new_folder(tmp_path) -> None:
    """`busr comms sweep --json F --plot DIR`: DIR is created (its parent exists), one heat map
    per scenario as PNG and PDF, the JSON has the cell's metrics."""
    import json

    out, plots = tmp_path / "sweep.json", tmp_path / "figures"
    argv = ["comms", "sweep", "--scenarios", "straight", "--latencies", "0.5", "--losses", "0.2",
            "--methods", "error", "--json", str(out), "--plot", str(plots), "-q"]  # fmt: skip
    assert main(argv) == 0
    assert sorted(p.name for p in plots.iterdir()) == ["comms_straight.pdf", "comms_straight.png"]
    data = json.loads(out.read_text())
    assert set(data["scenarios"]) == {"straight"}
    assert main([*argv[:-3], "--plot", str(tmp_path / "no" / "such"), "-q"]) == 2
