"""``busr bus stream``: a scenario closed loop through a CAN bus or a serial port, optionally
paced in real time; the report and its JSON."""

from __future__ import annotations

import argparse
import math

from bus.auth_link import auth_argument, auth_keys
from bus.link_cli import link_options
from bus.realtime import Pacer
from bus.stream import StreamReport
from busr.cli.checks import check_int, json_on_stdout, output_file, write_json
from busr.cli.util import log, plural, progress
from busr.errors import ConfigError
from busr.protocol.spec import (
    CONTROL_PERIOD_US,
    DEFAULT_MAX_DELTA,
    DEFAULT_TIMEOUT_PERIODS,
    FAULT_NAMES,
    SEC_FLAG_NAMES,
    SERVO,
    STATUS,
    THRUST,
)
from busr.scenario.schema import ACTUATOR_MODES

AXIS_NAMES = ("X_I", "Y_I", "Z_I")
WD_NAMES = STATUS.signal("wd_state").choices


def register(bsub: argparse._SubParsersAction, link_arguments) -> None:
    p = bsub.add_parser(
        "stream",
        help="run a scenario closed loop through the bus or a serial port",
        description="Run a scenario closed loop; every step each robot's commands go out on the bus "
        "(a firmware-side receiver per robot, the generated C, validates them and what it accepts "
        "drives the plant) or on a serial port (to the node(s) on the line, whose status frames come "
        "back and are reported; the plant follows a local model of the line).  Prints frame counts "
        "and tracking errors, next to the same run without the bus.  --realtime paces the steps at "
        "the control period and reports deadline misses and send-time jitter.",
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
    p.add_argument(
        "--realtime",
        action="store_true",
        help="pace the steps at the control period from the monotonic clock (default: as fast as "
        "possible); reports deadline misses and send-time jitter",
    )
    p.add_argument(
        "--speed",
        type=float,
        default=1.0,
        metavar="X",
        help="with --realtime: X times real time (an emulated target whose clock runs fast)",
    )
    p.add_argument("--log", metavar="FILE", help="write the traffic as a python-can log (.blf, .asc)")
    auth_argument(p, live=False)  # the stream's nodes are simulated
    p.add_argument("--json", metavar="FILE", help="write the frame counts and metrics as JSON (- for stdout)")
    p.add_argument("--force", action="store_true", help="run even if the run is longer than 10^7 robot-steps")
    p.add_argument(
        "--compare",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="also run without the bus and print the MSE deviation (default on)",
    )
    link_arguments(p)
    p.set_defaults(handler=run_stream_cmd)


def run_stream_cmd(args: argparse.Namespace) -> int:
    from bus.logs import check_log_package, writable_suffixes
    from busr.cli.sim import check_before_run, resolve_backend, resolve_scenario

    output_file(args.json, "json", stdout=True)
    check_log_package(args.log)
    output_file(args.log, "log", suffixes=writable_suffixes())
    check_int(args.timeout_periods, "timeout_periods", 1)
    check_int(args.max_delta, "max_delta", 1, 15)
    if args.speed <= 0 or not math.isfinite(args.speed):
        raise ConfigError(f"speed: must be > 0, got {args.speed:g}")
    if args.speed != 1.0 and not args.realtime:
        raise ConfigError("speed: only with --realtime")
    cfg = resolve_scenario(args)
    b = resolve_backend(args.numeric)
    controller = args.controller or cfg.controller
    check_before_run(cfg, b, controller, args.actuators, args.force)
    check_bus_timing(cfg, args.timeout_periods)
    opts = link_options(args, many=True)
    keys = auth_keys(args)
    if keys is not None:
        for r in range(1, cfg.n + 1):
            keys.for_robot(r)  # every robot's key before the run
    with json_on_stdout(args.json) as stdout:
        report = _stream(args, cfg, controller, opts, stdout, keys)
    from bus.stream_verdict import problems

    found = problems(report)
    for line in found:
        log.error(f"bus stream: {line}")
    return 1 if found else 0


def _stream(args: argparse.Namespace, cfg, controller: str, opts, stdout, keys=None) -> StreamReport:
    from bus.logs import open_logger
    from bus.stream import run_stream
    from busr.cli.sim import resolve_backend

    pacer = Pacer(cfg.step, args.speed) if args.realtime else None
    writer = open_logger(args.log) if args.log else None
    started = (
        f"stream: {cfg.name} ({plural(cfg.steps, 'step')} x {plural(cfg.n, 'robot')}), controller "
        f"{controller}{'' if args.controller else ' (the scenario' + chr(39) + 's)'}, actuators "
        f"{args.actuators}, receiver {args.receiver}, over {_where(opts)}, "
        + (f"paced at {1e3 * cfg.step / args.speed:g} ms per step" if pacer else "as fast as possible")
    )
    try:
        with progress(cfg.steps, cfg.name) as bar:
            report = run_stream(
                cfg,
                lambda: resolve_backend(args.numeric),
                controller,
                args.actuators,
                opts,
                receiver=args.receiver,
                timeout_periods=args.timeout_periods,
                max_delta=args.max_delta,
                log=writer,
                compare=args.compare,
                progress=lambda k, n: bar.update(1),
                pacer=pacer,
                on_open=lambda: log.info(started),  # once the link is open: errors before it stay one line
                keys=keys,
            )
    finally:
        if writer is not None:
            writer.stop()
    print(format_stream_report(report, args, opts))
    if args.json:
        write_json(args.json, stream_report_dict(report, args), stdout=stdout)
    if args.log:
        log.info(f"log written to {args.log}")
    return report


def check_bus_timing(cfg, timeout_periods: int) -> None:
    """The control period in whole microseconds (the receiver's clock) and a watchdog timeout the
    receiver's 32-bit microsecond counter holds."""
    from busr.protocol.receiver import U32

    period_us = int(round(cfg.step * 1e6))
    if period_us < 1:
        raise ConfigError(
            f"simulation.step: {cfg.step:g} s is under the receiver's 1 us clock; the bus needs a longer step"
        )
    if timeout_periods * period_us > U32:
        raise ConfigError(
            f"timeout_periods: {timeout_periods} periods of {period_us} us exceed the receiver's 32-bit "
            "microsecond counter; give fewer"
        )


def _where(opts) -> str:
    if isinstance(opts, list):
        return ", ".join(map(str, opts))
    return f"{opts.interface or 'python-can config'}:{opts.channel or '-'}"


def stream_report_dict(report: StreamReport, args: argparse.Namespace) -> dict:
    """The JSON report of ``bus stream``."""
    from bus.stream_verdict import problems
    from busr.protocol.receiver import ACCEPTED, IGNORED

    c = report.counts
    pacing = report.pacing or {}
    return {
        "scenario": report.result.config.name,
        "controller": report.result.controller,
        "numeric": args.numeric,
        "actuators": report.result.actuators,
        "receiver": args.receiver,
        "authenticated": bool(getattr(args, "auth", None)),
        "steps": int(len(report.result.t)),
        "pairs": {
            "sent": c.pairs_sent,
            "applied": c.pairs_applied,
            "new_sessions": c.new_sessions,
            "resyncs": c.resyncs,
            "by_robot": {
                str(r): {
                    "line": rc.line,
                    "sent": rc.pairs_sent,
                    "applied": rc.pairs_applied,
                    "frames_accepted": rc.accepted,
                    "frames_rejected": rc.rejected,
                }
                for r, rc in sorted(c.robots.items())
            },
        },
        "delivered": not problems(report),
        "problems": problems(report),
        "realtime": report.pacing is not None,
        "period_us": pacing.get("period_us", CONTROL_PERIOD_US),
        "speed": pacing.get("speed"),
        "deadline_misses": pacing.get("deadline_misses"),
        "jitter_us": pacing.get("jitter_us"),
        "frames": {
            "commands_sent": c.commands_sent,
            "accepted": c.accepted,
            "rejected": c.rejected,
            "rejected_by_reason": c.rejected_by_reason(),
            "ignored": c.ignored,
            "control": {
                name: {"accepted": r[ACCEPTED], "rejected": sum(r) - r[ACCEPTED] - r[IGNORED]}
                for name, r in c.control.items()
            },
            "clipped": c.clipped,
            "status_received": c.status_received,
            "status_crc_errors": c.status_crc_errors,
        },
        "status": {str(k): v for k, v in c.status.items()},
        "sec_status": {str(k): {n: v for n, v in s.items() if n != "nonce"} for k, s in c.sec_status.items()},
        "serial": report.link,
        "metrics": report.metrics.to_dict(),
        "metrics_without_bus": report.reference.to_dict() if report.reference else None,
        "wall_time_s": report.elapsed_s,
    }


def _sec_text(sec: dict | None) -> str:
    if not sec:
        return ""
    flags = "|".join(n for b, n in SEC_FLAG_NAMES.items() if int(sec["flags"]) & b) or "-"
    return f" mac {sec['rej_mac']} noauth {sec['rej_noauth']} (security {flags})"


def _flags(v: int) -> str:
    return "|".join(n for b, n in FAULT_NAMES.items() if int(v) & b) or "-"


def _device_lines(link: dict, counts) -> list[str]:
    lines = []
    for line in link["lines"]:
        fe = line["framing_errors"]
        who = "every robot" if line["robots"] == "all" else "robot " + ", ".join(map(str, line["robots"]))
        lines.append(
            f"Serial {line['port']} ({who}): {line['bytes_sent']} bytes sent; framing errors in what came "
            f"back: COBS {fe['cobs']}, length {fe['length']}, CRC {fe['crc']}"
        )
    if not link["devices"]:
        lines.append("  no status frame from any device on the line")
    for robot, d in link["devices"].items():
        rej = d["rejects_during_stream"]
        after = d["watchdog_after_stream"] or "no status frame after the stream"
        rc = counts.robots.get(int(robot))
        if rc is None or not rc.pairs_sent:
            verdict = "no pairs were sent to it"
        elif d["accepted_everything"]:
            verdict = "every pair accepted"
        else:
            verdict = "NOT every pair accepted (see below)"
        lines.append(
            f"  device robot {robot}: {d['status_frames']} status frames ({d['crc_errors']} bad CRC); "
            f"while streaming {d['active_during_stream']} of {d['during_stream']} ACTIVE, "
            f"{d['expired_during_stream']} EXPIRED, flags {'|'.join(d['flags_during_stream']) or '-'}, "
            f"new rejects length {rej['rej_length']} crc {rej['rej_crc']} counter {rej['rej_counter']} "
            f"range {rej['rej_range']} pair {rej['rej_pair']}: {verdict}; after the stream: watchdog {after}"
        )
    return lines


def _robot_lines(c, n: int, serial: bool) -> list[str]:
    lines = []
    for robot in range(1, n + 1):
        rc = c.robots.get(robot)
        if rc is None or not rc.pairs_sent:
            lines.append(f"  robot {robot}: no line carries its frames (the local model alone drives it)")
            continue
        rej = ", ".join(f"{k} {v}" for k, v in rc.rejected.items()) or "none"
        lines.append(
            f"  robot {robot}{' on ' + rc.line if rc.line else ''}: {rc.pairs_sent} pairs sent, "
            f"{rc.pairs_applied} applied; command frames {rc.accepted} accepted, rejected {rej}"
        )
    return lines


def format_stream_report(report: StreamReport, args: argparse.Namespace, opts) -> str:
    from bus.stream import max_mse_deviation

    r, m, c, ref = report.result, report.metrics, report.counts, report.reference
    cfg = r.config
    serial = isinstance(opts, list)
    rej = ", ".join(f"{k} {v}" for k, v in c.rejected_by_reason().items()) or "none"
    node = "the line's local model" if serial else "a node"
    applied_by = "by the line's local model" if serial else "by the nodes"
    lines = [
        f"{cfg.name} through {'serial' if serial else 'the bus'} ({_where(opts)}): "
        f"{plural(cfg.n, 'robot')}, {plural(len(r.t), 'step')} at h = {cfg.step:g} s, "
        f"controller {r.controller}, numeric {args.numeric}, actuators {r.actuators}, "
        f"receiver {args.receiver}, {'authenticated (AES-128-CMAC)' if args.auth else 'plain E2E'}",
        "",
        f"Pairs: {c.pairs_sent} sent, {c.pairs_applied} applied {applied_by}"
        + (f" ({c.new_sessions} new sessions after MCU resets)" if c.new_sessions else "")
        + (f", {c.resyncs} resynchronisations (AUTH_SYNC) by the host" if c.resyncs else ""),
        *_robot_lines(c, cfg.n, serial),
        f"Frames: {c.commands_sent} command frames sent, {c.accepted} accepted, {c.rejected} rejected "
        f"({rej}) by {node}; {c.ignored} seen by a node but addressed to another robot"
        + "".join(
            f"; {name} {sum(v)} sent, {v[0]} accepted (counted apart)"
            for name, v in sorted(c.control.items())
        ),
        f"Encoder: {c.clipped} commanded values clipped to the bus range "
        f"(thrust 0..{THRUST.values[0].physical(THRUST.values[0].raw_max):g} N, "
        f"servo +-{SERVO.values[0].physical(SERVO.values[0].raw_max):g} rad)",
    ]
    if serial:
        lines += _device_lines(report.link, c)
    else:
        lines.append(
            f"Status: {c.status_received} status frames from the MCUs ({c.status_crc_errors} with a bad CRC)"
        )
        for robot, st in sorted(c.status.items()):
            lines.append(
                f"  robot {robot}: watchdog {WD_NAMES.get(int(st['wd_state']), '?')}, faults "
                f"{_flags(st['fault'])}, rejected length {st['rej_length']} crc {st['rej_crc']} counter "
                f"{st['rej_counter']} range {st['rej_range']} pair {st['rej_pair']}"
                + _sec_text(c.sec_status.get(robot))
            )
    if report.pacing:
        pc, j = report.pacing, report.pacing["jitter_us"]
        lines.append(
            f"Real time: {pc['steps_paced']} steps paced every {pc['period_us'] / 1e3:g} ms"
            + (f" ({pc['speed']:g} x real time)" if pc["speed"] != 1.0 else "")
            + f"; {plural(pc['deadline_misses'], 'deadline miss', 'deadline misses')} (frames a whole "
            f"period late); send-time jitter p50 {j['p50']:.0f} us, p99 {j['p99']:.0f} us, "
            f"max {j['max']:.0f} us"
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
    from bus.stream_verdict import problems

    found = problems(report)
    lines.append(
        "Delivered: every pair sent was applied" + (" and every node confirmed it" if serial else "")
        if not found
        else "NOT delivered: " + "; ".join(found)
    )
    lines.append(f"Wall time {report.elapsed_s:.1f} s")
    return "\n".join(lines)
