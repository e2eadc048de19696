"""``busr bus stream --realtime``: steps paced at the control period from the monotonic clock,
deadline misses and send-time jitter in the report and the JSON."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from bus.realtime import Pacer
from busr.cli import main
from busr.scenario_files import SCENARIO_DIR

SECONDS = 3.0


def _short(tmp_path: Path, seconds: float = SECONDS) -> str:
    text = (SCENARIO_DIR / "straight.toml").read_text()
    text = text.replace("duration = 60.0", f"duration = {seconds}").replace(
        "metrics_start = 5.0", "metrics_start = 1.0"
    )
    p = tmp_path / "short.toml"
    p.write_text(text)
    return str(p)


@pytest.mark.usefixtures("host_compiler")
def test_a_realtime_stream_takes_the_scenario_time_and_reports_its_jitter(tmp_path: Path, capsys) -> None:
    out = tmp_path / "rt.json"
    argv = ["bus", "stream", "--config", _short(tmp_path), "--interface", "virtual", "--channel", "rt"]
    t0 = time.monotonic()
    assert main([*argv, "--realtime", "--no-compare", "--json", str(out)]) == 0
    wall = time.monotonic() - t0
    steps = round(SECONDS / 0.02)
    assert SECONDS - 0.02 <= wall <= SECONDS * 1.3 + 1.0  # paced, not as fast as possible
    d = json.loads(out.read_text())
    assert d["realtime"] is True and d["period_us"] == 20000 and d["steps"] == steps
    assert set(d["jitter_us"]) == {"p50", "p99", "max"}
    j = d["jitter_us"]
    assert 0 <= j["p50"] <= j["p99"] <= j["max"] < 20000 * steps
    assert j["p50"] < 5000  # the typical step leaves within a few ms of its release
    assert d["deadline_misses"] <= steps // 20
    assert d["frames"]["accepted"] == d["frames"]["commands_sent"] == steps * 6
    text = capsys.readouterr().out
    assert f"Real time: {steps} steps paced every 20 ms" in text and "send-time jitter p50" in text


@pytest.mark.usefixtures("host_compiler")
def test_unpaced_streams_report_no_pacing(tmp_path: Path) -> None:
    out = tmp_path / "fast.json"
    argv = ["bus", "stream", "--config", _short(tmp_path, 1.5), "--interface", "virtual", "--channel", "f"]
    assert main([*argv, "--no-compare", "--json", str(out)]) == 0
    d = json.loads(out.read_text())
    assert d["realtime"] is False and d["deadline_misses"] is None and d["jitter_us"] is None


def test_the_pacer_counts_a_step_a_whole_period_late_as_a_miss() -> None:
    p = Pacer(0.01)
    for k in range(6):
        p.wait(k)
        if k == 3:
            time.sleep(0.025)  # step 3's frames go out 2.5 periods late
        p.sent(k)
    # fixed-rate schedule: step 4 (due 10 ms after step 3) leaves 15 ms late, step 5 catches up
    assert p.deadline_misses == 2
    assert p.lateness_us[3] >= 25000 and 10000 <= p.lateness_us[4] < 20000 and p.lateness_us[5] < 10000
    assert p.jitter_us()["max"] >= 25000
    assert p.report()["steps_paced"] == 6


def test_the_pacer_runs_at_speed() -> None:
    p = Pacer(0.02, speed=4.0)
    t0 = time.monotonic()
    for k in range(21):
        p.wait(k)
        p.sent(k)
    assert 0.1 <= time.monotonic() - t0 < 0.2  # 20 intervals of 5 ms
    assert p.report()["period_us"] == 5000


@pytest.mark.parametrize(
    "extra, field",
    [(["--speed", "2"], "speed"), (["--realtime", "--speed", "0"], "speed")],
)
def test_bad_pacing_options(extra, field, capsys) -> None:
    assert main(["bus", "stream", "straight", "--interface", "virtual", *extra]) == 2
    assert capsys.readouterr().err.startswith(f"busr: error: {field}:")
