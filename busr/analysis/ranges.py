"""Range analysis for the fixed-point formats: the peak |value| of every op, per block.

``RangeRecorder`` runs the F64 backend through the one recording mechanism
(``busr.numeric.record``) with a sink that keeps, for each block, the largest magnitude any op result
reached.  Running a scenario with it gives the
integer bits a Q format needs; ``check_fixed_range`` turns that into a config error when the
chosen format is too narrow (docs/numerics.md has the table for the shipped scenarios).
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Callable

from busr.errors import ConfigError
from busr.numeric.backends import F64, Backend, Fixed
from busr.numeric.record import ARITHMETIC, BlockSink, Recorder
from busr.scenario.files import load_scenario, shipped_scenarios
from busr.scenario.robot_params import (
    PARAM_SOURCES,
    check_limits_fit,
    format_advice,
    robot_params,
    typed_values,
)
from busr.scenario.schema import Config
from busr.sim.simulate import simulate

MARGIN = 2.0  # required headroom: peak * MARGIN must fit the format


class PeakSink(BlockSink):
    """Consumer of the recording (``busr.numeric.record``): max |result| of every op, per block."""

    def __init__(self) -> None:
        super().__init__()
        self.peaks: dict[str, float] = defaultdict(float)

    def op(self, name: str, args: tuple, result: object) -> None:
        if name not in ARITHMETIC:
            return
        a = math.fabs(result)  # type: ignore[arg-type]
        site = self.site
        if a > self.peaks[site] and math.isfinite(a):
            self.peaks[site] = a

    @property
    def peak(self) -> float:
        return max(self.peaks.values(), default=0.0)


def RangeRecorder() -> Recorder:  # noqa: N802 (kept as the name callers know)
    """A float64 backend that records the peak magnitude per block (``.sink.peaks``)."""
    return Recorder(F64(), PeakSink())


def scenario_ranges(
    cfg: Config, controller: str, actuators: str, progress: Callable[[int, int], None] | None = None
) -> dict[str, float]:
    """Peak |value| per block over a float64 run of the scenario."""
    rec = RangeRecorder()
    simulate(cfg, rec, controller, actuators, progress=progress)
    peaks = rec.sink.peaks  # type: ignore[attr-defined]
    return dict(sorted(peaks.items(), key=lambda kv: -kv[1]))


def integer_bits_needed(peak: float) -> int:
    """Integer bits (sign excluded) a Q format needs to hold peak * MARGIN."""
    return max(0, math.ceil(math.log2(max(peak * MARGIN, 1.0))))


def check_fixed_limits(cfg: Config, b: Backend) -> None:
    """Raise ConfigError if the input limits do not fit backend ``b`` (``robot_params`` checks
    the same; this says so before anything else is built)."""
    check_limits_fit(cfg, b)


def check_fixed_params(cfg: Config, b: Backend, controller: str, actuators: str) -> None:
    """Before a fixed-point run: a ConfigError with the format to use if a parameter saturates
    (a gain, omega^2, ...), found from the parameters alone instead of after the run."""
    if not isinstance(b, Fixed):
        return
    ends = {b.bits(b.const(math.inf)), b.bits(b.const(-math.inf))}
    exact = F64()
    for i in range(cfg.n):
        typed = typed_values(robot_params(cfg, b, i, controller, actuators))
        real = typed_values(robot_params(cfg, exact, i, controller, actuators))
        for (name, v), (_, x) in zip(typed, real, strict=True):
            if b.bits(v) in ends:
                largest = max(abs(r) for _, r in real)
                what = f"the parameter {name} = {x:.6g} ({PARAM_SOURCES.get(name, name)}) saturates"
                raise _too_narrow(cfg, b, controller, actuators, what, at_least=largest)


def fixed_overflow_error(cfg: Config, b: Fixed, controller: str, actuators: str) -> ConfigError:
    """The config error for a run in which fixed-point ops saturated, with the format to use."""
    what = f"{b.saturations} ops saturated, first in {b.first_saturation}"
    return _too_narrow(cfg, b, controller, actuators, what)


def _too_narrow(
    cfg: Config, b: Fixed, controller: str, actuators: str, what: str, at_least: float = 0.0
) -> ConfigError:
    """The error naming the format that holds the range analysis' peak (with its margin) and
    any parameter up to ``at_least``; never a format that does not exist."""
    peaks = scenario_ranges(cfg, controller, actuators)
    block, peak = next(iter(peaks.items()), ("", 0.0))
    return ConfigError(
        f"numeric: {b.name} (|x| < {b.max_real:g}) is too narrow for this scenario: {what}; the range "
        f"analysis finds {peak:.4g} in {block}, so use {format_advice(max(peak * MARGIN, at_least))}"
    )


RUNS = tuple((c, a) for c in ("adrc", "pid") for a in ("ideal", "limited"))
_steps_done = None  # the worker processes' shared step counter (multiprocessing.Value)


def _init_worker(counter) -> None:
    global _steps_done
    _steps_done = counter


def _count_step(k: int, n: int) -> None:
    if _steps_done is not None and (k % 50 == 0 or k == n):
        with _steps_done.get_lock():
            _steps_done.value += 50 if k % 50 == 0 else k % 50


def _row(name: str, controller: str, actuators: str) -> str:
    peaks = scenario_ranges(load_scenario(name), controller, actuators, _count_step)
    block, peak = next(iter(peaks.items()))
    bits = integer_bits_needed(peak)
    return f"| {name} | {controller} | {actuators} | {peak:.1f} | {block} | {bits} | q{31 - bits} |"


def range_table(
    progress: Callable[[int], None] | None = None, workers: int | None = None, status_every: float = 5.0
) -> str:
    """Markdown table of the range analysis over the shipped scenarios (for docs/numerics.md):
    one recorded float64 run per (scenario, controller, actuators), in ``workers`` processes
    (default: one per core, at most 4); ``progress(steps)`` is told every ``status_every`` s how
    many steps all runs have done."""
    import multiprocessing
    import os
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    rows = [
        "| scenario | controller | actuators | peak abs value | in | integer bits (2x margin) | widest Q |",
        "|---|---|---|---|---|---|---|",
    ]
    jobs = [(name, c, a) for name in shipped_scenarios() for c, a in RUNS]
    workers = workers or min(4, os.cpu_count() or 1)
    counter = multiprocessing.get_context().Value("q", 0)
    with ProcessPoolExecutor(max_workers=workers, initializer=_init_worker, initargs=(counter,)) as pool:
        futures = [pool.submit(_row, *job) for job in jobs]
        pending = set(futures)
        while pending:
            _, pending = wait(pending, timeout=status_every, return_when=FIRST_COMPLETED)
            if progress is not None:
                progress(counter.value)
        rows += [f.result() for f in futures]
    return "\n".join(rows)
