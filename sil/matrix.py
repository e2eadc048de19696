"""Many SIL runs: the (scenario, numeric, controller, actuators) matrix, in a process pool."""

from __future__ import annotations

import logging
import multiprocessing
import os
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from itertools import product
from pathlib import Path

from busr.cli.checks import comma_list
from busr.errors import ConfigError
from busr.numeric.backends import make_backend
from busr.scenario.files import load_scenario, shipped_scenarios
from busr.scenario.parse import load_config
from busr.scenario.schema import Config
from codegen.generator import DEFAULT_MAX_NEIGHBOURS
from sil.build import build_numeric
from sil.fleet import FleetRun, run_fleet
from sil.result import RunResult

log = logging.getLogger(__name__)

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


def expand(choice: str, every: Sequence[str], option: str = "") -> list[str]:
    """``all`` -> every choice, else the comma-separated list given (an empty entry is an error
    naming ``option``)."""
    return list(every) if choice == "all" else comma_list(choice, option)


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
    known = shipped_scenarios(examples=True)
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


def groups(jobs: Sequence[Job]) -> list[list[int]]:
    """Job indices by (numeric, call): each group is one fleet (every robot of every run in one
    batch step), largest first."""
    by: dict[tuple[str, str], list[int]] = {}
    for k, j in enumerate(jobs):
        by.setdefault((j.numeric, j.call), []).append(k)
    return sorted(by.values(), key=lambda g: -sum(jobs[k].cost() for k in g))


def run_group(jobs: Sequence[Job], progress: Callable[[int], None] | None = None) -> list[RunResult]:
    """One fleet: the jobs (one numeric and call mode) stepped together against the C build."""
    first = jobs[0]
    runs = [FleetRun(job_config(j), j.controller, j.actuators, j.max_steps) for j in jobs]
    need = max(r.cfg.max_neighbours for r in runs)
    build = build_numeric(first.numeric, max_neighbours=None if need <= DEFAULT_MAX_NEIGHBOURS else need)
    outcomes = run_fleet(runs, first.numeric, build, call=first.call, keep_going=first.keep_going,
                         progress=progress)  # fmt: skip
    return [o.result for o in outcomes]


def _report_steps(runs: int) -> None:
    if _done_steps is not None:
        with _done_steps.get_lock():
            _done_steps.value += runs


def _run_in_worker(jobs: list[Job]) -> list[RunResult]:
    return run_group(jobs, _report_steps)


def run_jobs(
    jobs: list[Job],
    workers: int | None = None,
    on_result: Callable[[RunResult], None] | None = None,
    on_steps: Callable[[int], None] | None = None,
) -> tuple[list[RunResult], float]:
    """Run every job, one fleet per (numeric, call) group, in ``workers`` processes; returns
    results in job order and the wall time.  Builds happen once, up front, in this process
    (the cache serves the rest).  ``on_steps(total)`` is told, a few times a second, how many
    steps all runs have done (a run that stops at a mismatch counts as done)."""
    t0 = time.perf_counter()
    for nm in dict.fromkeys(j.numeric for j in jobs):
        tb = time.perf_counter()
        build_numeric(nm)
        log.info(f"host C build {nm}: ready in {time.perf_counter() - tb:.1f} s (compiled once, then cached)")
    for j in jobs:  # config errors surface before any work starts
        job_config(j)
    parts = groups(jobs)
    workers = min(workers or min(2, os.cpu_count() or 1), max(1, len(parts)))
    log.info(
        f"{len(parts)} fleet{'s' if len(parts) != 1 else ''} (one per numeric: every robot of its runs "
        f"stepped together) in {workers} worker process{'es' if workers != 1 else ''}: "
        + "; ".join(f"{jobs[g[0]].numeric} {len(g)} runs" for g in parts)
    )
    results: list[RunResult | None] = [None] * len(jobs)
    skipped = 0  # steps of runs that stopped early

    def finished(group: list[int], rs: list[RunResult]) -> None:
        nonlocal skipped
        for k, r in zip(group, rs, strict=True):
            results[k] = r
            skipped += jobs[k].steps() - r.steps
            if on_result:
                on_result(r)

    if workers <= 1 or len(parts) == 1:
        done = 0
        for group in parts:

            def step_done(runs: int) -> None:
                nonlocal done
                done += runs
                if on_steps:
                    on_steps(done + skipped)

            finished(group, run_group([jobs[k] for k in group], step_done))
    else:
        counter = multiprocessing.get_context().Value("q", 0)
        with ProcessPoolExecutor(max_workers=workers, initializer=_init_worker, initargs=(counter,)) as pool:
            futures = {pool.submit(_run_in_worker, [jobs[k] for k in g]): i for i, g in enumerate(parts)}
            pending = set(futures)
            while pending:
                done_f, pending = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
                for fut in done_f:
                    finished(parts[futures[fut]], fut.result())
                if on_steps:
                    on_steps(counter.value + skipped)
    return [r for r in results if r is not None], time.perf_counter() - t0
