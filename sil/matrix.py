"""Many SIL runs: the (scenario, numeric, controller, actuators) matrix, in a process pool."""

from __future__ import annotations

import multiprocessing
import os
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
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

    def steps(self) -> int:
        """Control steps the run takes (unless it stops at a mismatch)."""
        cfg = job_config(self)
        return cfg.steps if self.max_steps is None else min(cfg.steps, self.max_steps)

    def cost(self) -> float:
        """Rough relative cost (robot-steps), to start long runs first."""
        return self.steps() * job_config(self).n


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


PROGRESS_EVERY = 50  # steps between progress reports of a worker

_done_steps = None  # multiprocessing.Value in the workers: steps finished by every worker


def _init_worker(counter) -> None:
    global _done_steps
    _done_steps = counter


def _report_steps(k: int, n: int) -> None:
    if _done_steps is not None and (k % PROGRESS_EVERY == 0 or k == n):
        with _done_steps.get_lock():
            _done_steps.value += PROGRESS_EVERY if k % PROGRESS_EVERY == 0 else k % PROGRESS_EVERY


def run_job(job: Job, progress: Callable[[int, int], None] | None = None) -> RunResult:
    return run_sil(
        job_config(job),
        job.numeric,
        job.controller,
        job.actuators,
        call=job.call,
        max_steps=job.max_steps,
        keep_going=job.keep_going,
        progress=progress,
    )


def _run_in_worker(job: Job) -> RunResult:
    return run_job(job, _report_steps)


def run_jobs(
    jobs: list[Job],
    workers: int | None = None,
    on_result: Callable[[RunResult], None] | None = None,
    on_steps: Callable[[int], None] | None = None,
) -> tuple[list[RunResult], float]:
    """Run every job (longest first) in ``workers`` processes; returns results in job order and
    the wall time.  Builds happen once, up front, in this process (the cache serves the rest).
    ``on_steps(total)`` is told, a few times a second, how many steps all runs have done (a run
    that stops at a mismatch counts as done)."""
    t0 = time.perf_counter()
    for nm in dict.fromkeys(j.numeric for j in jobs):
        build_numeric(nm)
    for j in jobs:  # config errors surface before any work starts
        job_config(j)
    workers = min(workers or min(2, os.cpu_count() or 1), max(1, len(jobs)))
    order = sorted(range(len(jobs)), key=lambda k: -jobs[k].cost())
    results: list[RunResult | None] = [None] * len(jobs)
    skipped = 0  # steps of runs that stopped early

    def finished(k: int, r: RunResult) -> None:
        nonlocal skipped
        results[k] = r
        skipped += jobs[k].steps() - r.steps
        if on_result:
            on_result(r)

    if workers <= 1 or len(jobs) == 1:
        base = 0
        for k in order:

            def step_done(i: int, n: int, base: int = base) -> None:
                if on_steps and (i % PROGRESS_EVERY == 0 or i == n):
                    on_steps(base + i + skipped)

            r = run_job(jobs[k], step_done)
            base += r.steps
            finished(k, r)
    else:
        counter = multiprocessing.get_context().Value("q", 0)
        with ProcessPoolExecutor(max_workers=workers, initializer=_init_worker, initargs=(counter,)) as pool:
            futures = {pool.submit(_run_in_worker, jobs[k]): k for k in order}
            pending = set(futures)
            while pending:
                done, pending = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
                for fut in done:
                    finished(futures[fut], fut.result())
                if on_steps:
                    on_steps(counter.value + skipped)
    return [r for r in results if r is not None], time.perf_counter() - t0
