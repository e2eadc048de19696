"""The machine's scheduling noise at this moment: how late a sleeping process wakes after its
deadline, and how long a thread that has work waits for a CPU.  No pacer releases steps more
punctually than the machine wakes a process and lets it run, so the realtime tests hold the pacer
to bounds derived from these measurements (wake-ups sampled in this process right before the run
and, during it, by a sibling process that only sleeps and wakes; the run's own wait for a CPU from
the kernel's ``/proc/thread-self/schedstat``) instead of to fixed numbers that only an idle machine
meets; when the machine cannot hold the control period at that moment (a wake-up a whole period
late, or the run kept from the CPU a quarter of its time) they skip and say so."""

from __future__ import annotations

import math
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest

PROBE_INTERVAL_S = 0.005  # one wake-up every 5 ms
SEND_ALLOWANCE_US = 2000.0  # a step's frames handed to the bus after the wake-up (~0.2 ms idle)

_SIBLING = """
import select, sys, time
out = []
while True:
    due = time.monotonic() + {interval}
    if select.select([sys.stdin], [], [], {interval})[0]:
        break
    out.append(round((time.monotonic() - due) * 1e6, 1))
print(" ".join(map(str, out)))
"""


@dataclass(frozen=True)
class Noise:
    """Wake-up lateness samples (microseconds), each from a fresh deadline."""

    late_us: np.ndarray

    def p(self, q: float) -> float:
        return float(np.percentile(self.late_us, q))

    def __add__(self, other: Noise) -> Noise:
        return Noise(np.concatenate([self.late_us, other.late_us]))

    def describe(self) -> str:
        return (
            f"{self.late_us.size} wake-ups: p50 {self.p(50):.0f} us, p90 {self.p(90):.0f} us, "
            f"p99 {self.p(99):.0f} us, max {self.late_us.max():.0f} us late"
        )


def measure(seconds: float = 0.5, interval_s: float = PROBE_INTERVAL_S) -> Noise:
    """This process's wake-up lateness over ``seconds``: sleeps of ``interval_s``, each timed
    against its own deadline (one late wake-up does not make the next one late)."""
    out = []
    for _ in range(max(1, round(seconds / interval_s))):
        due = time.monotonic() + interval_s
        time.sleep(interval_s)
        out.append((time.monotonic() - due) * 1e6)
    return Noise(np.asarray(out))


class During:
    """``with During() as d: ...``: a sibling process samples the wake-up lateness while the
    block runs; ``d.noise`` afterwards."""

    def __init__(self, preexec_fn: Callable[[], None] | None = None) -> None:
        self.preexec_fn = preexec_fn  # e.g. the priority of the processes under test

    def __enter__(self) -> During:
        self.proc = subprocess.Popen(
            [sys.executable, "-c", _SIBLING.format(interval=PROBE_INTERVAL_S)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            preexec_fn=self.preexec_fn,
        )
        return self

    def __exit__(self, *exc) -> None:
        out, _ = self.proc.communicate("stop\n", timeout=600)
        samples = [float(x) for x in out.split()]
        self.noise = Noise(np.asarray(samples if samples else [0.0]))


def runqueue_wait_s() -> float:
    """Seconds this thread has spent runnable but waiting for a CPU (0 where the kernel does not
    report it)."""
    try:
        with open("/proc/thread-self/schedstat") as f:
            return int(f.read().split()[1]) * 1e-9
    except (OSError, IndexError, ValueError):
        return 0.0


def skip_if_starved(waited_s: float, run_s: float) -> None:
    """Skip when the run waited for a CPU a quarter of its scheduled time or more."""
    if waited_s >= run_s / 4:
        pytest.skip(
            f"the machine cannot hold real time now: the run waited {waited_s:.2f} s for a CPU "
            f"in its {run_s:g} s"
        )


def skip_unless_real_time(noise: Noise, period_us: float) -> None:
    """Skip when this machine does not hold ``period_us`` real time now: some wake-up came a
    whole period late, or one in a hundred came half a period late."""
    if noise.late_us.max() >= period_us or noise.p(99) >= period_us / 2:
        pytest.skip(f"the machine cannot hold {period_us / 1000:g} ms real time now: {noise.describe()}")


def skip_if_stalled(noise: Noise, bound_us: float, what: str, seen: str) -> None:
    """Skip when some wake-up came ``bound_us`` or more late: the machine stalled its processes
    as long as ``what`` tolerates, so ``seen`` (what the test found) says nothing of the code."""
    if noise.late_us.max() >= bound_us:
        pytest.skip(f"the machine stalled processes past {what} ({noise.describe()}); {seen}")


def pacing_problems(pacing: dict, steps: int, noise: Noise, waited_s: float = 0.0) -> list[str]:
    """What a paced run's report (``Pacer.report()`` or the stream JSON's fields) shows wrong,
    given the machine's noise during it and how long the run waited for a CPU (empty: the pacer
    held the schedule as well as the machine allowed)."""
    waited_us = waited_s * 1e6
    period = pacing["period_us"]
    j = pacing["jitter_us"]
    problems = []
    paced = pacing.get("steps_paced", pacing.get("steps"))
    if paced != steps:
        problems.append(f"{paced} steps paced, expected {steps}")
    if not 0 <= j["p50"] <= j["p99"] <= j["max"]:
        problems.append(f"jitter percentiles out of order: {j}")
    # the typical step leaves as soon after its release as the machine wakes a process
    p50_bound = noise.p(90) + SEND_ALLOWANCE_US + 2 * waited_us / steps
    if j["p50"] > p50_bound:
        problems.append(f"p50 {j['p50']:.0f} us late > {p50_bound:.0f} us (machine: {noise.describe()})")
    # no wake-up came a whole period late (else skipped), so no step should miss its deadline
    # except for the frames' own work (one step in twenty) and the periods the run waited for a CPU
    allowed = steps // 20 + math.ceil(waited_us / period)
    if pacing["deadline_misses"] > allowed:
        problems.append(f"{pacing['deadline_misses']} of {steps} steps missed their deadline (> {allowed})")
    # fixed-rate schedule: no step later than the worst wake-up, a period and the CPU waits
    if j["max"] >= noise.late_us.max() + period + SEND_ALLOWANCE_US + waited_us:
        problems.append(f"max {j['max']:.0f} us late: the schedule drifted (machine: {noise.describe()})")
    return problems
