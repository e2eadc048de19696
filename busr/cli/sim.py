"""``busr sim``: run a scenario closed loop and report the paper's metrics (Tables 3-5)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from busr.analysis.ranges import check_fixed_limits, check_fixed_params, fixed_overflow_error
from busr.cli.checks import input_file, json_on_stdout, output_dir, output_file, write_json
from busr.cli.util import log, progress
from busr.errors import ConfigError
from busr.numeric.backends import Backend, Fixed, make_backend
from busr.scenario.files import load_scenario, shipped_scenarios
from busr.scenario.parse import load_config
from busr.scenario.schema import ACTUATOR_MODES, Config
from busr.sim.budget import check_run_size
from busr.sim.metrics import ALL_PAIRS_MAX, SETTLE_FACTOR, SETTLE_FLOOR, Metrics, compute_metrics
from busr.sim.simulate import SimResult, simulate

AXIS_NAMES = ("X_I", "Y_I", "Z_I")
WIDE_TABLE_ROBOTS = 16  # above, the tables show the worst and the mean robot instead of every robot
Window = tuple[float, float] | None


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sim",
        help="simulate a scenario and print tracking/formation errors",
        description="Simulate a formation scenario closed loop (float64 plant, RK4) and print the "
        "paper's metrics: mean square tracking error per robot and axis over t >= metrics_start "
        "(Tables 3/4), pairwise formation distance error, Euclidean error stats (Table 5).",
    )
    add_scenario_arguments(p)
    p.add_argument("--json", metavar="FILE", help="write the metrics as JSON (- for stdout)")
    p.add_argument(
        "--plot",
        metavar="DIR",
        help="write the figures of the paper's Figures 10-14 (15-19 for spiral) into DIR, PNG and PDF; "
        "runs the other controller too, for the VS-C-POV-ADRC / VS-POP-PID comparisons",
    )
    p.add_argument(
        "--compare",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="with --plot: run the other controller too and overlay it (--no-compare: this controller "
        "only, axes scaled to it)",
    )
    p.add_argument(
        "--window",
        nargs=2,
        type=float,
        metavar=("T0", "T1"),
        help="with --plot: show only t = T0..T1 s, axes scaled to it (default: the whole run, axes "
        "scaled to the steady state, the transient in insets)",
    )
    p.set_defaults(handler=run)


def add_scenario_arguments(p: argparse.ArgumentParser) -> None:
    """SCENARIO | --config FILE, --controller, --numeric, --actuators (shared with other commands)."""
    names = ", ".join(shipped_scenarios(examples=True))
    p.add_argument("scenario", nargs="?", help=f"shipped scenario: {names}")
    p.add_argument("--config", metavar="FILE", help="a scenario TOML file of your own (docs/config.md)")
    p.add_argument("--controller", choices=("adrc", "pid"), help="default: the scenario's (adrc)")
    p.add_argument("--numeric", default="f64", help="f64 | f32 | fixed | qF (F fractional bits), default f64")
    p.add_argument("--actuators", choices=ACTUATOR_MODES, help="default: the scenario's (ideal)")
    p.add_argument("--force", action="store_true", help="run even if the run is longer than 10^7 robot-steps")


def resolve_scenario(args: argparse.Namespace) -> Config:
    """The Config named by SCENARIO or --config."""
    if args.scenario and args.config:
        raise ConfigError("scenario: give either SCENARIO or --config FILE, not both")
    if args.config:
        input_file(args.config, "config")
        return load_config(args.config)
    if not args.scenario:
        raise ConfigError(
            f"scenario: missing (one of {', '.join(shipped_scenarios(examples=True))}, or --config FILE)"
        )
    if args.scenario.endswith(".toml"):
        input_file(args.scenario, "scenario")
        return load_config(args.scenario)
    return load_scenario(args.scenario)


def resolve_backend(name: str) -> Backend:
    try:
        return make_backend(name)
    except ValueError as e:
        raise ConfigError(f"numeric: {e}") from None


def check_before_run(cfg: Config, b: Backend, controller: str, actuators: str, force: bool) -> None:
    """Everything about a recorded run that can be refused before it starts."""
    check_run_size(cfg, force=force, records=True)
    check_fixed_limits(cfg, b)
    check_fixed_params(cfg, b, controller, actuators)


def run_scenario(cfg: Config, b: Backend, controller: str, actuators: str) -> SimResult:
    """Simulate with a progress bar (shown when the run takes over a second, not with -q)."""
    check_fixed_limits(cfg, b)
    with progress(cfg.steps, f"{cfg.name} {controller}") as bar:
        result = simulate(cfg, b, controller, actuators, progress=lambda k, n: bar.update(1))
    if isinstance(b, Fixed) and b.saturations:
        raise fixed_overflow_error(cfg, b, controller, actuators)
    return result


def run(args: argparse.Namespace) -> int:
    output_file(args.json, "json", stdout=True)
    window = plot_window(args)
    output_dir(args.plot, "plot")
    cfg = resolve_scenario(args)
    b = resolve_backend(args.numeric)
    controller = args.controller or cfg.controller
    actuators = args.actuators or cfg.actuators
    check_window(window, cfg)
    check_before_run(cfg, b, controller, actuators, args.force)
    with json_on_stdout(args.json) as stdout:
        result = run_scenario(cfg, b, controller, actuators)
        m = compute_metrics(result)
        print(format_report(result, m, args.numeric))
        if args.json:
            write_json(args.json, report_dict(result, m, args.numeric), stdout=stdout)
        if args.plot:
            plot(args, cfg, result, window)
    return 0


def plot_window(args: argparse.Namespace) -> Window:
    """--plot and --window checked before anything runs."""
    from busr.cli.plot import FIGURES

    if args.window and not args.plot:
        raise ConfigError("window: only with --plot DIR")
    if args.plot and Path(args.plot).suffix.lower() in (".png", ".pdf", ".svg"):
        raise ConfigError(f"plot: {args.plot}: give a folder, the figures are {len(FIGURES)} files each")
    if not args.window:
        return None
    t0, t1 = args.window
    if not (math.isfinite(t0) and math.isfinite(t1) and 0 <= t0 < t1):
        raise ConfigError(f"window: need 0 <= T0 < T1, both finite, got {t0:g} {t1:g}")
    return t0, t1


def check_window(window: Window, cfg: Config) -> None:
    """The window starts before the end of the run and holds at least two samples to draw."""
    if window is None:
        return
    t0, t1 = window
    end = (cfg.steps - 1) * cfg.step
    if t0 > end:
        raise ConfigError(f"window: T0 = {t0:g} s is after the last sample of the run (t = {end:g} s)")
    first, last = math.ceil(t0 / cfg.step - 1e-9), min(cfg.steps - 1, math.floor(t1 / cfg.step + 1e-9))
    if last - first + 1 < 2:
        raise ConfigError(
            f"window: {t0:g}..{t1:g} s holds fewer than two samples (one every {cfg.step:g} s); widen it"
        )


def plot(args: argparse.Namespace, cfg: Config, result: SimResult, window: Window) -> None:
    """The figures, with the other controller run for the comparisons."""
    from busr.cli.plot import FIGURES, FORMATS, label, write_figures

    runs = {result.controller: result}
    other = "pid" if result.controller == "adrc" else "adrc"
    if args.compare:
        log.info(
            f"plot: also running {label(other)} ({other}) on {cfg.name} with numeric {args.numeric}, "
            f"{result.actuators} actuators, for the comparison figures (--no-compare: leave it out)"
        )
        runs[other] = run_scenario(cfg, resolve_backend(args.numeric), other, result.actuators)
    try:
        write_figures(runs, args.plot, window)
    except OSError as e:
        raise ConfigError(f"plot: cannot write into {args.plot}: {e.strerror}") from None
    log.info(f"plot: wrote {', '.join(FIGURES)} ({' + '.join(FORMATS)}) into {args.plot}")


def report_dict(r: SimResult, m: Metrics, numeric: str) -> dict:
    """The JSON report (SI units)."""
    d = {
        "scenario": r.config.name,
        "controller": r.controller,
        "numeric": numeric,
        "numeric_format": r.numeric,
        "actuators": r.actuators,
        "duration": r.config.duration,
        "step": r.config.step,
        "steps": int(len(r.t)),
    }
    d.update(m.to_dict())
    if r.config.comms is not None and r.neighbours_used is not None:  # [comms]: absent keeps the report
        d["neighbours_used_mean"] = [float(x) for x in r.neighbours_used.mean(axis=0)]
    return d


def transient_note(m: Metrics) -> list[str]:
    """A line when the run converges only after ``metrics_start`` (``busr.sim.metrics.settling_time``)."""
    if not m.transient_in_metrics:
        return []
    return [
        f"Note: still converging until t = {m.settling_time:g} s, after metrics_start = "
        f"{m.metrics_start:g} s, so these metrics include the transient (settled: the worst tracking "
        f"and formation errors stay within {SETTLE_FACTOR:g} x their envelope over the last quarter of "
        f"the run, at least {100 * SETTLE_FLOOR:g} cm); metrics_start = {m.settling_time:g} measures the "
        "settled run"
    ]


def format_report(r: SimResult, m: Metrics, numeric: str) -> str:
    cfg = r.config
    lines = [
        f"{cfg.name}: {cfg.n} robots, {cfg.duration:g} s at h = {cfg.step:g} s, controller {r.controller}, "
        f"numeric {numeric}"
        + (f" ({r.numeric})" if r.numeric != numeric else "")
        + f", actuators {r.actuators}",
        "",
        f"Mean square tracking error over t >= {m.metrics_start:g} s (m^2)",
    ]
    wide = cfg.n > WIDE_TABLE_ROBOTS
    if wide:
        mse = np.array(m.mse)
        worst = np.argmax(mse, axis=0)
        lines.append(f"  along{'worst robot':>16}{'max':>12}{'mean':>12}")
        for a, name in enumerate(AXIS_NAMES):
            who = f"robot {worst[a] + 1}"
            lines.append(f"  {name:<5}{who:>16}{mse[worst[a], a]:12.3e}{mse[:, a].mean():12.3e}")
    else:
        lines.append("  along" + "".join(f"{'robot ' + str(i + 1):>12}" for i in range(cfg.n)))
        for a, name in enumerate(AXIS_NAMES):
            lines.append(f"  {name:<5}" + "".join(f"{m.mse[i][a]:12.3e}" for i in range(cfg.n)))
    pairs = "" if cfg.n <= ALL_PAIRS_MAX else " (pairs that hear each other)"
    lines += [
        "",
        f"Formation distance error over t >= {m.metrics_start:g} s{pairs}: "
        f"RMS {m.formation_error_rms:.4f} m, max {m.formation_error_max:.4f} m",
        *transient_note(m),
        "",
        f"{'Errors over t >= ' + format(m.metrics_start, 'g') + ' s (m)':<34}"
        + "      min       max    median",
    ]
    stats = list(enumerate(m.tracking_error_stats))
    if wide:  # the robot with the largest error, and the median robot
        order = sorted(stats, key=lambda s: s[1]["max"])
        stats = [order[len(order) // 2], order[-1]]
    rows = [(f"robot {i + 1} Euclidean trajectory", s) for i, s in stats]
    rows.append(("formation distance error", m.formation_error_stats))
    for label, s in rows:
        lines.append(f"  {label:<32}{s['min']:9.4f} {s['max']:9.4f} {s['median']:9.4f}")
    if r.actuators == "limited":
        lines += [
            "",
            f"Actuator limits: a thruster saturated in {100 * m.saturated_fraction:.2f} % of robot-steps, "
            f"peak unallocated force {m.unallocated_peak:.3f} N",
        ]
    if m.fault_steps:
        lines.append(f"Faults: {m.fault_steps} robot-steps gave the safe output (zero thrust)")
    if cfg.comms is not None and r.neighbours_used is not None:
        heard = [len(row) for row in cfg.hears]
        used = r.neighbours_used.mean(axis=0)
        each = [f"robot {i + 1} {u:.2f} of {k}" for i, (u, k) in enumerate(zip(used, heard, strict=True))]
        lines += ["", f"Links ({cfg.comms.method} messages): neighbours used on average " + ", ".join(each)]
    return "\n".join(lines)
