"""The closed loop over serial ports: every step each robot's thrust and servo frames go out on
its line (COBS + CRC-16: one line for every robot, or one per robot with ``R=PORT``), and the
status frames of the device(s) on the lines come back.  A robot without a line is driven by the
local model alone.

The device's outputs are not observable over the link, so the plant is driven by a local model of
the line: the bytes written go through the generated C deframer (or the Python one) to one
receiver per robot, exactly what a node on the line decodes.  The device's own status frames
(watchdog state, fault flags, reject counters) are collected per robot while streaming and for a
moment after the last step, when a node's watchdog must expire.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import can
import numpy as np

from bus.can_bus import command_frames
from bus.realtime import Pacer
from bus.serial_port import SerialLink, SerialOptions
from bus.stream_parts import RECEIVERS, StepClock, StreamCounts, Tamper, make_receiver
from busr.control.controller import RobotOutputs
from busr.errors import ConfigError
from busr.protocol import codec
from busr.protocol.receiver import RxConfig
from busr.protocol.serial import SER_FRAME, Deframer, frame_packet
from busr.protocol.spec import (
    DEFAULT_MAX_DELTA,
    DEFAULT_TIMEOUT_PERIODS,
    DLC,
    FAULT_DROPPED,
    FAULT_NAMES,
    FAULT_REJECTED,
    MAX_ROBOT,
    SEC_STATUS,
    STATUS,
    STATUS_PERIOD_US,
    WD_ACTIVE,
    WD_EXPIRED,
    WD_WAITING,
    message_for_id,
)
from busr.scenario.schema import Config
from sil.protocol_c import CDeframer

REJECT_FIELDS = ("rej_length", "rej_crc", "rej_counter", "rej_range", "rej_pair")
SEC_REJECT_FIELDS = ("rej_mac", "rej_noauth")  # SEC_STATUS, from an authenticated node
COUNTER_MAX = 255  # the status frames' reject counters saturate here
SETTLE_PERIODS = 3.5  # status periods listened to after the last step (the watchdog expires in 1)
SETTLE_MAX_S = 5.0  # ... or longer, until every node that was live says its watchdog expired
WD_NAMES = STATUS.signal("wd_state").choices


BEFORE, DURING, AFTER = "before", "during", "after"
BASELINE_PERIODS = 3  # status periods listened to before the first step, until every line spoke


@dataclass
class DeviceStatus:
    """What one robot's node said about itself in its status frames, before, while and after the
    stream ran.  The reject counters count since the node's power-up, so the stream's own rejects
    are the growth from the first status frame heard."""

    port: str = ""
    frames: int = 0
    crc_errors: int = 0
    first: dict | None = None
    during: int = 0  # status frames received while streaming
    active_during: int = 0  # ... whose watchdog was ACTIVE
    waiting_during: int = 0  # ... still WAITING for a first pair (the line's latency at the start)
    expired_during: int = 0  # ... EXPIRED after it had been ACTIVE (a timeout mid-stream)
    flags_during: int = 0  # OR of their fault flags
    last_during: dict | None = None
    after: dict | None = None  # the last one after the stream stopped
    sec_first: dict | None = None  # SEC_STATUS of an authenticated node: the first one heard
    sec_last_during: dict | None = None  # ... the last while streaming
    sec_after: dict | None = None  # ... and the last after the stream stopped

    def add_sec(self, values: dict, phase: str) -> None:
        self.frames += 1
        if self.sec_first is None:
            self.sec_first = values
        if phase == DURING:
            self.sec_last_during = values
        elif phase == AFTER:
            self.sec_after = values

    def add(self, values: dict, phase: str) -> None:
        self.frames += 1
        if self.first is None:
            self.first = values
        if phase == DURING:
            self.during += 1
            active = values["wd_state"] == WD_ACTIVE
            self.expired_during += int(values["wd_state"] == WD_EXPIRED and self.active_during > 0)
            self.active_during += int(active)
            self.waiting_during += int(values["wd_state"] == WD_WAITING)
            self.flags_during |= int(values["fault"])
            self.last_during = values
        elif phase == AFTER:
            self.after = values

    @property
    def rejects_during(self) -> dict[str, int]:
        """Frames of the stream the node rejected, by counter (a SEC_STATUS's too, if it sent one):
        the growth from the first status frame to the last one, after the stream if one came (the
        last frames' rejects are in no status frame sent while streaming)."""
        out = dict.fromkeys(REJECT_FIELDS, 0)
        last, sec_last = self.after or self.last_during, self.sec_after or self.sec_last_during
        if self.first is not None and last is not None:
            out = {f: int(last[f]) - int(self.first[f]) for f in REJECT_FIELDS}
        if self.sec_first is not None and sec_last is not None:
            out |= {f: int(sec_last[f]) - int(self.sec_first[f]) for f in SEC_REJECT_FIELDS}
        return out

    @property
    def saturated(self) -> list[str]:
        """Reject counters at their ceiling while streaming: their growth is a lower bound."""
        last = (self.after or self.last_during or {}) | (self.sec_after or self.sec_last_during or {})
        return [f for f in (*REJECT_FIELDS, *SEC_REJECT_FIELDS) if int(last.get(f, 0)) >= COUNTER_MAX]

    @property
    def accepted_everything(self) -> bool:
        """While streaming: no reject counted, no frame rejected or pair dropped, no timeout, and
        the watchdog live at the end."""
        return (
            self.last_during is not None
            and self.last_during["wd_state"] == WD_ACTIVE
            and not any(self.rejects_during.values())
            and not self.flags_during & (FAULT_REJECTED | FAULT_DROPPED)
            and not self.expired_during
        )

    def to_dict(self) -> dict:
        def flags(v: int) -> list[str]:
            return [n for b, n in FAULT_NAMES.items() if v & b]

        return {
            "port": self.port,
            "status_frames": self.frames,
            "crc_errors": self.crc_errors,
            "during_stream": self.during,
            "active_during_stream": self.active_during,
            "waiting_during_stream": self.waiting_during,
            "expired_during_stream": self.expired_during,
            "flags_during_stream": flags(self.flags_during),
            "rejects_during_stream": self.rejects_during,
            "saturated_counters": self.saturated,
            "first": self.first,
            "last_during_stream": self.last_during,
            "after_stream": self.after,
            "watchdog_after_stream": None if self.after is None else WD_NAMES[self.after["wd_state"]],
            "accepted_everything": self.accepted_everything,
        }


class SerialActuators:
    """``simulate``'s actuator path over a serial port (see busr.sim.simulate.Actuators)."""

    def __init__(
        self,
        cfg: Config,
        lines: list[SerialOptions],
        receiver: str = "c",
        timeout_periods: int = DEFAULT_TIMEOUT_PERIODS,
        max_delta: int = DEFAULT_MAX_DELTA,
        log: can.io.generic.MessageWriter | None = None,
        tamper: Tamper | None = None,
        to_float: Callable[[object], float] = float,
        pacer: Pacer | None = None,
    ) -> None:
        if cfg.n > MAX_ROBOT:
            raise ConfigError(f"robots: {cfg.n} robots, one line carries at most {MAX_ROBOT}")
        if receiver not in RECEIVERS:
            raise ConfigError(f"receiver: expected one of {', '.join(RECEIVERS)}, got {receiver!r}")
        if timeout_periods < 1:
            raise ConfigError(f"timeout: must be >= 1 control period, got {timeout_periods}")
        self.period_us = int(round(cfg.step * 1e6))
        try:
            rx_cfgs = [RxConfig(r, timeout_periods * self.period_us, max_delta) for r in range(1, cfg.n + 1)]
        except ValueError as e:
            raise ConfigError(str(e)) from None
        self.nodes = [make_receiver(receiver, rc) for rc in rx_cfgs]
        self.line = _make_deframer(receiver)  # the local model of the line's decoding
        self.to_float = to_float
        self.log = log
        self.tamper = tamper
        self.pacer = pacer
        self.clock = StepClock(cfg.step, pacer is not None)
        self.status_every = max(1, STATUS_PERIOD_US // self.period_us)
        self.settle_s = SETTLE_PERIODS * STATUS_PERIOD_US * 1e-6 / (pacer.speed if pacer else 1.0)
        self.counts = StreamCounts()
        self.devices: dict[int, DeviceStatus] = {}
        self.lines: list[SerialLink] = []
        self.carried = [any(o.carries(r) for o in lines) for r in range(1, cfg.n + 1)]
        for r in range(1, cfg.n + 1):
            port = next((o.port for o in lines if o.carries(r)), None)
            if port is not None:
                self.counts.robot(r).line = port
        try:
            for opts in lines:
                self.lines.append(SerialLink(opts))
            self._baseline()
        except BaseException:
            self.close()
            raise

    def _baseline(self) -> None:
        """Hear every line's node once before the first command goes out: the reject counters'
        growth then counts every frame of the stream (a fast line can bring a node a dozen steps,
        and their rejects, before the status frame it sends next).  A line that says nothing within
        ``BASELINE_PERIODS`` status periods starts without one."""
        end = time.monotonic() + BASELINE_PERIODS * STATUS_PERIOD_US * 1e-6
        ports = {link.opts.port for link in self.lines}
        while time.monotonic() < end and {d.port for d in self.devices.values()} < ports:
            self._read(BEFORE, timeout=0.01)

    def apply(self, k: int, t: float, outputs: list[RobotOutputs]) -> tuple[np.ndarray, np.ndarray]:
        now_us = k * self.period_us
        tf = self.to_float
        frames: list[can.Message] = []
        for robot, out in enumerate(outputs, start=1):
            msgs, clipped = command_frames(robot, [tf(v) for v in out.thrust], [tf(v) for v in out.servo], k)
            self.counts.clipped += bin(clipped).count("1")
            if self.carried[robot - 1]:
                self.counts.pairs_sent += 1
                self.counts.robot(robot).pairs_sent += 1
            frames += msgs
        if self.tamper is not None:
            frames = self.tamper(k, frames)
        if self.pacer is not None:
            self.pacer.wait(k)
        stamp = self.clock.stamp(k)
        robots = [(message_for_id(m.arbitration_id) or (None, 0))[1] for m in frames]
        on_line = [False] * len(frames)
        for link in self.lines:
            for i, (m, robot) in enumerate(zip(frames, robots, strict=True)):
                if link.opts.carries(robot):
                    link.send(m)
                    on_line[i] = True
        if self.pacer is not None:
            self.pacer.sent(k)
        for m, sent in zip(frames, on_line, strict=True):
            m.timestamp, m.is_rx = stamp, False
            if self.log is not None:
                self.log.on_message_received(m)
            for byte in frame_packet(m.arbitration_id, bytes(m.data)):
                if self.line.feed(byte) == SER_FRAME:
                    for r, rx in enumerate(self.nodes, start=1):
                        result = rx.frame(now_us, self.line.can_id, self.line.data)
                        if sent:  # the counts are of what went on a line
                            self.counts.tally(r, self.line.can_id, result)
        self.counts.commands_sent += sum(on_line)
        thrust = np.zeros((len(self.nodes), 4))
        servo = np.zeros((len(self.nodes), 4))
        for i, rx in enumerate(self.nodes):
            rx.poll(now_us)
            thrust[i], servo[i] = rx.output()
            if k % self.status_every == 0:
                self.counts.status[i + 1] = codec.decode(STATUS, rx.status())
        self._read(DURING if k > 0 else BEFORE)
        return thrust, servo

    def _read(self, phase: str, timeout: float = 0.0) -> None:
        for link in self.lines:
            self._read_line(link, phase, timeout / len(self.lines))

    def _read_line(self, link: SerialLink, phase: str, timeout: float) -> None:
        for msg in link.receive(timeout):
            m, rid = message_for_id(msg.arbitration_id) or (None, 0)
            if m not in (STATUS, SEC_STATUS) or not 1 <= rid <= MAX_ROBOT or len(msg.data) != DLC:
                continue
            if self.log is not None:
                self.log.on_message_received(msg)
            dev = self.devices.setdefault(rid, DeviceStatus(port=link.opts.port))
            self.counts.status_received += 1
            data = bytes(msg.data)
            if not codec.crc_ok(m, rid, data):
                dev.crc_errors += 1
                self.counts.status_crc_errors += 1
            elif m is STATUS:
                dev.add(codec.decode(STATUS, data), phase)
            else:
                dev.add_sec(codec.decode(SEC_STATUS, data), phase)

    def finish(self, t: float) -> StreamCounts:
        """Listen for the devices' status frames a moment after the last step; the totals."""
        for link in self.lines:
            link.drain()  # the frames still queued in the port reach the device first
        self._read(DURING)
        start = time.monotonic()
        while (now := time.monotonic()) < start + SETTLE_MAX_S:
            if now >= start + self.settle_s and self._settled():
                break
            self._read(AFTER, timeout=0.01)
        for r, rx in enumerate(self.nodes, start=1):
            if self.carried[r - 1]:
                self.counts.robot(r).pairs_applied = rx.state.applied
        self.counts.pairs_applied = sum(rc.pairs_applied for rc in self.counts.robots.values())
        return self.counts

    def _settled(self) -> bool:
        """Every node that was live has said, after the stream, that it no longer is (a port
        may still hold frames queued for a slow device)."""
        return all(
            d.after is not None and d.after["wd_state"] != WD_ACTIVE
            for d in self.devices.values()
            if d.last_during is not None and d.last_during["wd_state"] == WD_ACTIVE
        )

    def link_report(self) -> dict:
        return {
            "lines": [
                {
                    "port": link.opts.port,
                    "baud": link.opts.baud,
                    "robots": list(link.opts.robots) if link.opts.robots else "all",
                    "bytes_sent": link.bytes_sent,
                    "framing_errors": link.framing_errors,
                }
                for link in self.lines
            ],
            "devices": {str(r): d.to_dict() for r, d in sorted(self.devices.items())},
        }

    def close(self) -> None:
        for link in self.lines:
            link.close()


def _make_deframer(kind: str):
    if kind == "python":
        return Deframer()
    return CDeframer()
