"""Closed-loop SIL robot-steps compared per second on one core: the batch path against the scalar path.

    python benchmarks/sil_speed.py [--json FILE] [--robots 3 256 4096] [--repeat 3]

For each numeric (f64, f32, fixed) and robot count, a ring formation (``busr.scenario.swarm``) runs closed
loop against the generated C (one ``busr_step_batch`` call per step) with every output and state
bit compared, twice in the same process: the batch path (``sil.fleet``: the reference steps every
robot in one batch step) and the scalar path (``sil.runner.closed_loop``: the reference steps
robot by robot).  Rates count the stepping loop only (parameters, builds and the first state are
set up before the clock starts).  Prints the rates and the batch/scalar ratios; the JSON has
``sil_robot_steps_per_s`` (numeric -> robots -> rate, batch path), ``scalar_robot_steps_per_s``
and ``batch_over_scalar_4096`` (numeric -> ratio).  Each rate is the best of ``--repeat``
measurements, the two paths taking turns, so a burst of load on a shared machine slows one
measurement rather than the ratio.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from busr.numeric.backends import make_backend  # noqa: E402
from busr.scenario.swarm import ring_config  # noqa: E402
from sil.build import build_numeric  # noqa: E402
from sil.fleet import FleetRun, run_fleet  # noqa: E402
from sil.runner import CDevice, closed_loop  # noqa: E402

NUMERICS = ("f64", "f32", "fixed")
BATCH_ROBOT_STEPS = 400_000  # per measurement (at least 20 steps)
SCALAR_ROBOT_STEPS = 12_000  # at least one step


def rate(numeric: str, n: int, path: str) -> float:
    """Robot-steps compared per second of one closed-loop run of n robots."""
    cfg = ring_config(n, duration=10_000.0 * 0.02)
    build = build_numeric(numeric)
    if path == "batch":
        steps = max(20, BATCH_ROBOT_STEPS // n)
        r = run_fleet([FleetRun(cfg, "adrc", "limited", steps)], numeric, build)[0].result
    else:
        steps = max(1, SCALAR_ROBOT_STEPS // n)
        r = closed_loop(cfg, make_backend(numeric), "adrc", "limited", CDevice(build), max_steps=steps)
    if r.mismatches:
        raise SystemExit(f"{numeric} {n} robots, {path} path: {r.mismatches} mismatches")
    return r.steps * n / r.seconds


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--json", metavar="FILE")
    p.add_argument("--robots", type=int, nargs="+", default=[3, 256, 4096])
    p.add_argument("--repeat", type=int, default=3, help="measurements per rate, the best kept (default 3)")
    args = p.parse_args(argv)
    if args.repeat < 1 or min(args.robots) < 1:
        p.error("--repeat and --robots must be at least 1")
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # one core
    batch: dict[str, dict[str, float]] = {}
    scalar: dict[str, dict[str, float]] = {}
    for numeric in NUMERICS:
        for n in args.robots:
            b = s = 0.0
            for _ in range(args.repeat):
                b, s = max(b, rate(numeric, n, "batch")), max(s, rate(numeric, n, "scalar"))
            batch.setdefault(numeric, {})[str(n)] = round(b)
            scalar.setdefault(numeric, {})[str(n)] = round(s)
            print(
                f"{numeric:<6} {n:5} robots: batch {b:12,.0f}  scalar {s:10,.0f} robot-steps/s"
                f"  ({b / s:6.1f}x)",
                flush=True,
            )
    top = str(max(args.robots))
    ratio = {nm: round(batch[nm][top] / scalar[nm][top], 1) for nm in NUMERICS}
    out = {
        "sil_robot_steps_per_s": batch,
        "scalar_robot_steps_per_s": scalar,
        f"batch_over_scalar_{top}": ratio,
    }
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
