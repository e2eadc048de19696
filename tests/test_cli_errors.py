"""The cases of issue 11 one by one, as a user meets them: each is one line on stderr and exit
code 2 (1 for a run that diverges), no traceback, nothing half-written; and a bad output path
costs a second, not a run."""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from busr.cli.dispatch import main
from busr.scenario.files import scenario_path

STRAIGHT = scenario_path("straight").read_text(encoding="utf-8")


def config(tmp_path: Path, *edits: tuple[str, str], name: str = "c.toml") -> str:
    text = STRAIGHT
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new, 1)
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return str(p)


def one_error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith("busr")
    return lines[0]


# ---------------------------------------------------------------------------------------- configs

CONFIG_CASES = [
    # (edit of straight.toml, text the error names)
    (("duration = 60.0", "duration = 5.01"), "simulation.metrics_start: no sample in the metrics window"),
    (("step = 0.02 ", "step = 4 "), "simulation.step: RK4"),
    (("step = 0.02 ", "step = 60.0 "), "simulation.metrics_start"),  # step = duration: one sample, at t = 0
    (("step = 0.02 ", "step = 1e-300 "), "simulation.step: duration / step"),
    (("duration = 60.0", "duration = 1e300"), "simulation.step: duration / step"),
    (("[[robots]]", "[plant]\na2 = [50, 50, 50, 50]\n\n[[robots]]"), "plant.a2: the surge coefficient 50"),
    (("radius = 2.0 ", "radius = 1e300 "), "formation.radius"),
    (("start = [0.0, 0.0, 0.0]", "start = [5000.0, 0.0, 0.0]"), "trajectory: the formation reaches x = 5000"),
    (("velocity = [0.1, 0.1, -0.05]", "velocity = [20.0, 0.1, -0.05]"), "beyond limits.position"),
    (("adjacency = [[0, 0, 1],", "adjacency = [[0, 0, true],"), "graph.adjacency: the weight"),
    (("[pid]", "[limits]\nyaw = 3.0\n\n[pid]"), "limits.yaw"),
]


@pytest.mark.parametrize(
    ("edit", "named"), CONFIG_CASES, ids=[n.split(":")[0] + "-" + e[1][:18] for e, n in CONFIG_CASES]
)
def test_config_that_cannot_work_is_one_line_exit_2(tmp_path, capsys, edit, named) -> None:
    t0 = time.process_time()  # CPU seconds: a loaded machine stretches the wall clock, not these
    assert main(["sim", "--config", config(tmp_path, edit)]) == 2
    assert named in one_error_line(capsys)
    assert time.process_time() - t0 < 1.0  # refused before the run (a run takes seconds of CPU)


def test_config_not_utf8(tmp_path, capsys) -> None:
    p = tmp_path / "latin1.toml"
    p.write_bytes(STRAIGHT.replace("# Section", "# Caf\xe9 section").encode("latin-1"))
    assert main(["sim", "--config", str(p)]) == 2
    line = one_error_line(capsys)
    assert "config: latin1.toml is not UTF-8 text (byte 0xe9 at offset" in line and "save it as UTF-8" in line


def test_a_byte_order_mark_is_fine(tmp_path) -> None:
    p = tmp_path / "bom.toml"
    p.write_bytes(b"\xef\xbb\xbf" + STRAIGHT.replace("duration = 60.0", "duration = 5.5").encode())
    assert main(["sim", "--config", str(p)]) == 0


def test_a_long_run_needs_force(tmp_path, capsys) -> None:
    cfg = config(tmp_path, ("step = 0.02 ", "step = 1e-5 "))  # 6e6 steps x 3 robots
    for argv in (["sim", "--config", cfg], ["sil", "--config", cfg], ["bus", "stream", "--config", cfg]):
        assert main(argv) == 2
        line = one_error_line(capsys)
        assert (
            "18000000 robot-steps" not in line
            and "robot-steps, more than 1e+07" in line
            and "--force" in line
        )


def test_a_diverging_run_is_exit_1_and_writes_no_json(tmp_path, capsys) -> None:
    cfg = config(tmp_path, ("amplitude = 3.0, period = 12.0 }", "amplitude = 1e300, period = 12.0 }"))
    out = tmp_path / "m.json"
    assert main(["sim", "--config", cfg, "--json", str(out)]) == 1
    line = one_error_line(capsys)
    assert line.startswith("busr: error: diverged: robot 1 at step 1 (t = 0.02 s)")
    assert not out.exists()


def test_a_diverging_bus_stream_is_exit_1(tmp_path, capsys) -> None:
    cfg = config(tmp_path, ("amplitude = 3.0, period = 12.0 }", "amplitude = 1e300, period = 12.0 }"))
    argv = ["bus", "stream", "--config", cfg, "--interface", "virtual", "--channel", "busr-diverge"]
    assert main([*argv, "--receiver", "python", "--no-compare", "-q"]) == 1
    assert one_error_line(capsys).startswith("busr: error: diverged: robot 1 at step 1")


def test_plant_divergence_beyond_the_limits_names_robot_step_and_value(tmp_path, capsys) -> None:
    cfg = config(tmp_path, ("disturbance.w = { amplitude = 3.0, period = 12.0 }",
                            "disturbance.w = { amplitude = 0.0, period = 1.0, offset = 1e5 }"))  # fmt: skip
    assert main(["sim", "--config", cfg]) == 1
    line = one_error_line(capsys)
    assert "diverged: robot 2 at step 1" in line and "velocity w" in line and "limits.velocity = 50" in line


def test_fixed_point_advice_names_only_formats_that_exist(tmp_path, capsys) -> None:
    cfg = config(
        tmp_path,
        ("b0 = 2.37 ", "b0 = 1e-12 "),  # asks for 1e13 N: saturates every Q format
        ("step = 0.02 ", 'step = 0.02\nactuators = "limited" '),
        ("duration = 60.0", "duration = 6.0"),
    )
    assert main(["sim", "--config", cfg, "--numeric", "fixed"]) == 2
    line = one_error_line(capsys)
    assert "numeric: q19" in line and "use f32 or f64 (no fixed-point format holds it)" in line
    assert "q-" not in line


def test_json_never_holds_nan(tmp_path) -> None:
    out = tmp_path / "m.json"
    cfg = config(tmp_path, ("duration = 60.0", "duration = 6.0"))
    assert main(["sim", "--config", cfg, "--json", str(out)]) == 0
    json.loads(out.read_text(), parse_constant=lambda c: pytest.fail(f"JSON holds {c}"))


# ---------------------------------------------------------------------------------------- output paths


def test_missing_json_folder_fails_in_under_a_second_before_the_run(capsys) -> None:
    t0 = time.process_time()
    assert main(["sim", "straight", "--json", "/nonexistent/x.json"]) == 2
    assert time.process_time() - t0 < 1.0
    assert one_error_line(capsys) == (
        "busr: error: json: folder /nonexistent does not exist; create it or give another file name"
    )


def test_console_script_fails_in_under_a_second_on_a_missing_json_folder() -> None:
    """The whole process (start-up, every command's parser, the check): under a second of CPU.
    CPU, not wall time, so that a machine shared with other jobs does not decide."""
    script = Path(sys.executable).parent / "busr"  # the console script of this environment
    cmd = [str(script)] if script.is_file() else [sys.executable, "-m", "busr.cli"]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    r = subprocess.run(
        [*cmd, "sim", "straight", "--json", "/nonexistent/x.json"], capture_output=True, text=True
    )
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    assert r.returncode == 2 and len(r.stderr.splitlines()) == 1 and "Traceback" not in r.stderr
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    assert cpu < 1.0, f"{cpu:.2f} s of CPU"


def test_a_command_loads_only_its_own_libraries() -> None:
    """``busr sim`` builds only its own parser: python-can, jinja2, cffi and Dask stay unloaded
    (they are what made every start-up slow)."""
    probe = (
        "import sys\n"
        "from busr.cli import main\n"
        "code = main(['sim', 'straight', '--json', '/nonexistent/x.json'])\n"
        "heavy = sorted({m.split('.')[0] for m in sys.modules} & {'can', 'jinja2', 'cffi', 'dask'})\n"
        "print(code, ','.join(heavy) or '-')\n"
    )
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    assert r.stdout.split() == ["2", "-"], r.stdout + r.stderr


@pytest.mark.parametrize(
    "argv",
    [
        ["sim", "straight", "--plot", "/nonexistent/fig.png"],
        ["sim", "straight", "--plot", "afile/figures"],
        ["sim", "straight", "--plot", "/nonexistent/figures"],
        ["codegen", "--target", "host", "--numeric", "f64", "--out", "missing/parent/gen"],
        ["sil", "--scenario", "straight", "--json", "/nonexistent/x.json"],
        ["bus", "stream", "straight", "--interface", "virtual", "--json", "/nonexistent/x.json"],
        ["bus", "stream", "straight", "--interface", "virtual", "--log", "/nonexistent/x.blf"],
        ["pil", "--target", "jetson", "--numeric", "f64", "--json", "/nonexistent/x.json"],
        ["firmware", "build", "--target", "jetson", "--numeric", "f64", "--out", "afile"],
        ["codegen", "--target", "host", "--numeric", "f64", "--out", "afile"],
        ["protocol", "c", "--out", "afile"],
        ["protocol", "dbc", "--out", "adir"],
        ["protocol", "dbc", "--out", "-"],
    ],
)
def test_bad_output_path_is_one_line_exit_2_before_any_work(argv, tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("x")
    (tmp_path / "adir").mkdir()
    t0 = time.process_time()
    assert main(argv) == 2
    one_error_line(capsys)
    assert time.process_time() - t0 < 1.0


def test_json_dash_is_stdout_and_the_report_moves_to_stderr(tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    cfg = config(tmp_path, ("duration = 60.0", "duration = 6.0"))
    assert main(["sim", "--config", cfg, "--json", "-"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)["steps"] == 300
    assert "Mean square tracking error" in captured.err
    assert not (tmp_path / "-").exists()


# ---------------------------------------------------------------------------------------- logs


def _blf(tmp_path: Path) -> bytes:
    p = tmp_path / "good.blf"
    w = can.Logger(str(p))
    for k in range(4):
        m = can.Message(arbitration_id=0x101, data=bytes(8), is_extended_id=False)
        m.timestamp = 1.0 + k
        w.on_message_received(m)
    w.stop()
    return p.read_bytes()


@pytest.mark.parametrize(
    ("name", "data", "named"),
    [
        (
            "m.asc",
            b"date Mon Jan 1 00:00:00 2024\nbase hex timestamps absolute\n0.1 1 1G1 Rx d 8 00\n",
            "line 3",
        ),
        ("m.asc", b"this is not a log\n", "m.asc line 1: not an ASC line"),
        ("m.asc", b"", "m.asc: empty"),
        ("m.blf", b"LOGG" + bytes(range(200)), "m.blf offset"),
        ("m.blf", b"not a blf at all", "m.blf offset 0"),
        ("run.mf4", b"", ".mf4 files need the asammdf package (pip install asammdf)"),
        ("run.xyz", b"", "cannot read run.xyz"),
    ],
)
def test_bad_log_is_one_line_naming_file_and_place(tmp_path, capsys, name, data, named) -> None:
    p = tmp_path / name
    p.write_bytes(data)
    assert main(["bus", "monitor", "--log", str(p)]) == 2
    line = one_error_line(capsys)
    assert line.startswith("busr: error: log: ") and named in line, line


def test_blf_with_valid_magic_and_garbage_is_not_zero_frames(tmp_path, capsys) -> None:
    good = _blf(tmp_path)
    for data in (good[:200] + b"\x55" * 300, good + b"garbage after the log", good[: len(good) - 7]):
        p = tmp_path / "bad.blf"
        p.write_bytes(data)
        assert main(["bus", "monitor", "--log", str(p)]) == 2
        line = one_error_line(capsys)
        assert "bad.blf offset" in line and "frames" not in line
    p.write_bytes(good)
    assert main(["bus", "monitor", "--log", str(p)]) == 0
    assert capsys.readouterr().out.splitlines()[-1].startswith("4 frames, ")


def test_a_scheduler_address_that_is_no_dask_scheduler_is_one_line_exit_2(tmp_path, capsys) -> None:
    """Something listens but does not speak Dask (HTTP replies, then a silent peer that Dask's own
    handshake would wait for forever): refused in seconds."""
    import socket
    import threading

    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]

    def answer() -> None:
        for _ in range(2):  # the reachability probe, then Dask's own connect
            conn, _ = server.accept()
            with conn:
                conn.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n" * 4)

    threading.Thread(target=answer, daemon=True).start()
    t0 = time.perf_counter()
    try:
        code = main(["campaign", "--runs", "1", "--no-coverage", "--scheduler", f"tcp://127.0.0.1:{port}"])
    finally:
        server.close()
    assert code == 2
    assert f"scheduler: tcp://127.0.0.1:{port} answered but not as a Dask scheduler" in one_error_line(capsys)
    assert time.perf_counter() - t0 < 20.0
