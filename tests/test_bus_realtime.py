"""``busr bus stream --realtime``: steps paced at the control period from the monotonic clock,
deadline misses and send-time jitter in the report and the JSON."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
import realtime_noise
from realtime_noise import Noise, pacing_problems, skip_unless_real_time

from bus import realtime
from bus.realtime import Pacer
from busr.cli.dispatch import main
from busr.scenario.files import SCENARIO_DIR

SECONDS = 3.0
PERIOD_US = 20000


def _short(tmp_path: Path, seconds: float = SECONDS) -> str:
    text = (SCENARIO_DIR / "straight.toml").read_text()
    text = text.replace("duration = 60.0", f"duration = {seconds}").replace(
        "metrics_start = 5.0", "metrics_start = 1.0"
    )
    p = tmp_path / "short.toml"
    p.write_text(text)
    return str(p)


def _paced_stream(tmp_path: Path, seconds: float) -> tuple[dict, Noise, float, float]:
    """A ``--realtime`` stream of ``seconds``: its JSON, the machine's wake-up noise right before
    and during it, its wall time and how long it waited for a CPU; skipped when the machine
    cannot hold 20 ms real time."""
    out = tmp_path / "rt.json"
    config = _short(tmp_path, seconds)
    argv = ["bus", "stream", "--config", config, "--interface", "virtual", "--channel", "rt"]
    before = realtime_noise.measure()
    skip_unless_real_time(before, PERIOD_US)
    with realtime_noise.During() as during:
        t0, w0 = time.monotonic(), realtime_noise.runqueue_wait_s()
        assert main([*argv, "--realtime", "--no-compare", "--json", str(out)]) == 0
        wall, waited = time.monotonic() - t0, realtime_noise.runqueue_wait_s() - w0
    noise = before + during.noise
    skip_unless_real_time(noise, PERIOD_US)
    realtime_noise.skip_if_starved(waited, seconds)
    return json.loads(out.read_text()), noise, wall, waited


@pytest.mark.usefixtures("host_compiler")
def test_a_realtime_stream_takes_the_scenario_time_and_reports_its_jitter(tmp_path: Path, capsys) -> None:
    d, noise, wall, waited = _paced_stream(tmp_path, SECONDS)
    steps = round(SECONDS / 0.02)
    assert wall >= SECONDS - 0.02  # paced, not as fast as possible
    assert d["realtime"] is True and d["period_us"] == PERIOD_US and d["steps"] == steps
    assert set(d["jitter_us"]) == {"p50", "p99", "max"}
    # as punctual as the machine wakes a process, no deadline missed, no drift (realtime_noise)
    assert pacing_problems(d, steps, noise, waited) == []
    assert d["frames"]["accepted"] == d["frames"]["commands_sent"] == steps * 6
    text = capsys.readouterr().out
    assert f"Real time: {steps} steps paced every 20 ms" in text and "send-time jitter p50" in text


def _a_period_late(self: Pacer, k: int) -> None:
    _ORIGINAL_WAIT(self, k + 1)  # off by one: sleeps until the next step's release


def _relative_sleeps(self: Pacer, k: int) -> None:
    if self.t0 is None:
        self.t0 = realtime.time.monotonic() - k * self.interval_s
    realtime.time.sleep(self.interval_s)  # a period after the last step's work: the schedule drifts


_ORIGINAL_WAIT = Pacer.wait


@pytest.mark.usefixtures("host_compiler")
@pytest.mark.parametrize("broken", [_a_period_late, _relative_sleeps], ids=["a-period-late", "drifting"])
def test_the_realtime_checks_fail_a_broken_pacer(tmp_path: Path, monkeypatch, broken) -> None:
    monkeypatch.setattr(Pacer, "wait", broken)
    d, noise, _, waited = _paced_stream(tmp_path, 1.5)
    assert pacing_problems(d, 75, noise, waited), d


@pytest.mark.usefixtures("host_compiler")
def test_unpaced_streams_report_no_pacing(tmp_path: Path) -> None:
    out = tmp_path / "fast.json"
    argv = ["bus", "stream", "--config", _short(tmp_path, 1.5), "--interface", "virtual", "--channel", "f"]
    assert main([*argv, "--no-compare", "--json", str(out)]) == 0
    d = json.loads(out.read_text())
    assert d["realtime"] is False and d["deadline_misses"] is None and d["jitter_us"] is None


class _Clock:
    """A monotonic clock that moves only when slept on (and 1 us per reading, so busy waits end):
    the pacer's schedule arithmetic without the machine's load."""

    def __init__(self) -> None:
        self.now = 1000.0

    def monotonic(self) -> float:
        self.now += 1e-6
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += seconds


@pytest.fixture
def clock(monkeypatch) -> _Clock:
    c = _Clock()
    monkeypatch.setattr(realtime, "time", c)
    return c


def test_the_pacer_counts_a_step_a_whole_period_late_as_a_miss(clock: _Clock) -> None:
    p = Pacer(0.01)
    for k in range(6):
        p.wait(k)
        if k == 3:
            clock.sleep(0.025)  # step 3's frames go out 2.5 periods late
        p.sent(k)
    # fixed-rate schedule: step 4 (due 10 ms after step 3) leaves 15 ms late, step 5 catches up
    assert p.deadline_misses == 2
    assert p.lateness_us[3] >= 25000 and 10000 <= p.lateness_us[4] < 20000 and p.lateness_us[5] < 10000
    assert p.jitter_us()["max"] >= 25000
    assert p.report()["steps_paced"] == 6


def test_the_pacer_runs_at_speed(clock: _Clock) -> None:
    p = Pacer(0.02, speed=4.0)
    t0 = clock.monotonic()
    for k in range(21):
        p.wait(k)
        p.sent(k)
        assert abs(p.lateness_us[k]) < 100  # released on the 5 ms schedule
    assert 0.1 <= clock.monotonic() - t0 < 0.2  # 20 intervals of 5 ms
    assert p.report()["period_us"] == 5000


def test_the_pacer_never_releases_early_on_the_real_clock() -> None:
    p = Pacer(0.02, speed=4.0)
    t0 = time.monotonic()
    for k in range(21):
        p.wait(k)
        assert time.monotonic() >= p.release(k)
        p.sent(k)
    assert time.monotonic() - t0 >= 0.1  # 20 intervals of 5 ms at least, whatever the load


@pytest.mark.parametrize(
    "extra, field",
    [(["--speed", "2"], "speed"), (["--realtime", "--speed", "0"], "speed")],
)
def test_bad_pacing_options(extra, field, capsys) -> None:
    assert main(["bus", "stream", "straight", "--interface", "virtual", *extra]) == 2
    assert capsys.readouterr().err.startswith(f"busr: error: {field}:")


@pytest.mark.parametrize(
    "broken", [None, _a_period_late, _relative_sleeps], ids=["correct", "a-period-late", "drifting"]
)
def test_the_realtime_checks_on_a_fake_clock(clock: _Clock, monkeypatch, broken) -> None:
    """The verdict of the realtime checks without the machine: 150 steps of 1 ms of work each on
    a quiet machine (wake-ups 0.1 ms late): the pacer passes, a broken one does not."""
    if broken is not None:
        monkeypatch.setattr(Pacer, "wait", broken)
    p = Pacer(0.02)
    for k in range(150):
        clock.sleep(0.001)  # the step's frames
        p.wait(k)
        p.sent(k)
    problems = pacing_problems(p.report(), 150, Noise(np.full(100, 100.0)))
    assert (problems == []) == (broken is None), problems
