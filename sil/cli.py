"""``busr sil``: closed-loop software-in-the-loop runs of the generated C against the reference."""

from __future__ import annotations

import argparse
import math
from typing import Any

from busr.analysis.ranges import check_fixed_limits
from busr.cli.checks import check_int, input_file, json_on_stdout, output_file, write_json
from busr.cli.util import Default, is_default, log, plural, progress
from busr.errors import ConfigError
from busr.numeric.backends import make_backend
from busr.scenario.files import shipped_scenarios
from busr.sim.budget import check_run_size
from sil.matrix import (
    ALL_ACTUATORS,
    ALL_CONTROLLERS,
    ALL_NUMERICS,
    Job,
    expand,
    job_config,
    make_jobs,
    run_jobs,
)
from sil.result import CALL_MODES, RunResult

MAX_JOBS = 256


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "sil",
        help="prove the generated C bit-exact against the Python reference, closed loop",
        description=(
            "Build the generated C (host, cffi), drive the float64 plant with it and step the Python "
            "reference in lockstep on the same typed inputs; every output and state field of every "
            "robot and step is compared as raw bits.  Exits 1 on the first difference."
        ),
    )
    p.add_argument(
        "--scenario",
        default=Default("all"),
        help=f"shipped scenario ({', '.join(shipped_scenarios())}) or all",
    )
    p.add_argument("--config", metavar="FILE", help="a scenario TOML file instead of --scenario")
    p.add_argument("--numeric", default=Default("all"), help="f64, f32, fixed, qF or all (= f64, f32, fixed)")
    p.add_argument("--controller", default=Default("all"), help="adrc, pid or all")
    p.add_argument("--actuators", default=Default("all"), help="ideal, limited or all")
    p.add_argument(
        "--call",
        choices=CALL_MODES,
        default="batch",
        help="C entry point: batch (all robots in one call, default) or single (one call per robot)",
    )
    p.add_argument("--steps", type=int, metavar="N", help="stop each run after N steps")
    p.add_argument("--keep-going", action="store_true", help="finish a run after a mismatch (count them all)")
    p.add_argument(
        "--jobs", type=int, default=None, metavar="N", help="worker processes (default: 2, at most the cores)"
    )
    p.add_argument("--json", metavar="FILE", help="write the counts and every run as JSON (- for stdout)")
    p.add_argument(
        "--junit",
        metavar="FILE",
        help="write JUnit XML: one test case per run, the first mismatch as its failure message",
    )
    p.add_argument("--force", action="store_true", help="run even if a run is longer than 10^7 robot-steps")
    p.set_defaults(handler=main)


def _row(r: RunResult) -> str:
    return (
        f"  {r.scenario:<10} {r.numeric:<5} {r.controller:<4} {r.actuators:<8} "
        f"{plural(r.robots, 'robot'):>9} {plural(r.steps, 'step'):>11} "
        f"{plural(r.values_compared, 'value'):>16} "
        f"{plural(r.mismatches, 'mismatch'):>15} {plural(r.fault_steps, 'fault'):>11} {r.seconds:6.1f} s"
    )


def _selection(value: str, every: tuple[str, ...] | list[str], option: str) -> list[str]:
    chosen = expand(value, every, option)
    if not chosen:
        raise ConfigError(f"{option}: nothing selected; give {', '.join(every)} or all")
    return chosen


def check_jobs(jobs: list[Job], force: bool) -> None:
    """Before anything is built: every config loads, fits its numeric type and the budget."""
    for job in jobs:
        cfg = job_config(job)
        check_run_size(cfg, max_steps=job.max_steps, force=force)
        check_fixed_limits(cfg, make_backend(job.numeric))


def main(args: argparse.Namespace) -> int:
    check_int(args.steps, "steps", 1)
    check_int(args.jobs, "jobs", 1, MAX_JOBS)
    output_file(args.json, "json", stdout=True)
    output_file(args.junit, "junit")
    input_file(args.config, "config")
    jobs = make_jobs(
        _selection(args.scenario, shipped_scenarios(), "scenario"),
        _selection(args.numeric, ALL_NUMERICS, "numeric"),
        _selection(args.controller, ALL_CONTROLLERS, "controller"),
        _selection(args.actuators, ALL_ACTUATORS, "actuators"),
        config_file=args.config,
        call=args.call,
        max_steps=args.steps,
        keep_going=args.keep_going,
    )
    check_jobs(jobs, args.force)
    with json_on_stdout(args.json) as stdout:
        print(f"busr sil: {plural(len(jobs), 'run')}, host build, {args.call} calls")
        log.info(describe_matrix(args, jobs))
        total = sum(j.steps() for j in jobs)
        with progress(total, "busr sil") as bar:

            def show(r: RunResult) -> None:
                bar.clear()
                print(_row(r), flush=True)

            def steps(done: int) -> None:
                bar.update(done - bar.n)

            results, wall = run_jobs(jobs, args.jobs, on_result=show, on_steps=steps)
        summary = report(results, wall)
        if args.json:
            write_json(args.json, summary, stdout=stdout)
    if args.junit:
        from sil.junit import write_junit

        write_junit(args.junit, "busr sil", "busr.sil", results)
        log.info(f"JUnit report written to {args.junit}")
    return 1 if summary["mismatches"] else 0


def describe_matrix(args: argparse.Namespace, jobs: list[Job]) -> str:
    """What runs, saying which choices are defaults: no silent ``all``."""

    def axis(label: str, value: str, chosen: list[str]) -> str:
        names = list(dict.fromkeys(chosen))
        return f"{label if len(names) > 1 else label.rstrip('s')} {', '.join(names)}" + (
            " (all: the default)" if is_default(value) else ""
        )

    scen = [args.config] if args.config else [j.scenario for j in jobs]
    return "; ".join(
        (
            axis("scenarios", "file" if args.config else args.scenario, scen),
            axis("numerics", args.numeric, [j.numeric for j in jobs]),
            axis("controllers", args.controller, [j.controller for j in jobs]),
            axis("actuators", args.actuators, [j.actuators for j in jobs]),
            f"first {plural(args.steps, 'step')} of each" if args.steps else "every step",
        )
    )


def report(results: list[RunResult], wall: float) -> dict[str, Any]:
    """Print the totals and the first mismatch of the runs; returns their ``summarise``."""
    summary = summarise(results, wall)
    print(
        f"compared {plural(summary['steps'], 'step')} ({plural(summary['robot_steps'], 'robot-step')}), "
        f"{plural(summary['values_compared'], 'value')}: {summary['mismatches']} differed ({wall:.1f} s)"
    )
    first = next((r.first_mismatch for r in results if r.first_mismatch), None)
    if first is not None:
        print(f"first mismatch: {first.describe()}")
    return summary


def summarise(results: list[RunResult], wall: float) -> dict[str, Any]:
    """Totals over the runs, plus every run and the first mismatch."""
    first = next((r.first_mismatch for r in results if r.first_mismatch), None)
    return {
        "steps": sum(r.steps for r in results),
        "robot_steps": sum(r.steps * r.robots for r in results),
        "values_compared": sum(r.values_compared for r in results),
        "mismatches": sum(r.mismatches for r in results),
        "first_mismatch": _json_values(first.to_dict()) if first else None,
        "wall_seconds": round(wall, 3),
        "runs": [_json_values(r.to_dict()) for r in results],
    }


def _json_values(d: dict[str, Any]) -> dict[str, Any]:
    """A mismatch may hold a NaN or an infinity (the value that differed, next to its bits):
    written as text (``"nan"``), so that the JSON stays strict."""
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            v = _json_values(v)
        elif isinstance(v, float) and not math.isfinite(v):
            v = repr(v)
        out[k] = v
    return out
