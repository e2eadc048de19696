"""`busr sim` as a user runs it: the report, the JSON, the figure, the config errors."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from busr.cli.dispatch import main
from busr.scenario.files import scenario_path

# Table 3 of the paper: MSE (m^2) per robot (rows) along X_I, Y_I, Z_I
TABLE3 = [[0.0009, 0.0006, 0.0001], [0.0006, 0.0001, 0.0009], [0.0001, 0.0009, 0.0006]]


@pytest.fixture(scope="module")
def straight_json(tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("sim") / "out.json"
    assert main(["sim", "straight", "--json", str(out)]) == 0
    return json.loads(out.read_text())


def test_json_has_the_documented_fields(straight_json: dict) -> None:
    for key in (
        "scenario",
        "controller",
        "numeric",
        "actuators",
        "mse",
        "formation_error_rms",
        "formation_error_max",
        "saturated_fraction",
    ):
        assert key in straight_json
    assert (
        straight_json["scenario"],
        straight_json["controller"],
        straight_json["numeric"],
        straight_json["actuators"],
    ) == ("straight", "adrc", "f64", "ideal")
    assert len(straight_json["mse"]) == 3 and all(len(row) == 3 for row in straight_json["mse"])
    assert straight_json["steps"] == 3000


def test_straight_beats_table3(straight_json: dict) -> None:
    for i in range(3):
        for a in range(3):
            assert straight_json["mse"][i][a] <= TABLE3[i][a], (i, a)
    assert straight_json["formation_error_max"] <= 0.05
    assert straight_json["saturated_fraction"] == 0.0  # ideal actuators never saturate


def test_report_prints_tables(capsys) -> None:
    assert main(["sim", "rectangle"]) == 0
    out = capsys.readouterr().out
    assert "Mean square tracking error over t >= 70 s (m^2)" in out
    assert "robot 2 Euclidean trajectory" in out and "formation distance error" in out
    assert "min       max    median" in out


def test_limited_mode_reports_saturation(capsys, tmp_path: Path) -> None:
    out_json = tmp_path / "lim.json"
    assert main(["sim", "straight", "--actuators", "limited", "--json", str(out_json)]) == 0
    out = capsys.readouterr().out
    assert "a thruster saturated in" in out and "peak unallocated force" in out
    d = json.loads(out_json.read_text())
    assert 0.0 < d["saturated_fraction"] < 1.0
    assert d["unallocated_peak"] > 0.0
    # under the speed limit the robots converge only after metrics_start, and the report says so
    assert d["transient_in_metrics"] and 7.0 < d["settling_time"] < 9.0 and d["metrics_start"] == 5.0
    assert f"Note: still converging until t = {d['settling_time']:g} s, after metrics_start = 5 s" in out


def test_settling_time_is_when_the_error_stays_in_its_band() -> None:
    """Band: 2 x the peak over the run's last quarter, at least 1 cm."""
    import numpy as np

    from busr.sim.metrics import settled_from

    t = np.arange(100) * 0.1
    e = np.full(100, 0.004)  # steady 4 mm: the band is the 1 cm floor
    e[:30] = np.linspace(1.0, 0.02, 30)  # the transient: above 1 cm up to t = 2.9 s
    e[52] = 0.011  # one late excursion above the band
    assert settled_from(t, e) == pytest.approx(5.3, abs=1e-12)
    e[52] = 0.009
    assert settled_from(t, e) == pytest.approx(3.0, abs=1e-12)
    assert settled_from(t, np.full(100, 0.5)) == 0.0  # band 1.0 m: never out of it


def test_plot_writes_every_figure_as_png_and_pdf(tmp_path: Path, capsys) -> None:
    from busr.cli.plot import FIGURES

    out = tmp_path / "figs"
    assert main(["sim", "straight", "--plot", str(out)]) == 0
    assert "also running VS-POP-PID (pid)" in capsys.readouterr().err  # no silent second run
    expected = sorted(f"{n}.{e}" for n in FIGURES for e in ("pdf", "png"))
    assert sorted(p.name for p in out.iterdir()) == expected
    for name in FIGURES:
        png = (out / f"{name}.png").read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 50_000, name
        assert (out / f"{name}.pdf").read_bytes()[:5] == b"%PDF-", name


def test_plot_options_are_checked_before_running(tmp_path: Path, capsys) -> None:
    assert main(["sim", "straight", "--plot", str(tmp_path / "fig.png")]) == 2
    assert "plot: " in capsys.readouterr().err and not (tmp_path / "fig.png").exists()
    assert main(["sim", "straight", "--window", "0", "10"]) == 2
    assert "window: only with --plot" in capsys.readouterr().err
    assert main(["sim", "straight", "--plot", str(tmp_path / "f"), "--window", "10", "5"]) == 2
    assert "window: need 0 <= T0 < T1" in capsys.readouterr().err


def _config_with(tmp_path: Path, old: str, new: str) -> str:
    text = scenario_path("straight").read_text()
    assert old in text
    p = tmp_path / "c.toml"
    p.write_text(text.replace(old, new))
    return str(p)


@pytest.mark.parametrize(
    ("old", "new", "field"),
    [
        ("beta = 10.0", "beta = 10.0\nbogus = 1", "adrc.bogus: unknown key"),
        ("bandwidth = 30.0", "bandwidth = -30.0", "adrc.bandwidth: must be > 0"),
        ("step = 0.02", "step = 0", "simulation.step: must be > 0"),
        ("leader = [1.0, 1.0, 1.0]", "leader = [1.0, 0.0, 0.0]\n[graph.x]", "graph.x: unknown key"),
        ("adjacency = [[0, 0, 1],", "adjacency = [[0, 0, 1, 0],", "graph.adjacency: expected 3 rows of 3"),
    ],
)
def test_config_errors_are_one_line_exit_2(tmp_path: Path, capsys, old: str, new: str, field) -> None:
    cfg = _config_with(tmp_path, old, new)
    assert main(["sim", "--config", cfg]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("busr: error: ")
    if field:
        assert field in err


def test_unreachable_robot_is_named(tmp_path: Path, capsys) -> None:
    cfg = _config_with(tmp_path, "leader = [1.0, 1.0, 1.0]", "leader = [0.0, 0.0, 0.0]")
    assert main(["sim", "--config", cfg]) == 2
    assert "graph: robot 1 has no path to the leader" in capsys.readouterr().err


def test_too_narrow_fixed_format_names_the_fix(tmp_path: Path, capsys) -> None:
    cfg = _config_with(tmp_path, "[pid]", "[limits]\nposition = 100.0\nvelocity = 100.0\n\n[pid]")
    assert main(["sim", "--config", cfg, "--numeric", "q23"]) == 2
    err = capsys.readouterr().err
    assert "numeric: q23" in err and "too narrow" in err and "use q19" in err


def test_input_limit_that_does_not_fit_the_format(capsys) -> None:
    assert main(["sim", "straight", "--numeric", "q24"]) == 2
    assert "limits.position: 1000 does not fit q24" in capsys.readouterr().err


def test_console_script_runs() -> None:
    exe = shutil.which("busr")
    cmd = [exe] if exe else [sys.executable, "-m", "busr.cli"]
    r = subprocess.run([*cmd, "sim", "nosuch"], capture_output=True, text=True)
    assert r.returncode == 2
    assert "scenario: unknown scenario 'nosuch'" in r.stderr
    assert "Traceback" not in r.stderr
