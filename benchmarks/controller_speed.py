"""Robot-steps per second of the controller: Python reference vs the generated C.

Measures, in one run, the Python reference (f64, f32, fixed), the C build called once per
robot through cffi, and the C batch entry point (all robots in one call), for formations of
3, 100 and 1000 robots on a ring graph (each robot hears both ring neighbours), limited
actuators, VS-C-POV-ADRC.  Inputs are typed once by busr.sim.sensors.make_inputs and reused, so
only the controller step is timed.  Prints a table and the ratios; ``--json FILE`` writes them
(key ``c_batch_over_python_f64_100`` among others).

    python benchmarks/controller_speed.py [--json FILE] [--sizes 3,100,1000] [--min-time 0.5]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import tomllib
from collections.abc import Callable
from pathlib import Path

import numpy as np

from busr.control.controller import initial_state, step
from busr.numeric.backends import make_backend, quiet
from busr.scenario.files import scenario_path
from busr.scenario.parse import parse_config
from busr.scenario.robot_params import robot_params
from busr.scenario.schema import Config
from busr.sim.sensors import make_inputs
from sil.build import build_numeric
from sil.layout import pack
from sil.runner import CController

NUMERICS = ("f64", "f32", "fixed")


def ring_config(n: int) -> Config:
    """The straight-line scenario's gains with n robots on a ring (spacing about 1 m)."""
    data = tomllib.loads(scenario_path("straight").read_text(encoding="utf-8"))
    radius = max(1.0, n / (2.0 * math.pi))
    adjacency = [[0.0] * n for _ in range(n)]
    for i in range(n):
        adjacency[i][(i - 1) % n] = 1.0
        adjacency[i][(i + 1) % n] = 1.0
    data["formation"] = {"radius": radius, "yaw": 0.0}
    data["graph"] = {"adjacency": adjacency, "leader": [1.0] * n}
    data["robots"] = [
        {"position": [radius * math.cos(2 * math.pi * i / n), radius * math.sin(2 * math.pi * i / n), 0.0]}
        for i in range(n)
    ]
    data["simulation"]["actuators"] = "limited"
    return parse_config(data, f"ring{n}")


def _inputs(cfg: Config, b, rng: np.random.Generator) -> list:
    """Typed inputs of every robot: near its vertex, random heading, small velocity."""
    pos = np.array([r.position for r in cfg.robots]) + rng.normal(0.0, 0.3, (cfg.n, 3))
    yaw = rng.uniform(-math.pi, math.pi, cfg.n)
    vel = rng.normal(0.0, 0.1, (cfg.n, 3))
    lp, lv = [0.0, 0.0, 0.0], [0.1, 0.1, -0.05]
    return [
        make_inputs(b, pos[i], yaw[i], vel[i], lp, lv, [pos[j] for j in cfg.neighbours(i)])
        for i in range(cfg.n)
    ]


def _rate(run_step: Callable[[], None], n: int, min_time: float) -> float:
    """Robot-steps per second of ``run_step`` (one step of all n robots), timed over >= min_time."""
    run_step()  # warm-up
    steps = 0
    t0 = time.perf_counter()
    while True:
        run_step()
        steps += 1
        elapsed = time.perf_counter() - t0
        if elapsed >= min_time:
            return steps * n / elapsed


def measure(n: int, numeric: str, min_time: float) -> dict[str, float]:
    """Rates of python, c_single and c_batch for one formation size and backend."""
    cfg = ring_config(n)
    b = make_backend(numeric)
    params = [robot_params(cfg, b, i, "adrc", "limited") for i in range(n)]
    inputs = _inputs(cfg, b, np.random.default_rng(n))
    states = [initial_state(b) for _ in range(n)]

    def python_step() -> None:
        for i in range(n):
            _, states[i] = step(b, params[i], states[i], inputs[i])

    c = CController(build_numeric(numeric), n)
    for i in range(n):
        pack(c.params, i, params[i])
        pack(c.inputs, i, inputs[i])
    with quiet(b):
        rates = {
            "python": _rate(python_step, n, min_time),
            "c_single": _rate(c.step_single, n, min_time),
            "c_batch": _rate(c.step_batch, n, min_time),
        }
    # the timed steps took the full path: no robot fell back to the safe output
    rates["faults"] = float(np.count_nonzero(c.outputs["fault"]))
    return rates


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="FILE", help="write rates and ratios as JSON")
    ap.add_argument("--sizes", default="3,100,1000", help="formation sizes (comma separated)")
    ap.add_argument("--min-time", type=float, default=0.5, help="seconds per measurement")
    args = ap.parse_args(argv)
    sizes = [int(s) for s in args.sizes.split(",")]

    rates: dict[str, dict[str, dict[str, float]]] = {}
    widths = {"robots": 6, "numeric": 7, "python": 12, "c_single": 12, "c_batch": 12, "faults": 6}
    print(" ".join(f"{h:>{w}}" for h, w in widths.items()), " (robot-steps/s)")
    for n in sizes:
        for nm in NUMERICS:
            r = measure(n, nm, args.min_time)
            for impl, v in r.items():
                rates.setdefault(impl, {}).setdefault(nm, {})[str(n)] = v
            print(
                f"{n:>6} {nm:>7} {r['python']:>12.0f} {r['c_single']:>12.0f} {r['c_batch']:>12.0f} "
                f"{r['faults']:>6.0f}",
                flush=True,
            )

    ratios: dict[str, float] = {}
    for n in map(str, sizes):
        py64 = rates["python"]["f64"][n]
        for nm in NUMERICS:
            ratios[f"c_batch_over_python_{nm}_{n}"] = rates["c_batch"][nm][n] / rates["python"][nm][n]
            ratios[f"c_single_over_python_{nm}_{n}"] = rates["c_single"][nm][n] / rates["python"][nm][n]
            ratios[f"c_batch_over_c_single_{nm}_{n}"] = rates["c_batch"][nm][n] / rates["c_single"][nm][n]
            if nm != "f64":
                ratios[f"python_{nm}_over_python_f64_{n}"] = rates["python"][nm][n] / py64
    print()
    for n in map(str, sizes):
        print(
            f"{n:>5} robots: C batch / Python f64 = {ratios[f'c_batch_over_python_f64_{n}']:8.0f}x, "
            f"C per-robot / Python f64 = {ratios[f'c_single_over_python_f64_{n}']:6.0f}x, "
            f"C batch / C per-robot = {ratios[f'c_batch_over_c_single_f64_{n}']:5.1f}x"
        )
    if args.json:
        out = {
            **ratios,
            "ratios": ratios,
            "robot_steps_per_second": rates,
            "sizes": sizes,
            "min_time": args.min_time,
        }
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
