"""``busr comms sweep`` and ``busr comms margin``: formation tracking under imperfect links."""

from __future__ import annotations

import argparse
from pathlib import Path

from busr.analysis.comms_sweep import LATENCIES, LOSSES, METHODS, SCENARIOS, T0, margins, sweep
from busr.analysis.delay_margin import check_scan_size
from busr.cli.checks import (
    check_float,
    check_int,
    comma_list,
    json_on_stdout,
    output_dir,
    output_file,
    write_json,
)
from busr.cli.sim import resolve_backend
from busr.cli.util import log, progress
from busr.errors import ConfigError
from busr.scenario.comms import TIME_TOL
from busr.scenario.files import load_scenario, shipped_scenarios


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("comms", help="formation tracking under link delay, loss and switching topologies")
    cs = p.add_subparsers(dest="comms_command", required=True, metavar="COMMAND")
    s = cs.add_parser(
        "sweep",
        help="sweep latency x loss x method over scenarios; JSON and heat maps",
        description="Run every scenario with a [comms] table of each latency, loss and method (all runs "
        "side by side in one batch), and measure the formation distance error (RMS, max) and the mean "
        "square tracking error over t >= --t0.  Methods: position (the paper's: the last received "
        "position), error (a neighbour broadcasts its error against its reference, stamped), "
        "discounted (error, weights a_ij T / (T + age), T = 1 s).",
    )
    floats = _numbers
    s.add_argument("--scenarios", default=",".join(SCENARIOS), help="shipped scenarios, comma-separated")
    s.add_argument("--latencies", type=floats, default=list(LATENCIES), help="s, comma-separated")
    s.add_argument("--losses", type=floats, default=list(LOSSES), help="lost shares, comma-separated")
    s.add_argument("--methods", default=",".join(METHODS), help=f"comma-separated: {', '.join(METHODS)}")
    s.add_argument("--period", type=float, default=0.2, help="broadcast period of every robot (s)")
    s.add_argument("--jitter", type=float, default=0.0, help="uniform extra latency in [0, jitter] (s)")
    s.add_argument("--burst-length", type=float, help="mean messages per loss burst (Gilbert-Elliott); "
                   "default: independent losses")  # fmt: skip
    s.add_argument("--max-age", type=float, default=3.0, help="messages older than this drop out (s)")
    s.add_argument("--seed", type=int, default=0, help="seed of the link model")
    s.add_argument("--numeric", default="f64", help="f64 | f32 | fixed | qF")
    s.add_argument("--t0", type=float, default=T0, help="metrics over t >= t0 (s)")
    s.add_argument("--json", metavar="FILE", help="write the sweep as JSON (- for stdout)")
    s.add_argument("--plot", metavar="DIR", help="write a heat map per scenario into DIR (PNG and PDF)")
    s.set_defaults(handler=run_sweep)
    m = cs.add_parser(
        "margin",
        help="delay margins of a scenario's consensus loop",
        description="The delay margins of eq. 23 on single integrators for the scenario's graph and k1: "
        "every term delayed (the classical bound), only the neighbours' terms delayed (what messages "
        "do), and the same with the TD's lag 1 / td_speed (busr.analysis.delay_margin).",
    )
    names = ", ".join(shipped_scenarios(examples=True))
    m.add_argument("scenario", nargs="+", help=f"shipped scenarios: {names}")
    m.set_defaults(handler=run_margin)


def _numbers(text: str) -> list[float]:
    """A comma-separated list of numbers (argparse type); an empty entry is refused."""
    try:
        items = comma_list(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    try:
        return [float(x) for x in items]
    except ValueError:
        raise argparse.ArgumentTypeError(f"give comma-separated numbers, got {text!r}") from None


def _check(args: argparse.Namespace) -> tuple[list[str], list[str]]:
    output_file(args.json, "json", stdout=True)
    output_dir(args.plot, "plot")
    names = comma_list(args.scenarios, "scenarios")
    methods = comma_list(args.methods, "methods")
    for x in methods:
        if x not in METHODS:
            raise ConfigError(f"methods: unknown method {x!r}; use {', '.join(METHODS)}")
    if not names or not methods or not args.latencies or not args.losses:
        raise ConfigError("scenarios: give at least one scenario, method, latency and loss")
    for x in args.latencies:
        check_float(x, "latencies", lo=0.0)
    for x in args.losses:
        if not 0 <= x < 1:
            raise ConfigError(f"losses: must be in [0, 1), got {x!r}")
    check_float(args.period, "period", positive=True)
    check_float(args.max_age, "max-age", positive=True)
    check_float(args.burst_length, "burst-length", lo=1.0)
    check_float(args.jitter, "jitter", lo=0.0)
    check_int(args.seed, "seed", 0)
    check_float(args.t0, "t0", lo=0.0)
    resolve_backend(args.numeric)
    return names, methods


def run_sweep(args: argparse.Namespace) -> int:
    names, methods = _check(args)
    scenarios = {n: load_scenario(n) for n in names}
    for n, c in scenarios.items():
        check_scan_size(c.n, n)  # the margins of every scenario head the report
        if args.period < c.step - TIME_TOL:
            raise ConfigError(
                f"period: {args.period:g} s is faster than the control step {c.step:g} s of {n}; a robot "
                "broadcasts at most once a step (use a period >= simulation.step)"
            )
        if args.t0 > c.duration - c.step:  # the last sample is at duration - step
            raise ConfigError(f"t0: {args.t0:g} s leaves nothing of {n} ({c.duration:g} s) to measure")
    comms = {"period": args.period, "jitter": args.jitter, "burst_length": args.burst_length,
             "max_age": args.max_age, "seed": args.seed}  # fmt: skip
    runs = len(scenarios) * (1 + len(methods) * len(args.latencies) * len(args.losses))
    log.info("comms sweep: %d runs (%s)", runs, ", ".join(names))
    with json_on_stdout(args.json) as stdout:
        steps = max(c.steps for c in scenarios.values())
        with progress(steps, "sweep") as bar:
            result = sweep(scenarios, latencies=args.latencies, losses=args.losses, methods=methods,
                           numeric=args.numeric, t0=args.t0, progress=lambda k, n: bar.update(1),
                           **comms)  # fmt: skip
        result["method_settings"] = {m: METHODS[m] for m in methods}
        print(format_sweep(result))
        if args.json:
            write_json(args.json, result, stdout=stdout)
        if args.plot:
            from busr.cli.comms_plot import heatmaps

            for p in heatmaps(result, Path(args.plot)):
                log.info("wrote %s", p)
    return 0


def format_sweep(result: dict) -> str:
    """Per scenario and method: formation error max (m) by latency (columns) and loss (rows)."""
    lines = []
    lat = result["latencies"]
    for name, sc in result["scenarios"].items():
        mg = sc["margins"]
        ideal = sc["ideal"]
        lines.append(
            f"{name}: ideal links formation error max {ideal['formation_error_max']:.4f} m, mean MSE "
            f"{ideal['mse_mean']:.2e} m^2 (t >= {result['t0']:g} s); full-delay margin "
            f"{_s(mg['full_delay'])}, neighbour-delay margin {_s(mg['neighbour_delay'])}"
        )
        for m in result["methods"]:
            lines.append(f"  {m:<11} loss\\latency " + " ".join(f"{x:>7g}" for x in lat))
            for loss in result["losses"]:
                row = [c for c in sc["cells"] if c["method"] == m and c["loss"] == loss]
                row.sort(key=lambda c: c["latency"])
                vals = ["   div." if c["diverged"] else f"{c['formation_error_max']:7.4f}" for c in row]
                lines.append(f"  {'':<11} {100 * loss:>4.0f} %       " + " ".join(vals))
    return "\n".join(lines)


def _s(v: float | None) -> str:
    return "none (delay-independent)" if v is None else f"{v:.3f} s"


def run_margin(args: argparse.Namespace) -> int:
    cfgs = {name: load_scenario(name) for name in args.scenario}
    for cfg in cfgs.values():
        check_scan_size(cfg.n, cfg.name)  # before the first is printed
    for name, cfg in cfgs.items():
        mg = margins(cfg)
        print(
            f"{name}: k1 = {cfg.adrc['k1'][0]:g}; every term delayed: tau < {_s(mg['full_delay'])}; "
            f"neighbours only: {_s(mg['neighbour_delay'])}; with the TD lag "
            f"{1.0 / cfg.adrc['td_speed'][0]:g} s: {_s(mg['neighbour_delay_td_lag'])}"
        )
    return 0
