"""What other CAN tools see of busr's output: logs with absolute time stamps and the host's own
frames marked transmitted, clean numbers in the DBC file, helpful errors for missing packages and
missing python-can configuration."""

from __future__ import annotations

import time
from pathlib import Path

import can
import cantools
import pytest
import realtime_noise

from bus.can_bus import config_sources
from busr.cli.dispatch import main
from busr.protocol import spec
from busr.scenario.files import SCENARIO_DIR

COMMANDS = {spec.THRUST.can_id(r) for r in (1, 2, 3)} | {spec.SERVO.can_id(r) for r in (1, 2, 3)}


def _short(tmp_path: Path) -> str:
    text = (SCENARIO_DIR / "straight.toml").read_text()
    p = tmp_path / "short.toml"
    p.write_text(
        text.replace("duration = 60.0", "duration = 0.5").replace(
            "metrics_start = 5.0", "metrics_start = 0.1"
        )
    )
    return str(p)


@pytest.mark.usefixtures("host_compiler")
@pytest.mark.parametrize("suffix", [".blf", ".asc"])
@pytest.mark.parametrize("realtime", [False, True])
def test_logs_carry_absolute_times_and_directions(tmp_path: Path, suffix: str, realtime: bool) -> None:
    log = tmp_path / f"t{suffix}"
    argv = ["bus", "stream", "--config", _short(tmp_path), "--interface", "virtual", "--channel", "log"]
    before = time.time()
    with realtime_noise.During() as during:  # a paced run's stamps are when the frames left
        w0 = realtime_noise.runqueue_wait_s()
        assert main([*argv, "--log", str(log), "--no-compare", *(["--realtime"] if realtime else [])]) == 0
        waited = realtime_noise.runqueue_wait_s() - w0
    reader = (
        can.ASCReader(str(log), relative_timestamp=False) if suffix == ".asc" else can.BLFReader(str(log))
    )
    msgs = list(reader)
    assert len(msgs) == 25 * 6 + 3 * 6  # commands, then the status frames every 100 ms and the last
    assert before - 1 <= msgs[0].timestamp <= time.time() + 1  # today, not 1970
    span = msgs[-1].timestamp - msgs[0].timestamp
    # 25 steps of 20 ms: the schedule, paced or not; a paced step leaves late by at most the
    # machine's worst wake-up while it ran and the time the run waited for a CPU (the pacer
    # catches up: the lateness does not add up); see realtime_noise
    late = during.noise.late_us.max() * 1e-6 + waited + 0.02 if realtime else 0.0
    assert 0.4 <= span <= 0.6 + late, (span, waited, during.noise.describe())
    for m in msgs:
        assert m.is_rx == (m.arbitration_id not in COMMANDS), hex(m.arbitration_id)
    assert sum(not m.is_rx for m in msgs) == 25 * 6


def test_dbc_prints_clean_numbers(tmp_path: Path) -> None:
    out = tmp_path / "p.dbc"
    assert main(["protocol", "dbc", "--out", str(out)]) == 0
    text = out.read_text()
    assert "[0|3.8]" in text and "[-0.5236|0.5236]" in text and "(0.0005,0)" in text
    assert "00000000" not in text and "99999999" not in text and "(1.0,0.0)" not in text
    db = cantools.database.load_file(str(out))
    sig = db.get_message_by_name("THRUST_CMD_1").get_signal_by_name("thrust_1")
    assert (sig.minimum, sig.maximum, sig.scale) == (0, 3.8, 0.0005)


@pytest.mark.parametrize(
    "command", [["stream", "straight", "--interface", "virtual", "--log"], ["monitor", "--log"]]
)
def test_a_log_format_whose_package_is_missing_is_one_line(tmp_path: Path, capsys, command) -> None:
    try:  # asammdf is no dependency of busr: python-can needs it for .mf4
        import asammdf  # noqa: F401
    except ImportError:
        pass
    else:
        pytest.skip("asammdf is installed here")
    path = tmp_path / "x.mf4"
    path.write_bytes(b"")
    assert main(["bus", *command, str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("busr: error: log: "), err
    assert ".mf4" in err[0] and "asammdf" in err[0]  # the format and the package it needs


def test_python_can_configuration_is_named_as_python_can_reads_it(monkeypatch, capsys) -> None:
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(can.util, "CONFIG_FILES", ["/nonexistent/can.conf"])
    assert main(["bus", "estop", "--robot", "1"]) == 2
    err = capsys.readouterr().err
    assert "/nonexistent/can.conf" in err and "CAN_INTERFACE" in err and "can.ini" not in err
    monkeypatch.undo()
    names = config_sources()
    for name in ("~/can.conf", "/etc/can.conf", "~/.canrc", "CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE"):
        assert name in names
