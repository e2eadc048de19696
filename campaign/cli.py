"""``busr campaign``: randomised closed-loop SIL over the configuration space, on Dask."""

from __future__ import annotations

import argparse
import re
from pathlib import Path
from typing import Any

from busr.cli.checks import check_int, json_on_stdout, output_dir, output_file, write_json
from busr.cli.util import log, plural, progress
from busr.errors import ConfigError
from campaign.distributed import DEFAULT_CHUNK, check_scheduler

_SCHEDULER = re.compile(r"^(tcp|tls|inproc|ucx)://[^\s:]+(:\d+)?$")


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "campaign",
        help="random configurations, closed-loop SIL bit for bit, C coverage, on Dask",
        description=(
            "Draw random scenarios from the documented ranges (robots, graphs, formation, headings, "
            "offsets, gains, currents, actuators, controllers, numerics, faults), validate them (graphs "
            "without a path from the leader must be refused), run every valid one closed loop against the "
            "generated C with every output and state bit compared, in chunks on a Dask cluster.  A failing "
            "run is written out as a scenario TOML with its replay command and step, and shrunk."
        ),
    )
    p.add_argument("--runs", type=int, default=100, help="runs to execute")
    p.add_argument("--seed", type=int, default=1, help="campaign seed: the same seed draws the same runs")
    p.add_argument("--chunk", type=int, default=DEFAULT_CHUNK, help="runs per Dask task")
    p.add_argument(
        "--scheduler", metavar="tcp://HOST:PORT", help="a running Dask scheduler (default: a LocalCluster)"
    )
    p.add_argument("--workers", type=int, default=2, help="LocalCluster worker processes")
    p.add_argument(
        "--coverage",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="instrumented builds (gcc --coverage -O0) and line and branch coverage of the generated C; "
        "--no-coverage runs the -O2 builds of busr sil instead",
    )
    p.add_argument("--max-steps", type=int, metavar="N", help="cut every run after N steps")
    p.add_argument(
        "--failures",
        metavar="DIR",
        default="campaign-failures",
        help="where failing runs are written (scenario TOML with replay command and step)",
    )
    p.add_argument("--no-shrink", action="store_true", help="do not shrink failing runs")
    p.add_argument("--json", metavar="FILE", help="write the results as JSON (- for stdout)")
    p.set_defaults(handler=main)


def main(args: argparse.Namespace) -> int:
    check_int(args.runs, "runs", 1)
    check_int(args.chunk, "chunk", 1)
    check_int(args.workers, "workers", 1, 256)
    check_int(args.max_steps, "max_steps", 1)
    check_int(args.seed, "seed", 0, 2**63 - 1)
    if args.scheduler is not None and not _SCHEDULER.match(args.scheduler):
        raise ConfigError(f"scheduler: expected tcp://HOST:PORT, got {args.scheduler!r}")
    if args.scheduler is not None:
        check_scheduler(args.scheduler)
    output_file(args.json, "json", stdout=True)
    output_dir(args.failures, "failures")
    if args.coverage:
        from sil.coverage import require_gcov

        require_gcov()
    from campaign.distributed import run_campaign

    with json_on_stdout(args.json) as stdout:
        where = args.scheduler or f"a LocalCluster of {plural(args.workers, 'worker')}"
        print(f"busr campaign: {plural(args.runs, 'run')}, seed {args.seed}, on {where}")
        with progress(args.runs, "busr campaign", unit="run") as bar:
            result = run_campaign(
                args.runs,
                args.seed,
                chunk=args.chunk,
                scheduler=args.scheduler,
                workers=args.workers,
                coverage=args.coverage,
                max_steps=args.max_steps,
                shrink=not args.no_shrink,
                on_runs=bar.update,
            )
        report = finish(result, Path(args.failures))
        print_report(report)
        if args.json:
            write_json(args.json, report, stdout=stdout)
    return 1 if report["mismatches"] or report["validation_holes"] else 0


def finish(result: dict[str, Any], failures: Path) -> dict[str, Any]:
    """The JSON report: counts, coverage summary, failing runs written under ``failures``."""
    from sil.coverage import summary

    written = []
    for f in result["failures"]:
        failures.mkdir(parents=True, exist_ok=True)
        path = failures / f"run{f['index']}.toml"
        path.write_text(f["document"], encoding="utf-8")
        entry = {k: v for k, v in f.items() if k not in ("document", "shrunk")}
        entry["file"] = str(path)
        entry["replay"] = f["replay"].replace("FILE", str(path))
        if "shrunk" in f:
            spath = failures / f"run{f['index']}-shrunk.toml"
            spath.write_text(f["shrunk"]["document"], encoding="utf-8")
            entry["shrunk"] = {
                "file": str(spath),
                "robots": f["shrunk"]["robots"],
                "first_mismatch": f["shrunk"]["first_mismatch"],
            }
        written.append(entry)
    for h in result["validation_holes"]:
        failures.mkdir(parents=True, exist_ok=True)
        path = failures / f"accepted{h['index']}.toml"
        path.write_text(h["document"], encoding="utf-8")
        h.pop("document")
        h["file"] = str(path)
    cov = summary(result["coverage"]) if result["coverage"] else {}
    return {
        "runs": result["runs"],
        "values_compared": result["values_compared"],
        "mismatches": result["mismatches"],
        "refused_configs": result["refused_configs"],
        "coverage": cov,
        "controller_branch_coverage": controller_branches(cov),
        "robot_steps": result["robot_steps"],
        "seed": result["seed"],
        "numerics": dict(sorted(result["numerics"].items())),
        "fault_runs": result["fault_runs"],
        "fault_steps": result["fault_steps"],
        "saturated_steps": result["saturated_steps"],
        "diverged_runs": result["diverged"],
        "refused": result["refused"],
        "validation_holes": result["validation_holes"],
        "failures": written,
        "cluster": result["cluster"],
        "wall_seconds": result["wall_seconds"],
    }


CONTROLLER_FILES = (
    "busr_adrc.c",
    "busr_allocation.c",
    "busr_consensus.c",
    "busr_controller.c",
    "busr_frames.c",
    "busr_pid.c",
    "busr_trig.c",
)
"""The generated controller C (the numeric header and the batch loop are counted apart)."""


def controller_branches(cov: dict[str, Any]) -> dict[str, Any]:
    """Branch coverage of the controller C files of every build, together."""
    covered = total = 0
    for name, row in cov.items():
        if name.split("/", 1)[1] in CONTROLLER_FILES:
            covered += row["branches"]["covered"]
            total += row["branches"]["total"]
    return {
        "covered": covered,
        "total": total,
        "percent": round(100.0 * covered / total, 2) if total else None,
    }


def print_report(r: dict[str, Any]) -> None:
    print(
        f"{plural(r['runs'], 'run')} ({plural(r['robot_steps'], 'robot-step')}), "
        f"{plural(r['values_compared'], 'value')} compared: {r['mismatches']} differed; "
        f"{plural(r['refused_configs'], 'config')} refused; {len(r['diverged_runs'])} diverged; "
        f"{r['wall_seconds']:.1f} s"
    )
    if r["coverage"]:
        for name, row in r["coverage"].items():
            lines, br = row["lines"], row["branches"]
            print(
                f"  {name:<28} lines {lines['percent']:6.2f} % of {lines['total']:4}, "
                f"branches {br['percent']:6.2f} % of {br['total']:4}"
            )
        c = r["controller_branch_coverage"]
        print(f"controller C branch coverage: {c['percent']} % ({c['covered']} of {c['total']})")
    for f in r["failures"]:
        m = f["first_mismatch"] or {}
        print(f"failing run {f['index']}: step {m.get('step')}, {m.get('field')}; replay: {f['replay']}")
    for h in r["validation_holes"]:
        log.warning(f"a graph without a path from the leader was accepted: {h['file']}")
