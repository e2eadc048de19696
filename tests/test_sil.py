"""SIL: the generated C against the Python reference, closed loop, as raw bits."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import sil.matrix
import sil.runner
from busr.cli.dispatch import main
from busr.scenario.files import load_scenario, shipped_scenarios
from sil.build import build_numeric, cache_dir
from sil.matrix import ALL_ACTUATORS, ALL_CONTROLLERS, ALL_NUMERICS
from sil.runner import run_sil

pytestmark = pytest.mark.usefixtures("host_compiler")

SHORT = 150  # steps: the first 3 s hold the transients, the saturation and the largest values


@pytest.mark.parametrize("numeric", ALL_NUMERICS)
@pytest.mark.parametrize("scenario", shipped_scenarios())
def test_every_mode_is_bit_exact_over_the_transient(scenario: str, numeric: str) -> None:
    cfg = load_scenario(scenario)
    for controller in ALL_CONTROLLERS:
        for actuators in ALL_ACTUATORS:
            r = run_sil(cfg, numeric, controller, actuators, max_steps=SHORT)
            assert r.mismatches == 0, r.first_mismatch.describe()
            assert r.steps == SHORT
            assert r.values_compared == SHORT * cfg.n * (23 + 17)


@pytest.mark.parametrize("numeric", ALL_NUMERICS)
def test_a_whole_scenario_is_bit_exact(numeric: str) -> None:
    cfg = load_scenario("spiral")
    r = run_sil(cfg, numeric, "adrc", "limited")
    assert (r.steps, r.mismatches) == (cfg.steps, 0)
    assert r.saturated_steps > 0  # the limited allocation really clipped


def test_per_robot_calls_equal_the_batch_call() -> None:
    cfg = load_scenario("straight")
    single = run_sil(cfg, "f32", "pid", "limited", call="single", max_steps=100)
    batch = run_sil(cfg, "f32", "pid", "limited", call="batch", max_steps=100)
    assert single.mismatches == batch.mismatches == 0
    assert single.values_compared == batch.values_compared


@pytest.mark.parametrize("numeric, unit", [("f64", "ulp"), ("f32", "ulp"), ("fixed", "LSB")])
def test_the_harness_fails_on_a_one_ulp_change_in_the_right_field(numeric: str, unit: str) -> None:
    """inv_sqrt2 (eq. 11) only enters B_X F: the achieved force, then the LESO state."""
    bad = build_numeric(numeric, perturb={"inv_sqrt2": 1})
    assert bad.path != build_numeric(numeric).path
    r = run_sil(load_scenario("straight"), numeric, "adrc", "limited", build=bad)
    m = r.first_mismatch
    assert r.mismatches > 0 and m is not None, f"a one-{unit} change went unnoticed"
    assert (m.step, m.robot, m.field) == (0, 0, "outputs.achieved[0]")
    assert m.c_bits != m.python_bits and m.c_value != m.python_value
    assert r.steps == 1  # stopped after the first differing step
    assert "outputs.achieved[0]" in m.describe() and m.c_bits in m.describe()


def test_cli_reports_a_mismatch_and_exits_1(monkeypatch, capsys, tmp_path: Path) -> None:
    bad = build_numeric("f32", perturb={"inv_sqrt2": -1})
    monkeypatch.setattr(sil.runner, "build_numeric", lambda numeric, **_: bad)
    monkeypatch.setattr(sil.matrix, "build_numeric", lambda numeric, **_: bad)
    out = tmp_path / "sil.json"
    args = [
        "sil",
        "--scenario",
        "rectangle",
        "--numeric",
        "f32",
        "--controller",
        "pid",
        "--actuators",
        "limited",
    ]
    assert main([*args, "--jobs", "1", "--json", str(out)]) == 1
    text = capsys.readouterr().out
    # the x and y components both go through inv_sqrt2; which rounds differently first depends on fu, fv
    assert "first mismatch: rectangle f32 pid limited: robot 0, step 0, outputs.achieved[" in text
    report = json.loads(out.read_text())
    assert report["mismatches"] > 0
    assert report["first_mismatch"]["field"] in ("outputs.achieved[0]", "outputs.achieved[1]")


def test_cli_json_counts(tmp_path: Path, capsys) -> None:
    out = tmp_path / "sil.json"
    args = [
        "sil",
        "--scenario",
        "straight",
        "--numeric",
        "fixed",
        "--controller",
        "all",
        "--actuators",
        "ideal",
    ]
    assert main([*args, "--steps", "50", "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["steps"] == 100 and report["mismatches"] == 0
    assert report["values_compared"] == 100 * 3 * 40
    assert [r["controller"] for r in report["runs"]] == ["adrc", "pid"]
    assert "compared 100 steps (300 robot-steps), 12000 values: 0 differed" in capsys.readouterr().out


@pytest.mark.parametrize(
    "args, field",
    [
        (["--scenario", "nope"], "scenario:"),
        (["--numeric", "q3"], "numeric:"),
        (["--controller", "lqr"], "controller:"),
        (["--actuators", "magic"], "actuators:"),
        (["--steps", "0"], "steps:"),
    ],
)
def test_bad_arguments_are_config_errors(capsys, args: list[str], field: str) -> None:
    assert main(["sil", *args]) == 2
    assert capsys.readouterr().err.startswith(f"busr: error: {field}")


def test_builds_are_cached_by_content(monkeypatch, tmp_path: Path) -> None:
    monkeypatch.setenv("BUSR_CACHE", str(tmp_path / "cache"))
    assert cache_dir() == tmp_path / "cache"
    a = build_numeric("q16")
    assert a.path.parent == tmp_path / "cache" / "sil" and a.path.is_file()
    assert build_numeric("q16") is a
    assert sorted(p.name for p in a.path.parent.iterdir()) == [a.path.name]  # no temporary left
