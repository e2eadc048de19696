"""busr campaign: random configurations, validation probes, failures written and shrunk, Dask, coverage."""

from __future__ import annotations

import json
import shutil

import pytest

from busr.cli.dispatch import main
from busr.errors import ConfigError
from busr.scenario.parse import load_config
from campaign.engine import run_chunk
from campaign.space import MAX_ROBOTS, REFUSE_EVERY, draw, validate
from sil.build import build_numeric
from sil.runner import run_sil

PERTURB = {"inv_sqrt2": 1}  # a one-ulp (one-LSB) change of a constant of B_X: a wrong C build


def test_draws_are_reproducible_and_cover_the_documented_dimensions() -> None:
    draws = [draw(1, i) for i in range(60)]
    assert [d.data for d in draws[:5]] == [draw(1, i).data for i in range(5)]
    assert draws[0].data != draw(2, 0).data
    sizes = {len(d.data["robots"]) for d in draws}
    assert min(sizes) >= 2 and max(sizes) <= MAX_ROBOTS and len(sizes) > 10
    assert {d.controller for d in draws} == {"adrc", "pid"} and {d.actuators for d in draws} == {
        "ideal",
        "limited",
    }
    kinds = {d.numeric if not d.numeric.startswith("q") else "qF" for d in draws}
    assert {"f64", "f32", "fixed", "qF"} <= kinds
    assert any("faults" in d.data for d in draws) and any(
        "servo_rate_deg_s" in d.data["allocation"] for d in draws
    )
    assert {d.data["trajectory"]["type"] for d in draws} == {"line", "helix", "rectangle"}


def test_every_refusal_probe_is_refused_and_every_other_draw_is_valid() -> None:
    for i in range(3 * REFUSE_EVERY):
        d = draw(5, i)
        validate(d)
        if d.refused is not None:
            with pytest.raises(ConfigError, match="no path to the leader"):
                validate(d, d.refused)
    assert sum(draw(5, i).refused is not None for i in range(3 * REFUSE_EVERY)) == 3


def _small_f64(seed: int) -> int:
    return min(
        (i for i in range(80) if draw(seed, i).numeric == "f64"),
        key=lambda i: len(draw(seed, i).data["robots"]),
    )


def test_a_wrong_build_fails_the_campaign_with_a_replayable_and_shrunk_scenario(tmp_path) -> None:
    index = _small_f64(3)
    out = run_chunk(3, [index], max_steps=30, perturb=PERTURB)
    assert out["runs"] == 1 and out["mismatches"] > 0
    (failure,) = out["failures"]
    path = tmp_path / "fail.toml"
    path.write_text(failure["document"], encoding="utf-8")
    text = path.read_text()
    assert "replay: busr sil --config FILE --numeric f64" in text and "first mismatch: step 0" in text
    cfg = load_config(path)
    d = draw(3, index)
    bad = build_numeric("f64", max_neighbours=MAX_ROBOTS - 1, perturb=PERTURB)
    again = run_sil(cfg, "f64", d.controller, d.actuators, build=bad, max_steps=30)
    first = failure["first_mismatch"]
    assert again.first_mismatch is not None
    assert (again.first_mismatch.step, again.first_mismatch.robot, again.first_mismatch.field) == (
        first["step"],
        first["robot"],
        first["field"],
    )
    shrunk = failure["shrunk"]
    assert shrunk["robots"] <= len(d.data["robots"]) and shrunk["first_mismatch"] is not None
    small = tmp_path / "small.toml"
    small.write_text(shrunk["document"], encoding="utf-8")
    assert load_config(small).n == shrunk["robots"]
    # the replay command runs as written (here against the real build, which passes)
    cmd = failure["replay"].replace("FILE", str(path)).split()[1:]
    assert main([*cmd, "--steps", "20", "-q"]) == 0


def test_a_small_campaign_on_a_two_worker_local_cluster(tmp_path) -> None:
    out = tmp_path / "c.json"
    args = ["campaign", "--runs", "6", "--chunk", "3", "--workers", "2", "--max-steps", "25", "--seed", "11",
            "--failures", str(tmp_path / "f"), "--json", str(out), "-q"]  # fmt: skip
    assert main(args) == 0
    r = json.loads(out.read_text())
    assert {"runs", "values_compared", "mismatches", "refused_configs", "coverage"} <= set(r)
    assert r["runs"] == 6 and r["mismatches"] == 0 and r["values_compared"] > 6 * 2 * 36 * 25 * 0.5
    assert r["cluster"] == "LocalCluster, 2 workers"
    assert r["values_compared"] == sum(run_chunk(11, [i], max_steps=25)["values_compared"] for i in range(6))


def test_campaign_coverage_counts_lines_and_branches_of_the_generated_c() -> None:
    assert shutil.which("gcov"), "gcov is missing: apt-get install gcc"
    index = _small_f64(4)
    out = run_chunk(4, [index], max_steps=20, coverage=True)
    from sil.coverage import summary

    cov = summary(out["coverage"])
    assert {"f64/busr_controller.c", "f64/busr_trig.c", "f64/busr_allocation.c"} <= set(cov)
    row = cov["f64/busr_controller.c"]
    assert 0 < row["lines"]["covered"] <= row["lines"]["total"]
    assert 0 < row["branches"]["covered"] < row["branches"]["total"]


def test_campaign_option_errors_are_one_line_exit_2(capsys) -> None:
    assert main(["campaign", "--scheduler", "http://x", "--runs", "1"]) == 2
    assert "scheduler" in capsys.readouterr().err
    assert main(["campaign", "--runs", "0"]) == 2
