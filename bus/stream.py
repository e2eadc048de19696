"""The bus in the loop: every control step, each robot's allocated thrust and servo commands go out
on a python-can bus; one firmware-side receiver node per robot (the generated C, or the Python
reference) listens on the same bus, validates, and what it accepts and decodes drives the plant.
Over a serial port instead (``bus.serial_stream``) the frames go to the device on the line.

The host side encodes with the Python codec (bit-identical to the C encoder), so the protocol's
quantisation, the receivers' checks and the watchdog are all inside the closed loop.  With a
``Pacer`` (``--realtime``) every step's frames leave at its release time on the monotonic clock.

Time stamps (what logs record): paced, the host's clock when the frames were sent; unpaced, the
host's clock at the start plus the step's time in the scenario (the control schedule).  The
host's own frames are marked transmitted (``is_rx=False``), the nodes' status frames received.

With ``keys`` the loop runs authenticated: each node holds its robot's key (``node_keys``, default
the host's) and a session nonce from a simulated RNG, announces it in SEC_STATUS, and applies a
pair only with its AUTH_CMD; the host first resynchronises every robot (AUTH_SYNC) and stops with a
one-line error when a robot refuses (a wrong key).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import can
import numpy as np

from bus.can_bus import BusOptions, command_frames, frame, open_bus
from bus.realtime import Pacer
from bus.resync import Resync
from bus.serial_port import SerialOptions
from bus.serial_stream import SerialActuators
from bus.stream_parts import COMMANDS, RECEIVERS, StepClock, StreamCounts, Tamper, make_receiver
from busr.control.controller import RobotOutputs
from busr.errors import ConfigError
from busr.numeric.backends import Backend
from busr.protocol import codec
from busr.protocol.keys import Keys
from busr.protocol.receiver import Receiver, RxConfig
from busr.protocol.report import ReportCheck
from busr.protocol.secoc import HostSession
from busr.protocol.spec import (
    AUTH,
    DEFAULT_MAX_DELTA,
    DEFAULT_TIMEOUT_PERIODS,
    MAX_ROBOT,
    SEC_STATUS,
    SERVO,
    STATUS,
    STATUS_PERIOD_US,
    SYNC,
    THRUST,
    message_for_id,
)
from busr.scenario.schema import Config
from busr.sim.metrics import Metrics, compute_metrics
from busr.sim.simulate import SimResult, simulate


class Participant(Protocol):
    """Another sender on the bus with a handle of its own (e.g. ``bus.attack.BusAttacker``): it is
    given the bus after every frame the host sends, reads what reached it and sends at once."""

    def react(self) -> None: ...


@dataclass
class Node:
    """One robot's firmware-side receiver on its own bus handle."""

    robot: int
    bus: can.BusABC
    rx: Receiver  # or CReceiver: same interface
    own_ids: frozenset[int]


def rng_nonce() -> int:
    """The simulated MCU's hardware RNG."""
    return int.from_bytes(os.urandom(4), "little")


class BusActuators:
    """``simulate``'s actuator path through the bus (see busr.sim.simulate.Actuators)."""

    def __init__(
        self,
        cfg: Config,
        opts: BusOptions,
        receiver: str = "c",
        timeout_periods: int = DEFAULT_TIMEOUT_PERIODS,
        max_delta: int = DEFAULT_MAX_DELTA,
        log: can.io.generic.MessageWriter | None = None,
        tamper: Tamper | None = None,
        wait_s: float = 0.2,
        to_float: Callable[[object], float] = float,
        pacer: Pacer | None = None,
        keys: Keys | None = None,
        node_keys: Keys | None = None,
        participant: Participant | None = None,
    ) -> None:
        self.pacer = pacer
        self.participant = participant
        self.clock = StepClock(cfg.step, pacer is not None)
        if cfg.n > MAX_ROBOT:
            raise ConfigError(f"robots: {cfg.n} robots, one bus carries at most {MAX_ROBOT}")
        if receiver not in RECEIVERS:
            raise ConfigError(f"receiver: expected one of {', '.join(RECEIVERS)}, got {receiver!r}")
        self.period_us = int(round(cfg.step * 1e6))
        if timeout_periods < 1:
            raise ConfigError(f"timeout: must be >= 1 control period, got {timeout_periods}")
        robots = range(1, cfg.n + 1)
        node_keys = node_keys or keys
        try:
            self.rx_cfgs = [
                RxConfig(
                    r,
                    timeout_periods * self.period_us,
                    max_delta,
                    key=node_keys.for_robot(r) if node_keys else None,
                )
                for r in robots
            ]
        except ValueError as e:
            raise ConfigError(str(e)) from None
        self.sessions = {r: HostSession(keys.for_robot(r), r) for r in robots} if keys else {}
        self.checks = {r: ReportCheck(keys.for_robot(r), r) for r in robots} if keys else {}
        self.key_source = keys.source if keys else ""
        self._retired_applied_of: dict[int, int] = {}  # pairs applied by receivers replaced by reset_node
        self.receiver = receiver
        self.opts = opts
        self.to_float = to_float  # the backend's exact conversion of controller values
        self.log = log
        self.tamper = tamper
        self.wait_s = 0.0 if opts.virtual else wait_s
        self.status_every = max(1, STATUS_PERIOD_US // self.period_us)
        extra = {"preserve_timestamps": True} if opts.virtual else {}
        self.counts = StreamCounts()
        self.resync: dict[int, Resync] = {}
        self._now_s = 0.0
        self.host = open_bus(opts, **extra)
        self.nodes: list[Node] = []
        try:
            for rc in self.rx_cfgs:
                ids = frozenset(m.can_id(rc.robot) for m in (THRUST, SERVO, AUTH, SYNC))
                self.nodes.append(Node(rc.robot, open_bus(opts, **extra), self._boot(rc), ids))
            if self.sessions:
                self.handshake()
        except BaseException:
            self.close()
            raise

    def _boot(self, rc: RxConfig):
        """A node's receiver as after power-up (with its session nonce in authenticated mode)."""
        rx = make_receiver(self.receiver, rc)
        if rc.auth:
            rx.session(rng_nonce())
        return rx

    def reset_node(self, robot: int) -> None:
        """A simulated MCU reset of one node: a fresh receiver and a new nonce."""
        node = self.nodes[robot - 1]
        self._retired_applied_of[robot] = self._retired_applied_of.get(robot, 0) + node.rx.state.applied
        node.rx = self._boot(self.rx_cfgs[robot - 1])

    def handshake(self) -> None:
        """Authenticated start: learn each node's nonce, resynchronise it with AUTH_SYNC (its
        freshness counter is unknown to a host that just started) and adopt the new nonce; a node
        that refuses the SYNC holds another key: ConfigError."""
        stamp = self.clock.stamp(0)
        self._send_status(stamp, sec_only=True)
        self._drain_host()
        old = {}
        for node in self.nodes:
            s = self.sessions[node.robot]
            if s.nonce is None:
                if self.checks[node.robot].refused:
                    raise ConfigError(
                        f"auth: no status report of robot {node.robot} verifies with its key in "
                        f"{self.key_source}: the key is not the one built into its firmware"
                    )
                raise ConfigError(f"auth: robot {node.robot} sent no SEC_STATUS: no authenticated node there")
            old[node.robot] = s.nonce
            self._send(self.host, _host_frame(SYNC.can_id(node.robot), s.sync(), stamp))
            self.checks[node.robot].synced(s.nonce)
            self._drain(node, 0, 1)
        self._send_status(stamp, sec_only=True)
        self._drain_host()
        for node in self.nodes:
            if self.sessions[node.robot].nonce == old[node.robot]:
                raise ConfigError(
                    f"auth: robot {node.robot} refused the authentication handshake (AUTH_SYNC): the key "
                    f"for robot {node.robot} in {self.key_source} is not the one built into its firmware"
                )
        self.counts.new_sessions = 0
        self.resync = {node.robot: Resync(0.0) for node in self.nodes}

    def apply(self, k: int, t: float, outputs: list[RobotOutputs]) -> tuple[np.ndarray, np.ndarray]:
        now_us = k * self.period_us
        self._now_s = now_us / 1e6  # the host's clock: the step schedule
        tf = self.to_float
        frames: list[can.Message] = []
        for node, out in zip(self.nodes, outputs, strict=True):
            r = self.resync.get(node.robot)
            if r is not None and r.due(self._now_s):  # the robot applies nothing: resynchronise it
                s = self.sessions[node.robot]
                frames.append(frame(SYNC.can_id(node.robot), s.sync()))
                self.checks[node.robot].synced(s.nonce or 0)
                r.synced(self._now_s)
                self.counts.resyncs += 1
            thrust = [tf(v) for v in out.thrust]
            servo = [tf(v) for v in out.servo]
            s = self.sessions.get(node.robot)
            counter = s.counter_of_next(self._now_s) if s else k
            msgs, clipped = command_frames(node.robot, thrust, servo, counter)
            if s:
                msgs.append(frame(AUTH.can_id(node.robot), s.auth(msgs[0].data, msgs[1].data, self._now_s)))
            self.counts.clipped += bin(clipped).count("1")
            self.counts.pairs_sent += 1
            self.counts.robot(node.robot).pairs_sent += 1
            frames += msgs
        if self.tamper is not None:
            frames = self.tamper(k, frames)
        if self.pacer is not None:
            self.pacer.wait(k)
        stamp = self.clock.stamp(k)
        for m in frames:
            m.timestamp, m.is_rx = stamp, False
            self._send(self.host, m)
            if self.participant is not None:
                self.participant.react()
        if self.pacer is not None:
            self.pacer.sent(k)
        self.counts.commands_sent += sum(1 for m in frames if _is_command(m.arbitration_id))
        thrust = np.zeros((len(self.nodes), 4))
        servo = np.zeros((len(self.nodes), 4))
        for i, node in enumerate(self.nodes):
            expect = sum(1 for m in frames if m.arbitration_id in node.own_ids)
            self._drain(node, now_us, expect)
            node.rx.poll(now_us)
            thrust[i], servo[i] = node.rx.output()
        if k % self.status_every == 0:
            self._send_status(stamp)
        self._drain_host()
        return thrust, servo

    def _send_status(self, stamp: float, sec_only: bool = False) -> None:
        """Every node's status: STATUS, and authenticated the whole report (SEC_STATUS, SEC_TICK,
        SEC_MAC); ``sec_only``: plain nodes send nothing."""
        for node in self.nodes:
            if node.rx.cfg.auth:
                for can_id, data in node.rx.report():
                    self._send(node.bus, _node_frame(can_id, data, stamp))
            elif not sec_only:
                self._send(node.bus, _status_frame(node, stamp))

    def _send(self, bus: can.BusABC, m: can.Message) -> None:
        """Send and log (every sender of the loop is in this process, so this logs all traffic)."""
        bus.send(m)
        if self.log is not None:
            self.log.on_message_received(m)

    def _drain(self, node: Node, now_us: int, expect: int) -> None:
        deadline = time.monotonic() + self.wait_s
        got = 0
        while True:
            waiting = got < expect and time.monotonic() < deadline
            msg = node.bus.recv(timeout=max(0.0, deadline - time.monotonic()) if waiting else 0.0)
            if msg is None:
                if waiting:
                    continue
                break
            if msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame:
                continue
            self.counts.tally(
                node.robot, msg.arbitration_id, node.rx.frame(now_us, msg.arbitration_id, bytes(msg.data))
            )
            if msg.arbitration_id in node.own_ids or msg.arbitration_id == SYNC.can_id(node.robot):
                got += 1
        if node.rx.cfg.auth and not node.rx.state.session:  # the firmware draws the next nonce
            node.rx.session(rng_nonce())

    def _drain_host(self) -> None:
        while (msg := self.host.recv(timeout=0.0)) is not None:
            found = message_for_id(msg.arbitration_id)
            if msg.is_extended_id or found is None or found[1] < 1:
                continue
            m, rid = found
            data = bytes(msg.data)
            if rid in self.checks:
                self._on_report_frame(rid, msg.arbitration_id, data)
                continue
            if m not in (STATUS, SEC_STATUS):  # a plain robot's status
                continue
            self.counts.status_received += 1
            if not codec.crc_ok(m, rid, data):
                self.counts.status_crc_errors += 1
                continue
            (self.counts.status if m is STATUS else self.counts.sec_status)[rid] = codec.decode(m, data)

    def _on_report_frame(self, rid: int, can_id: int, data: bytes) -> None:
        """A frame of an authenticated robot's status report; only a believed report counts."""
        check = self.checks[rid]
        if can_id in (STATUS.can_id(rid), SEC_STATUS.can_id(rid)):
            self.counts.status_received += 1
        refused = check.refused
        report = check.feed(can_id, data)
        self.counts.reports_refused += check.refused - refused
        if report is None:
            return
        self.counts.status[rid] = report.status
        self.counts.sec_status[rid] = report.sec
        r = self.resync.get(rid)
        if r is not None:
            r.on_status(self._now_s, report.status, int(report.sec["rej_mac"]))
        self.sessions[rid].clock(report.tick, self._now_s)  # the host's estimate of the MCU's tick
        if report.nonce is not None and self.sessions[rid].adopt(report.nonce):
            self.counts.new_sessions += 1
            if r is not None:
                r.new_session(self._now_s)

    def finish(self, t: float) -> StreamCounts:
        """A last status frame from every node, then the totals."""
        self._send_status(self.clock.stamp(round(t / self.clock.step)))
        for _ in range(10):  # real buses: give the status frames a moment to arrive
            self._drain_host()
            if len(self.counts.status) == len(self.nodes) or self.opts.virtual:
                break
            time.sleep(0.01)
        for node in self.nodes:
            self.counts.robot(node.robot).pairs_applied = (
                self._retired_applied_of.get(node.robot, 0) + node.rx.state.applied
            )
        self.counts.pairs_applied = sum(rc.pairs_applied for rc in self.counts.robots.values())
        return self.counts

    def close(self) -> None:
        for node in self.nodes:
            node.bus.shutdown()
        self.host.shutdown()


def _is_command(can_id: int) -> bool:
    found = message_for_id(can_id)
    return found is not None and found[0] in COMMANDS


def _status_frame(node: Node, stamp: float, msg=STATUS) -> can.Message:
    """The node's STATUS (or SEC_STATUS) frame; the host receives it."""
    return can.Message(
        arbitration_id=msg.can_id(node.robot),
        data=node.rx.status() if msg is STATUS else node.rx.sec_status(),
        is_extended_id=False,
        timestamp=stamp,
        is_rx=True,
    )


def _node_frame(can_id: int, data: bytes, stamp: float) -> can.Message:
    """A frame a node sends; the host receives it."""
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=False, timestamp=stamp, is_rx=True)


def _host_frame(can_id: int, data: bytes, stamp: float) -> can.Message:
    """A frame the host sends."""
    m = frame(can_id, data, stamp)
    m.is_rx = False
    return m


@dataclass
class StreamReport:
    result: SimResult
    metrics: Metrics
    counts: StreamCounts
    reference: Metrics | None = None  # the same run without the bus (busr sim)
    elapsed_s: float = 0.0
    pacing: dict | None = None  # Pacer.report() of a --realtime run
    link: dict | None = None  # serial: port, bytes, framing errors, the device's status frames


def run_stream(
    cfg: Config,
    backend: Callable[[], Backend],
    controller: str,
    actuators: str,
    opts: BusOptions | list[SerialOptions],
    receiver: str = "c",
    timeout_periods: int = DEFAULT_TIMEOUT_PERIODS,
    max_delta: int = DEFAULT_MAX_DELTA,
    log: can.io.generic.MessageWriter | None = None,
    compare: bool = True,
    tamper: Tamper | None = None,
    progress: Callable[[int, int], None] | None = None,
    pacer: Pacer | None = None,
    on_open: Callable[[], None] | None = None,
    keys: Keys | None = None,
    node_keys: Keys | None = None,
    participant: Participant | None = None,
) -> StreamReport:
    """Run the scenario closed loop through the bus or serial port (and, with ``compare``, once
    without it); ``pacer`` paces the steps in real time.  ``on_open`` is called once the bus or
    port is open, before the first step (what can fail before the run has failed by then).
    ``keys``: authenticated commands (``node_keys``: those of the simulated nodes, default the same).
    ``participant``: another sender on the bus (an attacker in tests), given the bus after every
    frame the host sends."""
    t0 = time.perf_counter()
    b = backend()
    serial = isinstance(opts, list)
    if serial:
        if keys is not None:
            raise ConfigError("auth: --auth over --serial is not supported yet (use a CAN interface)")
        path = SerialActuators(
            cfg, opts, receiver, timeout_periods, max_delta, log, tamper, to_float=b.to_float, pacer=pacer
        )
    else:
        path = BusActuators(
            cfg, opts, receiver, timeout_periods, max_delta, log, tamper, to_float=b.to_float, pacer=pacer,
            keys=keys, node_keys=node_keys, participant=participant,
        )  # fmt: skip
    try:
        if on_open is not None:
            on_open()
        result = simulate(cfg, b, controller, actuators, progress=progress, actuator_path=path)
        counts = path.finish(cfg.steps * cfg.step)
        link = path.link_report() if serial else None
    finally:
        path.close()
    elapsed = time.perf_counter() - t0
    reference = compute_metrics(simulate(cfg, backend(), controller, actuators)) if compare else None
    pacing = pacer.report() if pacer is not None else None
    return StreamReport(result, compute_metrics(result), counts, reference, elapsed, pacing, link)


def max_mse_deviation(m: Metrics, ref: Metrics) -> float:
    """Largest relative difference of any per-robot, per-axis MSE from the reference."""
    worst = 0.0
    for row, ref_row in zip(m.mse, ref.mse, strict=True):
        for x, r in zip(row, ref_row, strict=True):
            worst = max(worst, abs(x - r) / r if r > 0 else (0.0 if x == 0 else float("inf")))
    return worst
