"""The protocol on a python-can bus (interface "virtual"): the closed loop through the bus, fault
injection on the bus, and the send / estop / monitor commands."""

from __future__ import annotations

import dataclasses
import json
import threading
import time

import can
import numpy as np
import pytest
from can.interfaces import virtual
from test_protocol_bus_auth import LiveNode

from bus.can_bus import BusOptions
from bus.stream import run_stream
from busr.cli.dispatch import main
from busr.numeric.backends import make_backend
from busr.protocol import spec
from busr.protocol.receiver import ACCEPTED, REJ_REPEATED, Receiver, RxConfig
from busr.scenario.files import SCENARIO_DIR, load_scenario
from sil.protocol_c import CReceiver

VIRTUAL = BusOptions("virtual", "busr-test")


def short_straight(seconds: float = 3.0):
    return dataclasses.replace(load_scenario("straight"), duration=seconds, metrics_start=1.0)


def test_stream_straight_through_the_bus_rejects_nothing_and_tracks_like_the_simulation(tmp_path, capsys):
    out = tmp_path / "stream.json"
    sim = tmp_path / "sim.json"
    assert (
        main(
            [
                "bus",
                "stream",
                "straight",
                "--interface",
                "virtual",
                "--channel",
                "busr",
                "--json",
                str(out),
                "--no-compare",
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "0 rejected" in text
    assert main(["sim", "straight", "--actuators", "limited", "--json", str(sim)]) == 0
    bus, ref = json.loads(out.read_text()), json.loads(sim.read_text())
    frames = bus["frames"]
    assert bus["steps"] == 3000 and bus["actuators"] == "limited"
    assert frames["commands_sent"] == 3 * 3000 * 2  # a thrust and a servo frame per robot per step
    assert frames["accepted"] == frames["commands_sent"]
    assert frames["rejected"] == 0 and frames["clipped"] == 0
    assert all(s["wd_state"] == spec.WD_ACTIVE and s["fault"] == 0 for s in bus["status"].values())
    for robot, ref_row in zip(bus["metrics"]["mse"], ref["mse"], strict=True):
        for mse, ref_mse in zip(robot, ref_row, strict=True):
            assert abs(mse - ref_mse) <= 0.10 * ref_mse


def test_c_and_python_receivers_in_the_loop_give_the_same_trajectory():
    cfg = short_straight(2.0)
    runs = [
        run_stream(cfg, lambda: make_backend("f32"), "adrc", "limited", VIRTUAL, receiver=r, compare=False)
        for r in ("c", "python")
    ]
    assert np.array_equal(runs[0].result.pos, runs[1].result.pos)
    assert runs[0].counts.results == runs[1].counts.results


def test_faults_injected_on_the_bus_are_rejected_counted_and_silence_zeroes_the_thrust():
    cfg = short_straight(3.0)
    thrust1 = spec.THRUST.can_id(1)
    sent: dict[int, list[can.Message]] = {}

    def tamper(k: int, frames: list[can.Message]) -> list[can.Message]:
        sent[k] = frames
        frames = [
            can.Message(
                arbitration_id=m.arbitration_id,
                data=bytearray(m.data),
                is_extended_id=False,
                timestamp=m.timestamp,
            )
            for m in frames
        ]
        if k == 20:  # a bit error in robot 1's thrust frame
            frames[0].data[3] ^= 0x04
        if k == 30:  # robot 2's servo frame is lost
            frames = [m for m in frames if m.arbitration_id != spec.SERVO.can_id(2)]
        if k == 40:  # robot 3's frames are duplicated
            frames += [m for m in frames if m.arbitration_id - 3 in (0x100, 0x110)]
        if k == 45:  # robot 3's frames of the step before are replayed after its own
            frames += [m for m in sent[44] if m.arbitration_id - 3 in (0x100, 0x110)]
        if k == 50:  # a truncated frame for robot 2
            frames[2].data = frames[2].data[:5]
            frames[2].dlc = 5
        if k >= 100:  # robot 1 goes silent
            frames = [m for m in frames if m.arbitration_id not in (thrust1, thrust1 + 0x10)]
        return frames

    rep = run_stream(
        cfg, lambda: make_backend("f64"), "adrc", "limited", VIRTUAL, compare=False, tamper=tamper
    )
    # a servo frame whose thrust frame was rejected has no partner: PAIR (steps 20, 45, 50)
    assert rep.counts.rejected_by_reason() == {"LENGTH": 1, "CRC": 1, "REPEATED": 2, "STALE": 1, "PAIR": 3}
    status = rep.counts.status
    assert status[1]["rej_crc"] == 1 and status[1]["wd_state"] == spec.WD_EXPIRED
    assert status[1]["fault"] & spec.FAULT_TIMEOUT
    assert status[2]["rej_length"] == 1 and status[3]["rej_counter"] == 3
    force = np.abs(rep.result.force[:, 0]).sum(axis=1)  # robot 1's force from its thrusters
    # the last pair (step 99) holds for less than the timeout, then the thrust is zero
    assert np.all(force[99:104] > 0)
    assert np.all(force[104:] == 0)  # from 5 control periods after the last pair
    assert force[20] == force[19]  # the corrupted frame changed nothing: step 19's pair held


def _commands(node: can.BusABC, robot: int, timeout: float = 0.5) -> list[can.Message]:
    """The command frames (thrust, servo, e-stop) for ``robot`` that reached a bus handle."""
    ids = {m.can_id(robot) for m in (spec.THRUST, spec.SERVO, spec.ESTOP)}
    out, end = [], time.monotonic() + timeout  # a live node keeps sending its status: read for a while
    while (m := node.recv(max(0.0, end - time.monotonic()))) is not None:
        if m.arbitration_id in ids:
            out.append(m)
    return out


def test_send_estop_and_monitor_on_a_virtual_bus(capsys):
    """send and estop go out, the node acts, and the commands confirm it from its status."""
    args = ["--interface", "virtual", "--channel", "busr-cli"]
    rx = CReceiver(RxConfig(2))
    with can.Bus(interface="virtual", channel="busr-cli") as node, LiveNode("busr-cli", RxConfig(2)) as live:
        result: list[int] = []
        monitor = threading.Thread(
            target=lambda: result.append(main(["bus", "monitor", "--count", "20", "--duration", "10", *args]))
        )
        monitor.start()
        deadline = time.monotonic() + 60  # ends as soon as the monitor's bus is open
        while len(virtual.channels.get("busr-cli", ())) < 3 and time.monotonic() < deadline:
            time.sleep(0.01)  # until the monitor listens (virtual channels deliver to open buses only)
        assert (
            main(
                [
                    "bus",
                    "send",
                    "--robot",
                    "2",
                    "--thrust",
                    "1",
                    "2",
                    "3",
                    "0.5",
                    "--servo",
                    "0.1",
                    "-0.1",
                    "0.5",
                    "0",
                    *args,
                ]
            )
            == 0
        )
        assert main(["bus", "estop", "--robot", "2", *args]) == 0
        assert live.rx.state.applied == 1 and live.rx.state.estop == 1
        monitor.join(timeout=15)
        decisions = [rx.frame(0, m.arbitration_id, bytes(m.data)) for m in _commands(node, 2)]
        assert len(decisions) >= 3 and set(decisions) == {ACCEPTED}  # a STOP is re-sent until confirmed
        assert rx.poll(0) == 0 and rx.state.estop == 1  # stopped
        assert main(["bus", "estop", "--robot", "2", "--reset", *args]) == 0
        (reset,) = _commands(node, 2)  # a RESET goes out once
        assert rx.frame(0, reset.arbitration_id, bytes(reset.data)) == ACCEPTED
        assert rx.state.estop == 0 and live.rx.state.estop == 0
    assert result == [0]
    text = capsys.readouterr().out
    assert "THRUST_CMD robot 2" in text and "thrust_2=2.0000 N" in text and "servo_2=-0.1000 rad" in text
    assert "ESTOP robot 2" in text and "action=STOP" in text and "20 frames, 0 with a bad CRC" in text
    assert "robot 2: pair applied (confirmed by its status)" in text and "robot 2: stopped" in text


def test_send_and_estop_exit_1_when_no_node_acts(capsys):
    args = ["--interface", "virtual", "--channel", "busr-nobody"]
    send = ["bus", "send", "--robot", "2", "--thrust", "1", "1", "1", "1", "--servo", "0", "0", "0", "0"]
    assert main([*send, *args]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["busr: robot 2 did not apply the pair within 1 s (no status from it)"]
    with LiveNode("busr-nobody", RxConfig(2)) as live:
        assert main(["bus", "estop", "--robot", "2", *args]) == 0
        assert main(["bus", "estop", "--robot", "2", "--reset", "--counter", "0", *args]) == 1  # not newer
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "robot 2 not confirmed to have released its e-stop" in err[0]
        assert "e-stop latched" in err[0] and live.rx.state.count[REJ_REPEATED] == 1


@pytest.mark.parametrize("suffix", [".blf", ".asc"])
def test_a_stream_log_replays_in_the_monitor(tmp_path, capsys, suffix):
    toml = tmp_path / "short.toml"
    text = (SCENARIO_DIR / "straight.toml").read_text()
    toml.write_text(
        text.replace("duration = 60.0", "duration = 0.5").replace(
            "metrics_start = 5.0", "metrics_start = 0.1"
        )
    )
    log = tmp_path / f"traffic{suffix}"
    assert (
        main(
            [
                "bus",
                "stream",
                "--config",
                str(toml),
                "--interface",
                "virtual",
                "--channel",
                "busr-log",
                "--log",
                str(log),
                "--no-compare",
            ]
        )
        == 0
    )
    capsys.readouterr()
    assert main(["bus", "monitor", "--log", str(log)]) == 0
    lines = capsys.readouterr().out.splitlines()
    steps = 25
    status = 3 * (steps // 5 + 1)  # every 100 ms, plus the final one
    assert lines[-4] == f"{steps * 6 + status} frames, 0 with a bad CRC"
    assert lines[-1].startswith("robot 3, last status: rejected length 0, crc 0, range 0, pair 0")
    assert sum("THRUST_CMD robot 1" in s for s in lines) == steps
    assert sum("STATUS robot 3" in s and "wd_state=ACTIVE" in s for s in lines) == status // 3


@pytest.mark.parametrize(
    "argv, field",
    [
        (
            ["bus", "send", "--robot", "16", "--thrust", "1", "1", "1", "1", "--servo", "0", "0", "0", "0"],
            "robot",
        ),
        (
            ["bus", "send", "--robot", "1", "--thrust", "5", "1", "1", "1", "--servo", "0", "0", "0", "0"],
            "thrust",
        ),
        (
            ["bus", "send", "--robot", "1", "--thrust", "1", "1", "1", "1", "--servo", "0", "0", "0.6", "0"],
            "servo",
        ),
        (["bus", "estop", "--robot", "1", "--interface", "nosuch"], "interface"),
        (["bus", "stream", "straight", "--interface", "virtual", "--log", "x.foo"], "log"),
        (["bus", "stream", "nosuch", "--interface", "virtual"], "scenario"),
        (["bus", "monitor", "--log", "no-such-folder/x.blf"], "log"),  # relative to tmp_path
        (["protocol", "dbc", "--out", "x.dbc", "--robots", "0"], "robots"),
    ],
)
def test_bad_input_is_one_line_naming_the_field_and_exit_code_2(argv, field, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main([*argv, "--interface", "virtual"] if argv[1] == "send" else argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"busr: error: {field}:"), err


def test_without_interface_options_python_cans_own_configuration_is_used(monkeypatch, capsys):
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "busr-env")
    rx = CReceiver(RxConfig(3))
    with can.Bus(interface="virtual", channel="busr-env") as node, LiveNode("busr-env", RxConfig(3)) as live:
        assert main(["bus", "estop", "--robot", "0"]) == 0  # broadcast stop
        m = _commands(node, 0)[0]
        assert rx.frame(0, m.arbitration_id, bytes(m.data)) == ACCEPTED and rx.state.estop == 1
        assert live.rx.state.estop == 1
    assert "ESTOP robot all" in capsys.readouterr().out


def test_estop_reset_defaults_to_the_counter_after_the_default_stop_and_counter_overrides(capsys):
    """``bus estop`` sends STOP with counter 0 and ``--reset`` RESET with counter 1 by default (a
    RESET must be 1..max_delta newer than the latching STOP); ``--counter`` overrides both."""
    args = ["--interface", "virtual", "--channel", "busr-estop-counter"]
    nodes = (Receiver(RxConfig(4)), CReceiver(RxConfig(4)))
    with (
        can.Bus(interface="virtual", channel="busr-estop-counter") as node,
        LiveNode("busr-estop-counter", RxConfig(4)),
    ):

        def cli(*extra: str, code: int = 0) -> list[int]:
            assert main(["bus", "estop", "--robot", "4", *extra, *args]) == code  # 1: the node did not act
            m = _commands(node, 4)[0]
            results = [rx.frame(0, m.arbitration_id, bytes(m.data)) for rx in nodes]
            assert nodes[0].state == nodes[1].state
            return [m.data[1] & 0xF, *results]

        assert cli() == [0, ACCEPTED, ACCEPTED]  # STOP, counter 0
        assert cli("--reset", "--counter", "0", code=1) == [0, REJ_REPEATED, REJ_REPEATED]  # not newer
        assert nodes[0].state.estop == 1
        assert cli("--reset") == [1, ACCEPTED, ACCEPTED]  # default RESET: released
        assert nodes[0].state.estop == 0
        assert cli("--counter", "9") == [9, ACCEPTED, ACCEPTED]
        assert cli("--reset", "--counter", "11") == [11, ACCEPTED, ACCEPTED]
        assert nodes[0].state.estop == 0
    capsys.readouterr()
    assert main(["bus", "estop", "--robot", "4", "--reset", "--counter", "16", *args]) == 2
    assert "counter: 16 outside 0..15" in capsys.readouterr().err
