"""``busr bus ... --serial`` over a pseudo-terminal pair, the other end served by a software node
(``bus.serial_node``: the generated C deframer and receiver through cffi, on the host clock)."""

from __future__ import annotations

import contextlib
import json
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import realtime_noise
from ctrl_c import default_ctrl_c, stop_with_ctrl_c
from qemu_node import raise_priority
from serial_faults import assert_says_14_crc_rejects, corrupt_servo_frames, short_straight

from bus.serial_node import PtyPort, SerialNode
from busr.cli.dispatch import main
from busr.protocol import spec
from busr.protocol.receiver import ACCEPTED, IGNORED

pytestmark = pytest.mark.usefixtures("host_compiler")


@pytest.fixture
def node() -> Iterator[tuple[SerialNode, str]]:
    """Nodes for robots 1..3 on one end of a pty pair; yields (node, the host's device)."""
    port = PtyPort()
    n = SerialNode(port, robots=(1, 2, 3), timeout_periods=50)  # 1 s: these tests count, not time
    thread = threading.Thread(target=n.run, daemon=True)
    thread.start()
    try:
        yield n, port.name
    finally:
        n.stop.set()
        thread.join(5)
        port.close()


def test_stream_straight_over_serial_every_pair_accepted_and_the_watchdog_expires_after(node, tmp_path: Path):
    n, dev = node
    out = tmp_path / "stream.json"
    # the nodes keep the host's clock: a host that stalls their thread past a 20 ms loop tick can
    # expire their watchdog mid-stream; a sibling process measures such stalls meanwhile
    with realtime_noise.During() as during:
        code = main(["bus", "stream", "straight", "--serial", dev, "--json", str(out), "--no-compare"])
    report = json.loads(out.read_text()) if out.exists() else {}
    devices = report.get("serial", {}).get("devices", {})
    if code != 0 or not all(d["accepted_everything"] for d in devices.values()):
        realtime_noise.skip_if_stalled(
            during.noise,
            spec.CONTROL_PERIOD_US,
            "the nodes' 20 ms loop",
            f"the stream exited {code}; "
            + "; ".join(
                f"robot {r}: {d['expired_during_stream']} watchdog expiries" for r, d in devices.items()
            ),
        )
    assert code == 0
    assert report["frames"]["commands_sent"] == 3000 * 3 * 2
    assert report["frames"]["accepted"] == report["frames"]["commands_sent"]  # the line's local model
    assert report["pairs"]["sent"] == report["pairs"]["applied"] == 3 * 3000 and report["delivered"]
    for robot in ("1", "2", "3"):
        r = report["pairs"]["by_robot"][robot]
        assert (r["line"], r["sent"], r["applied"], r["frames_accepted"]) == (dev, 3000, 3000, 6000)
    link = report["serial"]
    (line,) = link["lines"]
    assert line["port"] == dev and line["robots"] == "all" and line["bytes_sent"] > 18000 * 10
    assert line["framing_errors"] == {"cobs": 0, "length": 0, "crc": 0}
    assert sorted(link["devices"]) == ["1", "2", "3"]
    for d in link["devices"].values():  # what each node said about itself
        assert d["accepted_everything"], d
        assert d["active_during_stream"] >= 3
        assert d["active_during_stream"] + d["waiting_during_stream"] == d["during_stream"]
        assert d["expired_during_stream"] == 0 and not any(d["rejects_during_stream"].values())
        assert d["watchdog_after_stream"] == "EXPIRED" and d["after_stream"]["fault"] & spec.FAULT_TIMEOUT
    for robot in (1, 2, 3):  # and what the nodes hold
        st = n.nodes[robot].state
        assert st.applied == 3000
        assert st.count[ACCEPTED] == 6000 and st.count[IGNORED] == 12000
        assert sum(st.count[IGNORED + 1 :]) == 0


@contextlib.contextmanager
def node_process(*robots: int) -> Iterator[tuple[str, list[str]]]:
    """``busr bus node --pty --robot R ...`` as a user runs it (its own process, at a raised priority
    where allowed, with a 1 s watchdog: it runs on the host clock, and these tests count pairs, not
    real time); yields (its device, its output lines once it stopped on Ctrl-C)."""
    argv = [sys.executable, "-m", "busr", "bus", "node", "--pty", *(f"--robot={r}" for r in robots)]
    argv.append("--timeout-periods=50")  # 1 s: an unpaced stream on a loaded host may pause
    preexec = default_ctrl_c(raise_priority)
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True, preexec_fn=preexec)
    out: list[str] = []
    try:
        first = proc.stdout.readline()
        assert first.startswith("node on /dev/"), first
        yield first.split()[2].rstrip(":"), out
    finally:
        rest, _ = stop_with_ctrl_c(proc, 30)
        out += rest.splitlines()


def test_a_node_started_in_the_background_stops_on_kill_with_its_summary() -> None:
    """Started as a script's background job does (SIGINT ignored, so Ctrl-C cannot reach it),
    ``busr bus node`` stops on SIGTERM as on Ctrl-C: exit 0 and its summary."""

    def background() -> None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)

    argv = [sys.executable, "-m", "busr", "bus", "node", "--pty", "--robot=1"]
    pipes = {"stdout": subprocess.PIPE, "stderr": subprocess.PIPE}
    proc = subprocess.Popen(argv, **pipes, text=True, preexec_fn=background)
    try:
        first = proc.stdout.readline()
        assert first.startswith("node on /dev/"), first
        proc.send_signal(signal.SIGINT)  # ignored
        with pytest.raises(subprocess.TimeoutExpired):
            proc.wait(timeout=1)
        proc.terminate()
        out, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    assert "status frames sent" in out and "robot 1: " in out and "Traceback" not in err, (out, err)


def test_serial_stream_counts_pairs_per_robot_and_exits_0_when_the_node_applied_them(tmp_path: Path):
    out = tmp_path / "stream.json"
    with node_process(1, 2, 3) as (dev, said):
        argv = [
            "bus",
            "stream",
            "--config",
            short_straight(tmp_path, 3.0),
            "--serial",
            f"1={dev}",
            "--json",
            str(out),
        ]
        assert main([*argv, "--no-compare"]) == 0
    report = json.loads(out.read_text())
    pairs = report["pairs"]
    assert (pairs["sent"], pairs["applied"], report["delivered"], report["problems"]) == (150, 150, True, [])
    assert pairs["by_robot"]["1"] == {
        "line": dev, "sent": 150, "applied": 150, "frames_accepted": 300, "frames_rejected": {}
    }  # fmt: skip
    assert "2" not in pairs["by_robot"]  # no line carries robot 2
    f = report["frames"]
    assert (f["commands_sent"], f["accepted"], f["rejected"], f["control"]) == (300, 300, 0, {})
    assert "robot 1: 300 frames accepted, 150 pairs applied, rejected none" in "\n".join(said)


def test_a_node_that_rejects_pairs_makes_the_stream_exit_1_saying_how_many(tmp_path, monkeypatch, capsys):
    """Robot 1's servo frame of 14 steps has a bit flipped on the line (the serial CRC made anew,
    so the node's receiver sees it and rejects it on its E2E CRC-8); the local model saw them
    intact, so only the node's status frames can tell."""
    corrupt_servo_frames(monkeypatch, robot=1, every=10, count=14)
    out = tmp_path / "stream.json"
    with node_process(1) as (dev, said):
        argv = [
            "bus",
            "stream",
            "--config",
            short_straight(tmp_path, 3.0),
            "--serial",
            f"1={dev}",
            "--json",
            str(out),
        ]
        assert main([*argv, "--no-compare"]) == 1
    err = capsys.readouterr().err
    report = json.loads(out.read_text())
    (problem,) = report["problems"]
    assert f"busr: bus stream: {problem}" in err.splitlines() and not report["delivered"]
    assert_says_14_crc_rejects(problem, dev, 150)
    assert report["pairs"]["by_robot"]["1"]["applied"] == 150  # the local model's
    assert report["serial"]["devices"]["1"]["rejects_during_stream"]["rej_crc"] == 14
    node = re.search(
        r"robot 1: (\d+) frames accepted, (\d+) pairs applied, rejected CRC 14\b", "\n".join(said)
    )
    assert node and int(node.group(2)) <= 136  # the node's own count


def _eventually(done, seconds: float = 30.0) -> None:
    """Until the node's thread has handled what was sent (a loaded host only delays it)."""
    end = time.monotonic() + seconds
    while not done():
        assert time.monotonic() < end, f"the node did not get there within {seconds:g} s"
        time.sleep(0.005)


def test_send_estop_and_monitor_over_serial(node, capsys) -> None:
    n, dev = node
    pair = ["--thrust", "1.5", "2", "0.5", "3.8", "--servo", "0.1", "-0.2", "0.3", "-0.5"]
    assert main(["bus", "send", "--robot", "2", *pair, "--repeat", "3", "--serial", dev]) == 0
    text = capsys.readouterr().out
    assert text.count("THRUST_CMD robot 2") == 3 and "thrust_2=2.0000 N" in text
    _eventually(lambda: n.nodes[2].state.applied == 3)
    thrust, servo = n.output(2)
    assert thrust == pytest.approx([1.5, 2.0, 0.5, 3.8], abs=5e-4) and servo[1] == pytest.approx(
        -0.2, abs=2e-4
    )
    assert n.nodes[2].state.applied == 3

    assert main(["bus", "estop", "--robot", "2", "--serial", dev]) == 0
    _eventually(lambda: n.nodes[2].state.estop == 1)
    assert n.nodes[2].state.estop == 1 and n.output(2) == ([0.0] * 4, [0.0] * 4)  # outputs zeroed
    accepted = n.nodes[2].state.count[ACCEPTED]
    assert main(["bus", "send", "--robot", "2", *pair, "--counter", "3", "--serial", dev]) == 0
    _eventually(lambda: n.nodes[2].state.count[ACCEPTED] == accepted + 2)  # the node has the pair
    assert n.output(2)[0] == [0.0] * 4  # latched: a new pair does not restart the thrusters

    capsys.readouterr()
    assert main(["bus", "monitor", "--serial", dev, "--count", "6", "--duration", "2"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert sum("STATUS robot" in s for s in lines) == 6
    assert any("STATUS robot 2" in s and "ESTOP" in s for s in lines)
    assert "6 frames, 0 with a bad CRC; serial framing errors: COBS 0, length 0, CRC 0" in lines
    assert lines[-1].startswith("robot ") and "last status: rejected" in lines[-1]  # per robot


def test_the_node_command_runs_on_a_pty_it_makes(capsys) -> None:
    assert main(["bus", "node", "--pty", "--robot", "4", "--duration", "0.35"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("node on /dev/") and "robot 4: 0 frames accepted" in out
    sent = int(re.search(r"(\d+) status frames sent", out).group(1))
    assert 3 <= sent <= 4  # one every 100 ms from the start


@pytest.mark.parametrize(
    "argv, field",
    [
        (["bus", "estop", "--robot", "1", "--serial", "/dev/null", "--interface", "virtual"], "serial"),
        (["bus", "estop", "--robot", "1", "--interface", "virtual", "--baud", "9600"], "baud"),
        (["bus", "estop", "--robot", "1", "--serial", "/nonexistent/tty"], "serial"),
        (["bus", "estop", "--robot", "1", "--serial", "loop://", "--baud", "0"], "baud"),
        (["bus", "estop", "--robot", "1", "--serial", "1=loop://"], "serial"),
        (["bus", "stream", "straight", "--serial", "1=loop://", "--serial", "1=loop://"], "serial"),
        (["bus", "stream", "straight", "--serial", "loop://", "--serial", "2=loop://"], "serial"),
        (["bus", "stream", "straight", "--serial", "16=loop://"], "robot"),
    ],
)
def test_bad_serial_options_are_one_line_errors(argv, field, capsys) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"busr: error: {field}:"), err
