"""Many SIL runs: the (scenario, numeric, controller, actuators) matrix, in a process pool."""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from itertools import product
from pathlib import Path

from busr.numeric import make_backend
from busr.params import Config, ConfigError, load_config
from busr.scenario_files import load_scenario, shipped_scenarios
from sil.build import build_numeric
from sil.runner import RunResult, run_sil

ALL_NUMERICS = ("f64", "f32", "fixed")
ALL_CONTROLLERS = ("adrc", "pid")
ALL_ACTUATORS = ("ideal", "limited")


@dataclass(frozen=True)
class Job:
    scenario: str  # shipped name, or a config file path when ``is_file``
    numeric: str
    controller: str
    actuators: str
    call: str = "batch"
    max_steps: int | None = None
    keep_going: bool = False
    is_file: bool = False

    def cost(self) -> float:
        """Rough relative cost (robot-steps), to start long runs first."""
        cfg = job_config(self)
        steps = cfg.steps if self.max_steps is None else min(cfg.steps, self.max_steps)
        return steps * cfg.n


def job_config(job: Job) -> Config:
    return load_config(Path(job.scenario)) if job.is_file else load_scenario(job.scenario)


def expand(choice: str, every: Sequence[str]) -> list[str]:
    """``all`` -> every choice, else the comma-separated list given."""
    return list(every) if choice == "all" else [c.strip() for c in choice.split(",") if c.strip()]


def make_jobs(
    scenarios: Iterable[str],
    numerics: Iterable[str],
    controllers: Iterable[str],
    actuators: Iterable[str],
    *,
    config_file: str | None = None,
    call: str = "batch",
    max_steps: int | None = None,
    keep_going: bool = False,
) -> list[Job]:
    """Every combination, validated (unknown names are config errors)."""
    names = [config_file] if config_file else list(scenarios)
    known = shipped_scenarios()
    for s in names if not config_file else []:
        if s not in known:
            raise ConfigError(f"scenario: unknown scenario {s!r} (shipped: {', '.join(known)})")
    for nm in numerics:
        try:
            make_backend(nm)
        except ValueError as e:
            raise ConfigError(f"numeric: {e}") from None
    for c in controllers:
        if c not in ALL_CONTROLLERS:
            raise ConfigError(f"controller: expected adrc, pid or all, got {c!r}")
    for a in actuators:
        if a not in ALL_ACTUATORS:
            raise ConfigError(f"actuators: expected ideal, limited or all, got {a!r}")
    return [
        Job(s, nm, c, a, call, max_steps, keep_going, bool(config_file))
        for s, nm, c, a in product(names, numerics, controllers, actuators)
    ]


def run_job(job: Job) -> RunResult:
    return run_sil(
        job_config(job),
        job.numeric,
        job.controller,
        job.actuators,
        call=job.call,
        max_steps=job.max_steps,
        keep_going=job.keep_going,
    )


def run_jobs(
    jobs: list[Job], workers: int | None = None, on_result: Callable[[RunResult], None] | None = None
) -> tuple[list[RunResult], float]:
    """Run every job (longest first) in ``workers`` processes; returns results in job order and
    the wall time.  Builds happen once, up front, in this process (the cache serves the rest)."""
    t0 = time.perf_counter()
    for nm in dict.fromkeys(j.numeric for j in jobs):
        build_numeric(nm)
    for j in jobs:  # config errors surface before any work starts
        job_config(j)
    workers = min(workers or min(2, os.cpu_count() or 1), max(1, len(jobs)))
    order = sorted(range(len(jobs)), key=lambda k: -jobs[k].cost())
    results: list[RunResult | None] = [None] * len(jobs)
    if workers <= 1 or len(jobs) == 1:
        for k in order:
            results[k] = run_job(jobs[k])
            if on_result:
                on_result(results[k])
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = {pool.submit(run_job, jobs[k]): k for k in order}
            for fut in as_completed(futures):
                k = futures[fut]
                results[k] = fut.result()
                if on_result:
                    on_result(results[k])
    return [r for r in results if r is not None], time.perf_counter() - t0
