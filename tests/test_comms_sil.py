"""SIL with real links: the C with message inputs against the reference, closed loop, raw bits."""

from __future__ import annotations

import json

import pytest

from busr.cli.dispatch import main
from busr.scenario.files import load_scenario, scenario_path
from sil.matrix import ALL_NUMERICS
from sil.runner import run_sil

pytestmark = pytest.mark.usefixtures("host_compiler")


@pytest.mark.parametrize("numeric", ALL_NUMERICS)
def test_delay_loss_and_switching_are_bit_exact(numeric: str) -> None:
    """straight_lossy: latency, jitter, bursty loss, two graph switches and an outage."""
    cfg = load_scenario("straight_lossy")
    r = run_sil(cfg, numeric, "adrc", "limited")
    assert (r.steps, r.mismatches, r.fault_steps) == (cfg.steps, 0, 0), r.first_mismatch
    assert r.values_compared == cfg.steps * cfg.n * (23 + 17)


def test_the_robot_by_robot_path_sees_the_same_messages() -> None:
    cfg = load_scenario("pentagon_outage")
    r = run_sil(cfg, "f32", "adrc", "ideal", path="scalar", max_steps=1100)  # into the outage
    assert (r.steps, r.mismatches) == (1100, 0), r.first_mismatch


def test_busr_sil_config_with_comms(tmp_path, capsys) -> None:
    out = tmp_path / "sil.json"
    args = ["sil", "--config", str(scenario_path("straight_delay")), "--numeric", "fixed", "--controller",
            "adrc", "--actuators", "ideal", "--json", str(out), "-q"]  # fmt: skip
    assert main(args) == 0
    report = json.loads(out.read_text())
    assert report["mismatches"] == 0 and report["steps"] == 3000
