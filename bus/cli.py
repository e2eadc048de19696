"""``busr bus stream | send | estop | monitor | node`` and ``busr protocol dbc | c``.

Every ``busr bus`` command talks either to a python-can bus (``--interface``, ``--channel``,
``--bitrate`` or python-can's configuration) or to a serial port (``--serial PORT --baud B``,
the protocol's COBS + CRC-16 framing, ``bus.serial_port``)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from bus import stream_cli
from bus.auth_link import auth_argument, auth_keys
from bus.link_cli import link_arguments, link_name, opened_link, robot_id
from busr.cli.checks import check_float, check_int, input_dir, output_dir, output_file
from busr.cli.util import log
from busr.errors import ConfigError
from busr.protocol.spec import (
    AUTH,
    CONTROL_PERIOD_US,
    DEFAULT_MAX_DELTA,
    DEFAULT_TIMEOUT_PERIODS,
    ESTOP,
    ESTOP_RESET,
    ESTOP_STOP,
    FAULT_ESTOP,
    MAX_ROBOT,
    SERIAL_BAUD,
    SERVO,
    THRUST,
)

# ``bus estop`` defaults: a RESET is released only with a counter 1..max_delta after the latching
# STOP's (mod 16), so the default RESET follows the default STOP.
STOP_DEFAULT_COUNTER = 0
RESET_DEFAULT_COUNTER = STOP_DEFAULT_COUNTER + 1


def register(sub: argparse._SubParsersAction) -> None:
    bus = sub.add_parser(
        "bus",
        help="thruster/servo commands over CAN (python-can) or a serial port",
        description="The command protocol on a python-can bus or, with --serial, on a serial port "
        "(COBS + CRC-16 framing; docs/protocol.md).",
    )
    bsub = bus.add_subparsers(dest="bus_command", required=True, metavar="SUBCOMMAND")

    stream_cli.register(bsub, link_arguments)

    p = bsub.add_parser("send", help="send one (or --repeat N) thrust + servo command pair")
    p.add_argument("--robot", type=int, required=True, help=f"robot id 1..{MAX_ROBOT}")
    p.add_argument("--thrust", type=float, nargs=4, required=True, metavar="F", help="F1..F4 (N)")
    p.add_argument("--servo", type=float, nargs=4, required=True, metavar="CHI", help="chi1..chi4 (rad)")
    p.add_argument("--counter", type=int, default=0, help="alive counter of the first pair (0..15)")
    p.add_argument("--repeat", type=int, default=1, help="send N pairs, one per control period")
    auth_argument(p)
    link_arguments(p)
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
    auth_argument(p, "a RESET")
    link_arguments(p)
    p.set_defaults(handler=run_estop)

    p = bsub.add_parser("monitor", help="decode live traffic, or a log file, into physical units")
    p.add_argument("--log", metavar="FILE", help="read this python-can log (.blf, .asc) instead of the bus")
    p.add_argument("--count", type=int, help="stop after N frames (default: no limit)")
    p.add_argument("--duration", type=float, help="stop after S seconds, live (default: until Ctrl-C)")
    link_arguments(p)
    p.set_defaults(handler=run_monitor)

    p = bsub.add_parser(
        "node",
        help="a software command node on a serial port (the generated receiver)",
        description="Act as the thruster/servo node(s) on a serial line without hardware: frames "
        "from the port go through the generated C deframer and receiver (one per --robot), status "
        "frames go back every 100 ms.  With --pty it makes a pseudo-terminal pair and prints the "
        "device to give bus stream / send / estop / monitor --serial.",
    )
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--serial", metavar="PORT", help="the node's end of an existing line")
    where.add_argument("--pty", action="store_true", help="make a pseudo-terminal pair (POSIX)")
    p.add_argument("--baud", type=int, default=SERIAL_BAUD, help="baud rate")
    p.add_argument(
        "--robot", type=int, action="append", metavar="R", help="robot id of a node (repeat; default: 1)"
    )
    p.add_argument(
        "--receiver", choices=("c", "python"), default="c", help="the generated C or the Python one"
    )
    p.add_argument(
        "--timeout-periods",
        type=int,
        default=DEFAULT_TIMEOUT_PERIODS,
        help=f"watchdog timeout in control periods (default {DEFAULT_TIMEOUT_PERIODS}, the firmware's); "
        "more tolerates a host that pauses",
    )
    p.add_argument("--duration", type=float, help="stop after S seconds (default: until Ctrl-C)")
    p.set_defaults(handler=run_node)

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


def _counter(c: int) -> int:
    if not 0 <= c <= 15:
        raise ConfigError(f"counter: {c} outside 0..15")
    return c


# ---------------------------------------------------------------------------------------- send / estop


def _check_range(kind: str, values: list[float], sig) -> None:
    lo, hi = sig.physical(sig.raw_min), sig.physical(sig.raw_max)
    for i, v in enumerate(values):
        if not (lo <= v <= hi):
            raise ConfigError(f"{kind}: value {i + 1} = {v:g} {sig.unit} outside {lo:g}..{hi:g} {sig.unit}")


def run_send(args: argparse.Namespace) -> int:
    from bus.auth_link import live_session
    from bus.can_bus import command_frames, describe, frame
    from bus.confirm import PairApplied, confirm
    from bus.confirm import describe as said
    from bus.realtime import Pacer

    robot = robot_id(args.robot)
    counter = _counter(args.counter)
    _check_range("thrust", args.thrust, THRUST.values[0])
    _check_range("servo", args.servo, SERVO.values[0])
    if args.repeat < 1:
        raise ConfigError(f"repeat: must be >= 1, got {args.repeat}")
    keys = auth_keys(args)
    pacer = Pacer(CONTROL_PERIOD_US * 1e-6)
    with opened_link(args) as link:
        live = (
            live_session(link, keys.for_robot(robot), robot, keys.source, allow_weak=args.allow_weak_nonce)
            if keys
            else None
        )
        session = live.session if live else None
        applied = PairApplied()
        if not live:
            applied.baseline(link, robot)
        for k in range(args.repeat):
            pacer.wait(k)
            now = time.monotonic()
            c = session.counter_of_next(now) if session else (counter + k) % 16
            msgs, _ = command_frames(robot, args.thrust, args.servo, c)
            if session:
                msgs.append(frame(AUTH.can_id(robot), session.auth(msgs[0].data, msgs[1].data, now)))
            for m in msgs:
                link.send(m)
                m.timestamp, m.is_rx = time.time(), False
            pacer.sent(k)
            for m in msgs:
                print(describe(m), flush=True)
        if live:  # a believed report counts more applied pairs than before
            before = live.report.applied
            ok, heard = confirm(link, robot, lambda h: h.report.applied != before, live.check)
        else:
            ok, heard = confirm(link, robot, applied)
    if not ok:
        why = f"its status: {said(heard)}" if heard else "no status from it"
        print(f"busr: robot {robot} did not apply the pair within 1 s ({why})", file=sys.stderr)
        return 1
    print(f"robot {robot}: pair applied (confirmed by its {'authenticated ' if live else ''}status)")
    return 0


def run_estop(args: argparse.Namespace) -> int:
    from bus.auth_link import live_session
    from bus.can_bus import describe, estop_frame, frame
    from bus.confirm import confirm
    from bus.confirm import describe as said

    robot = robot_id(args.robot, broadcast=True)
    if args.counter is None:
        counter = RESET_DEFAULT_COUNTER if args.reset else STOP_DEFAULT_COUNTER
    else:
        counter = _counter(args.counter)
    keys = auth_keys(args) if args.reset else None  # a STOP is obeyed without authentication
    if keys and robot == 0:
        raise ConfigError("robot: a RESET of every robot (0) cannot be authenticated (one key per robot)")
    m = estop_frame(robot, ESTOP_RESET if args.reset else ESTOP_STOP, counter)
    check = None
    with opened_link(args) as link:
        if keys:
            weak = args.allow_weak_nonce
            live = live_session(link, keys.for_robot(robot), robot, keys.source, allow_weak=weak)
            m = frame(ESTOP.can_id(robot), live.session.reset(time.monotonic()))
            check = live.check
        link.send(m)
        m.timestamp, m.is_rx = time.time(), False
        print(describe(m), flush=True)
        if args.reset:  # a RESET is sent once (a second copy would be refused as a replay)
            ok, heard = confirm(link, robot, lambda h: not int(h.status["fault"]) & FAULT_ESTOP, check)
        else:  # a STOP is re-sent until every robot heard from says latched
            ok, heard = confirm(
                link, robot, lambda h: bool(int(h.status["fault"]) & FAULT_ESTOP), resend=lambda: link.send(m)
            )
    who = "every robot" if robot == 0 else f"robot {robot}"
    if not ok:
        why = f"status: {said(heard)}" if heard else "no status heard"
        what = "released its e-stop" if args.reset else "latched the STOP"
        print(f"busr: {who} not confirmed to have {what} within 1 s ({why})", file=sys.stderr)
        return 1
    robots = ", ".join(f"robot {r}" for r in sorted(heard))
    print(f"{robots}: {'released' if args.reset else 'stopped'} (confirmed by the status)")
    return 0


# ---------------------------------------------------------------------------------------- monitor


def run_monitor(args: argparse.Namespace) -> int:
    from bus.can_bus import describe, interpret
    from bus.logs import check_readable, read_log

    if args.count is not None and args.count < 1:
        raise ConfigError(f"count: must be >= 1, got {args.count}")
    check_float(args.duration, "duration", positive=True)
    if args.log:
        check_readable(args.log)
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
        with opened_link(args) as link:
            log.info(f"monitor: listening on {link_name(args)}; Ctrl-C stops")
            while end is None or time.monotonic() < end:
                msg = link.recv(timeout=0.1 if end is None else max(0.0, min(0.1, end - time.monotonic())))
                if msg is not None and show(msg):
                    break
            errors = getattr(link, "framing_errors", None)
        if errors is not None:
            print(
                f"{n} frames, {bad} with a bad CRC; serial framing errors: COBS {errors['cobs']}, "
                f"length {errors['length']}, CRC {errors['crc']}"
            )
            _print_rejects(status)
            return 0
    print(f"{n} frames, {bad} with a bad CRC")
    _print_rejects(status)
    return 0


def _print_rejects(status: dict[int, dict]) -> None:
    for robot, st in sorted(status.items()):
        print(f"robot {robot}, last status: " + reject_summary(st))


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
    output_file(args.out, "out")
    robots = new_keys(out, [robot_id(r) for r in args.robot], replace=args.replace)
    print(f"new key for robot {', '.join(map(str, robots))} in {out} (mode 0600; the keys are not shown)")
    return 0


# ---------------------------------------------------------------------------------------- node


def run_node(args: argparse.Namespace) -> int:
    from bus.serial_node import PtyPort, SerialNode
    from bus.serial_port import SerialLink, SerialOptions, check_baud

    robots = [robot_id(r) for r in (args.robot or [1])]
    check_float(args.duration, "duration", positive=True)
    check_int(args.timeout_periods, "timeout_periods", 1, 1000)
    check_baud(args.baud)
    if args.pty:
        link = PtyPort()
        port, name = link, link.name
        print(f"node on {name}: use --serial {name}", flush=True)
    else:
        link = SerialLink(SerialOptions(args.serial, args.baud))
        port, name = link.port, args.serial
    node = SerialNode(port, robots, args.receiver, args.timeout_periods)
    log.info(f"node: robots {', '.join(map(str, robots))} on {name}; Ctrl-C stops")
    try:
        node.run(args.duration)
    except KeyboardInterrupt:
        pass
    finally:
        link.close()
    print(node.summary())
    return 0


# ---------------------------------------------------------------------------------------- protocol


def run_dbc(args: argparse.Namespace) -> int:
    from busr.protocol.dbc import write_dbc

    if not 1 <= args.robots <= MAX_ROBOT:
        raise ConfigError(f"robots: {args.robots} outside 1..{MAX_ROBOT}")
    output_file(args.out, "out")
    try:
        p = write_dbc(args.out, range(1, args.robots + 1))
    except OSError as e:
        raise ConfigError(f"out: cannot write {args.out}: {e.strerror}") from None
    log.info(f"DBC for robots 1..{args.robots} written to {p}")
    return 0


def run_c(args: argparse.Namespace) -> int:
    import jinja2

    from codegen.protocol_gen import write

    output_dir(args.out, "out")
    input_dir(args.templates, "templates")
    tdir = Path(args.templates) if args.templates else None
    try:
        r = write(Path(args.out), tdir)
    except FileNotFoundError as e:
        raise ConfigError(str(e)) from None
    except jinja2.TemplateSyntaxError as e:
        raise ConfigError(f"templates: {e.filename or e.name}, line {e.lineno}: {e.message}") from None
    except jinja2.TemplateError as e:
        raise ConfigError(f"templates: a template does not render: {e.message}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"templates: a template in {args.templates} is not UTF-8 text") from None
    except OSError as e:
        raise ConfigError(f"out: cannot write {e.filename} ({e.strerror})") from None
    for t in r.overridden:
        log.warning(f"protocol c: template {t} from {tdir} (overrides the built-in one)")
    log.info(f"protocol c: wrote {', '.join(sorted(r.files))} to {args.out}")
    return 0
