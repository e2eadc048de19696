"""``busr bus stream | send | estop | monitor`` and ``busr protocol dbc | c``."""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

from busr.params import ACTUATOR_MODES, ConfigError
from busr.protocol.spec import (
    DEFAULT_MAX_DELTA,
    DEFAULT_TIMEOUT_PERIODS,
    ESTOP_RESET,
    ESTOP_STOP,
    FAULT_NAMES,
    MAX_ROBOT,
    SERVO,
    STATUS,
    THRUST,
)

AXIS_NAMES = ("X_I", "Y_I", "Z_I")
# ``bus estop`` defaults: a RESET is released only with a counter 1..max_delta after the latching
# STOP's (mod 16), so the default RESET follows the default STOP.
STOP_DEFAULT_COUNTER = 0
RESET_DEFAULT_COUNTER = STOP_DEFAULT_COUNTER + 1


def register(sub: argparse._SubParsersAction) -> None:
    bus = sub.add_parser(
        "bus",
        help="thruster/servo commands over CAN (python-can)",
        description="The command protocol on a python-can bus (docs/protocol.md).",
    )
    bsub = bus.add_subparsers(dest="bus_command", required=True, metavar="SUBCOMMAND")

    p = bsub.add_parser(
        "stream",
        help="run a scenario closed loop through the bus",
        description="Run a scenario closed loop; every step each robot's commands go out on "
        "the bus, a firmware-side receiver per robot (the generated C) validates them, and "
        "what it accepts drives the plant.  Prints frame counts and tracking errors, "
        "next to the same run without the bus.",
    )
    p.add_argument("scenario", nargs="?", help="shipped scenario name or a .toml file")
    p.add_argument("--config", metavar="FILE", help="a scenario TOML file of your own")
    p.add_argument("--controller", choices=("adrc", "pid"), help="default: the scenario's")
    p.add_argument("--numeric", default="f64", help="f64 | f32 | fixed | qF, default f64")
    p.add_argument(
        "--actuators",
        choices=ACTUATOR_MODES,
        default="limited",
        help="default limited: the bus carries 0..3.8 N and +-pi/6, as the thrusters do; ideal "
        "commands above that are clipped by the encoder (and reported)",
    )
    p.add_argument(
        "--receiver",
        choices=("c", "python"),
        default="c",
        help="firmware-side receiver: the generated C (default) or the Python reference",
    )
    p.add_argument(
        "--timeout-periods",
        type=int,
        default=DEFAULT_TIMEOUT_PERIODS,
        help=f"watchdog timeout in control periods (default {DEFAULT_TIMEOUT_PERIODS})",
    )
    p.add_argument(
        "--max-delta",
        type=int,
        default=DEFAULT_MAX_DELTA,
        help=f"largest accepted counter step (default {DEFAULT_MAX_DELTA})",
    )
    p.add_argument("--log", metavar="FILE", help="write the traffic as a python-can log (.blf, .asc)")
    _auth_argument(p)
    p.add_argument("--json", metavar="FILE", help="write the frame counts and metrics as JSON")
    p.add_argument(
        "--compare",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="also run without the bus and print the MSE deviation (default on)",
    )
    _bus_arguments(p)
    p.set_defaults(handler=run_stream_cmd)

    p = bsub.add_parser("send", help="send one (or --repeat N) thrust + servo command pair")
    p.add_argument("--robot", type=int, required=True, help=f"robot id 1..{MAX_ROBOT}")
    p.add_argument("--thrust", type=float, nargs=4, required=True, metavar="F", help="F1..F4 (N)")
    p.add_argument("--servo", type=float, nargs=4, required=True, metavar="CHI", help="chi1..chi4 (rad)")
    p.add_argument("--counter", type=int, default=0, help="alive counter of the first pair (0..15)")
    p.add_argument("--repeat", type=int, default=1, help="send N pairs, one per control period")
    _auth_argument(p)
    _bus_arguments(p)
    p.set_defaults(handler=run_send)

    p = bsub.add_parser(
        "estop",
        help="emergency stop (latches until --reset)",
        description="Send an emergency STOP (latches zero thrust) or, with --reset, a RESET.  A STOP "
        "is always obeyed, whatever its counter.  A RESET releases the latch only if its counter is "
        f"1..max_delta (default {DEFAULT_MAX_DELTA}) newer, modulo 16, than that of the STOP that set "
        "or last refreshed the latch; an equal or older counter is refused (REPEATED / STALE), so a "
        "late copy of an earlier RESET cannot release a newer stop.  The defaults fit each other: "
        f"STOP with counter {STOP_DEFAULT_COUNTER}, RESET with counter {RESET_DEFAULT_COUNTER}.",
    )
    p.add_argument("--robot", type=int, required=True, help=f"robot id 1..{MAX_ROBOT}, 0 = every robot")
    p.add_argument(
        "--reset",
        action="store_true",
        help="release the latch instead (counter must be 1..max_delta after the latching STOP's)",
    )
    p.add_argument(
        "--counter",
        type=int,
        default=None,
        help=f"alive counter 0..15 (default {STOP_DEFAULT_COUNTER} for a STOP, {RESET_DEFAULT_COUNTER} for "
        f"a RESET); a RESET needs the latching STOP's counter + 1..max_delta (default "
        f"{DEFAULT_MAX_DELTA}), mod 16",
    )
    _auth_argument(p, "a RESET")
    _bus_arguments(p)
    p.set_defaults(handler=run_estop)

    p = bsub.add_parser("monitor", help="decode live traffic, or a log file, into physical units")
    p.add_argument("--log", metavar="FILE", help="read this python-can log (.blf, .asc) instead of the bus")
    p.add_argument("--count", type=int, help="stop after N frames")
    p.add_argument("--duration", type=float, help="stop after S seconds (live)")
    _bus_arguments(p)
    p.set_defaults(handler=run_monitor)

    keys = sub.add_parser(
        "keys",
        help="robot keys of the authenticated commands",
        description="Per-robot AES-128 keys of the authenticated command mode (docs/protocol.md).",
    )
    ksub = keys.add_subparsers(dest="keys_command", required=True, metavar="SUBCOMMAND")
    p = ksub.add_parser(
        "new",
        help="add a random key for each robot to a key file (mode 0600)",
        description="Add a fresh random 128-bit key for each robot to FILE (created with mode 0600; "
        "keys already there are kept).  Build the robot's firmware with it (busr firmware build "
        "--key FILE --robot N) and give the host the same file (--auth FILE).  Keys are never printed.",
    )
    p.add_argument(
        "--robot", type=int, nargs="+", required=True, metavar="N", help=f"robot ids 1..{MAX_ROBOT}"
    )
    p.add_argument("--out", required=True, metavar="FILE", help="the key file (created or extended)")
    p.add_argument("--replace", action="store_true", help="replace a robot's existing key")
    p.set_defaults(handler=run_keys_new)

    proto = sub.add_parser("protocol", help="protocol artefacts: DBC file, generated C")
    psub = proto.add_subparsers(dest="protocol_command", required=True, metavar="SUBCOMMAND")
    p = psub.add_parser("dbc", help="export the protocol as a DBC file")
    p.add_argument("--out", required=True, metavar="FILE.dbc")
    p.add_argument("--robots", type=int, default=MAX_ROBOT, help=f"robots 1..N (default {MAX_ROBOT})")
    p.set_defaults(handler=run_dbc)
    p = psub.add_parser("c", help="write the generated C codec, receiver and serial deframer")
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--templates", metavar="DIR", help="folder of templates overriding the shipped ones")
    p.set_defaults(handler=run_c)


def _bus_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("bus (python-can; unset options come from python-can's configuration)")
    g.add_argument("--interface", help="python-can interface: virtual, socketcan, pcan, slcan, ...")
    g.add_argument("--channel", help="channel, e.g. can0 or busr (virtual)")
    g.add_argument("--bitrate", type=int, help="bit rate (bit/s)")


def _auth_argument(p: argparse.ArgumentParser, what: str = "every command pair") -> None:
    p.add_argument(
        "--auth",
        metavar="KEYS",
        help=f"authenticate {what} (AES-128-CMAC, docs/protocol.md) with the robot keys of this key "
        'file (busr keys new) or of env:NAME (NAME="1=HEX,2=HEX"); the robots\' firmware must hold '
        "the same keys: a robot that refuses the start-up handshake is an error",
    )


def _keys(args: argparse.Namespace):
    from busr.protocol.keys import load_keys

    return load_keys(args.auth) if getattr(args, "auth", None) else None


def _bus_options(args: argparse.Namespace):
    from bus.can_bus import BusOptions

    if args.bitrate is not None and args.bitrate <= 0:
        raise ConfigError(f"bitrate: must be > 0, got {args.bitrate}")
    return BusOptions(args.interface, args.channel, args.bitrate)


def _robot(r: int, broadcast: bool = False) -> int:
    lo = 0 if broadcast else 1
    if not lo <= r <= MAX_ROBOT:
        raise ConfigError(f"robot: id {r} outside {lo}..{MAX_ROBOT}")
    return r


def _counter(c: int) -> int:
    if not 0 <= c <= 15:
        raise ConfigError(f"counter: {c} outside 0..15")
    return c


# ---------------------------------------------------------------------------------------- stream


def run_stream_cmd(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from bus.can_bus import open_logger
    from bus.stream import NodeOptions, run_stream
    from busr.numeric import Fixed
    from busr.ranges import check_fixed_limits
    from busr.sim_cli import resolve_backend, resolve_scenario

    cfg = resolve_scenario(args)
    b = resolve_backend(args.numeric)
    if isinstance(b, Fixed):
        check_fixed_limits(cfg, b)
    controller = args.controller or cfg.controller
    opts = _bus_options(args)
    nodes = NodeOptions(args.receiver, args.timeout_periods, args.max_delta, _keys(args))
    log = open_logger(args.log) if args.log else None
    try:
        with tqdm(total=cfg.steps, delay=1.0, unit="step", desc=cfg.name, leave=False, disable=None) as bar:
            report = run_stream(
                cfg,
                lambda: resolve_backend(args.numeric),
                controller,
                args.actuators,
                opts,
                nodes,
                log=log,
                compare=args.compare,
                progress=lambda k, n: bar.update(1),
            )
    finally:
        if log is not None:
            log.stop()
    print(format_stream_report(report, args, opts))
    if args.json:
        Path(args.json).write_text(json.dumps(stream_report_dict(report, args), indent=2) + "\n")
    if args.log:
        print(f"log written to {args.log}")
    return 0


def stream_report_dict(report, args: argparse.Namespace) -> dict:
    """The JSON report of ``bus stream``."""
    c = report.counts
    return {
        "scenario": report.result.config.name,
        "controller": report.result.controller,
        "numeric": args.numeric,
        "actuators": report.result.actuators,
        "receiver": args.receiver,
        "authenticated": bool(getattr(args, "auth", None)),
        "steps": int(len(report.result.t)),
        "pairs": {"sent": c.pairs_sent, "applied": c.pairs_applied, "new_sessions": c.new_sessions},
        "frames": {
            "commands_sent": c.commands_sent,
            "accepted": c.accepted,
            "rejected": c.rejected,
            "rejected_by_reason": c.rejected_by_reason(),
            "ignored": c.ignored,
            "clipped": c.clipped,
            "status_received": c.status_received,
            "status_crc_errors": c.status_crc_errors,
        },
        "status": {str(k): v for k, v in c.status.items()},
        "sec_status": {str(k): {n: v for n, v in s.items() if n != "nonce"} for k, s in c.sec_status.items()},
        "metrics": report.metrics.to_dict(),
        "metrics_without_bus": report.reference.to_dict() if report.reference else None,
        "wall_time_s": report.elapsed_s,
    }


def format_stream_report(report, args: argparse.Namespace, opts) -> str:
    from bus.stream import max_mse_deviation

    r, m, c, ref = report.result, report.metrics, report.counts, report.reference
    cfg = r.config
    where = f"{opts.interface or 'python-can config'}:{opts.channel or '-'}"
    rej = ", ".join(f"{k} {v}" for k, v in c.rejected_by_reason().items()) or "none"
    lines = [
        f"{cfg.name} through the bus ({where}): {cfg.n} robots, {len(r.t)} steps at h = {cfg.step:g} s, "
        f"controller {r.controller}, numeric {args.numeric}, actuators {r.actuators}, "
        f"receiver {args.receiver}, {'authenticated (AES-128-CMAC)' if args.auth else 'plain E2E'}",
        "",
        f"Pairs: {c.pairs_sent} sent, {c.pairs_applied} applied by the nodes"
        + (f" ({c.new_sessions} new sessions after MCU resets)" if c.new_sessions else ""),
        f"Frames: {c.commands_sent} command frames sent, {c.accepted} accepted, {c.rejected} rejected "
        f"({rej}); {c.ignored} seen by a node but addressed to another robot",
        f"Encoder: {c.clipped} commanded values clipped to the bus range "
        f"(thrust 0..{THRUST.values[0].physical(THRUST.values[0].raw_max):g} N, "
        f"servo +-{SERVO.values[0].physical(SERVO.values[0].raw_max):g} rad)",
        f"Status: {c.status_received} status frames from the MCUs ({c.status_crc_errors} with a bad CRC)",
    ]
    for robot, st in sorted(c.status.items()):
        wd = STATUS.signal("wd_state").choices.get(int(st["wd_state"]), "?")
        flags = "|".join(n for b, n in FAULT_NAMES.items() if int(st["fault"]) & b) or "-"
        lines.append(
            f"  robot {robot}: watchdog {wd}, faults {flags}, rejected length {st['rej_length']} "
            f"crc {st['rej_crc']} counter {st['rej_counter']} range {st['rej_range']} pair {st['rej_pair']}"
            + _sec_text(c.sec_status.get(robot))
        )
    lines += [
        "",
        f"Mean square tracking error over t >= {m.metrics_start:g} s (m^2)"
        + ("   bus / without bus" if ref else ""),
    ]
    for i in range(cfg.n):
        for a, name in enumerate(AXIS_NAMES):
            row = f"  robot {i + 1} {name:<4} {m.mse[i][a]:12.4e}"
            if ref:
                dev = (m.mse[i][a] - ref.mse[i][a]) / ref.mse[i][a] if ref.mse[i][a] else math.inf
                row += f"  {ref.mse[i][a]:12.4e}  {100 * dev:+8.3f} %"
            lines.append(row)
    lines.append(
        f"Formation distance error: RMS {m.formation_error_rms:.4f} m, max {m.formation_error_max:.4f} m"
        + (f" (without bus: RMS {ref.formation_error_rms:.4f} m)" if ref else "")
    )
    if ref:
        lines.append(
            f"Largest MSE deviation from the run without the bus: {100 * max_mse_deviation(m, ref):.3f} %"
        )
    if r.actuators == "ideal" and c.clipped:
        lines.append(
            "Note: ideal actuators ask for more than the thrusters (and the bus) carry; "
            "use --actuators limited for a run the firmware can follow."
        )
    lines.append(f"Wall time {report.elapsed_s:.1f} s")
    return "\n".join(lines)


def _sec_text(sec: dict | None) -> str:
    if not sec:
        return ""
    from busr.protocol.spec import SEC_FLAG_NAMES

    flags = "|".join(n for b, n in SEC_FLAG_NAMES.items() if int(sec["flags"]) & b) or "-"
    return f" mac {sec['rej_mac']} noauth {sec['rej_noauth']} (security {flags})"


# ---------------------------------------------------------------------------------------- send / estop


def _check_range(kind: str, values: list[float], sig) -> None:
    lo, hi = sig.physical(sig.raw_min), sig.physical(sig.raw_max)
    for i, v in enumerate(values):
        if not (lo <= v <= hi):
            raise ConfigError(f"{kind}: value {i + 1} = {v:g} {sig.unit} outside {lo:g}..{hi:g} {sig.unit}")


def run_send(args: argparse.Namespace) -> int:
    from bus.auth_link import live_session
    from bus.can_bus import command_frames, describe, frame, opened
    from busr.protocol.spec import AUTH, CONTROL_PERIOD_US

    robot = _robot(args.robot)
    counter = _counter(args.counter)
    _check_range("thrust", args.thrust, THRUST.values[0])
    _check_range("servo", args.servo, SERVO.values[0])
    if args.repeat < 1:
        raise ConfigError(f"repeat: must be >= 1, got {args.repeat}")
    keys = _keys(args)
    with opened(_bus_options(args)) as bus:
        session = live_session(bus, keys.for_robot(robot), robot, keys.source) if keys else None
        t0 = time.monotonic()
        for k in range(args.repeat):
            if k:
                time.sleep(max(0.0, t0 + k * CONTROL_PERIOD_US * 1e-6 - time.monotonic()))
            c = session.counter_of_next() if session else (counter + k) % 16
            msgs, _ = command_frames(robot, args.thrust, args.servo, c)
            if session:
                msgs.append(frame(AUTH.can_id(robot), session.auth(msgs[0].data, msgs[1].data)))
            for m in msgs:
                bus.send(m)
                m.timestamp = time.time()
                print(describe(m))
    return 0


def run_estop(args: argparse.Namespace) -> int:
    from bus.auth_link import live_session
    from bus.can_bus import describe, estop_frame, frame, opened
    from busr.protocol.spec import ESTOP

    robot = _robot(args.robot, broadcast=True)
    if args.counter is None:
        counter = RESET_DEFAULT_COUNTER if args.reset else STOP_DEFAULT_COUNTER
    else:
        counter = _counter(args.counter)
    keys = _keys(args) if args.reset else None  # a STOP is obeyed without authentication
    if keys and robot == 0:
        raise ConfigError("robot: a RESET of every robot (0) cannot be authenticated (one key per robot)")
    m = estop_frame(robot, ESTOP_RESET if args.reset else ESTOP_STOP, counter)
    with opened(_bus_options(args)) as bus:
        if keys:
            session = live_session(bus, keys.for_robot(robot), robot, keys.source)
            m = frame(ESTOP.can_id(robot), session.reset())
        bus.send(m)
    m.timestamp = time.time()
    print(describe(m))
    return 0


# ---------------------------------------------------------------------------------------- monitor


def run_monitor(args: argparse.Namespace) -> int:
    from bus.can_bus import describe, interpret, opened, read_log

    if args.count is not None and args.count < 1:
        raise ConfigError(f"count: must be >= 1, got {args.count}")
    n = bad = 0
    status: dict[int, dict] = {}  # robot -> the last STATUS and SEC_STATUS values, merged

    def show(msg) -> bool:
        nonlocal n, bad
        print(describe(msg), flush=True)
        d = interpret(msg)
        bad += int(d.message is not None and bool(d.values) and not d.crc_ok)
        if d.crc_ok and d.message is not None and d.message.role in ("status", "sec_status"):
            status.setdefault(d.robot, {}).update({f"{d.message.role}.{k}": v for k, v in d.values.items()})
        n += 1
        return args.count is not None and n >= args.count

    if args.log:
        for msg in read_log(args.log):
            if show(msg):
                break
    else:
        end = time.monotonic() + args.duration if args.duration else None
        with opened(_bus_options(args)) as bus:
            while end is None or time.monotonic() < end:
                msg = bus.recv(timeout=0.1 if end is None else max(0.0, min(0.1, end - time.monotonic())))
                if msg is not None and show(msg):
                    break
    print(f"{n} frames, {bad} with a bad CRC")
    for robot, st in sorted(status.items()):
        print(f"robot {robot}, last status: " + reject_summary(st))
    return 0


def reject_summary(st: dict) -> str:
    """The reject counters of a robot's last STATUS and SEC_STATUS (keys ``status.*``, ``sec_status.*``)."""
    names = [("status.rej_length", "length"), ("status.rej_crc", "crc"), ("status.rej_range", "range")]
    names += [("status.rej_pair", "pair"), ("status.rej_counter", "stale counter/freshness")]
    names += [("sec_status.rej_mac", "bad MAC"), ("sec_status.rej_noauth", "missing authentication")]
    parts = [f"{label} {int(st[k])}" for k, label in names if k in st]
    return "rejected " + ", ".join(parts) if parts else "no counters"


# ---------------------------------------------------------------------------------------- keys


def run_keys_new(args: argparse.Namespace) -> int:
    from busr.protocol.keys import new_keys

    out = Path(args.out)
    if out.is_dir():
        raise ConfigError(f"out: {out} is a folder, expected a key file")
    robots = new_keys(out, [_robot(r) for r in args.robot], replace=args.replace)
    print(f"new key for robot {', '.join(map(str, robots))} in {out} (mode 0600; the keys are not shown)")
    return 0


# ---------------------------------------------------------------------------------------- protocol


def run_dbc(args: argparse.Namespace) -> int:
    from busr.protocol.dbc import write_dbc

    if not 1 <= args.robots <= MAX_ROBOT:
        raise ConfigError(f"robots: {args.robots} outside 1..{MAX_ROBOT}")
    try:
        p = write_dbc(args.out, range(1, args.robots + 1))
    except OSError as e:
        raise ConfigError(f"out: cannot write {args.out}: {e.strerror}") from None
    print(f"DBC for robots 1..{args.robots} written to {p}")
    return 0


def run_c(args: argparse.Namespace) -> int:
    from codegen.protocol_gen import write

    tdir = Path(args.templates) if args.templates else None
    try:
        r = write(Path(args.out), tdir)
    except FileNotFoundError as e:
        raise ConfigError(str(e)) from None
    for t in r.overridden:
        print(f"template {t}: from {tdir}")
    print(f"wrote {', '.join(sorted(r.files))} to {args.out}")
    return 0
