"""Pacing a stream at the control period from the monotonic clock, with deadline and jitter counts.

Step k is released at ``t0 + k * period / speed`` (a fixed-rate schedule: a late step does not
move the later ones, the stream catches up).  ``wait(k)`` sleeps until the release, the last
``SPIN_S`` in a busy wait (the kernel's timer slack would otherwise add about 0.1-1 ms);
``sent(k)`` records when the step's last frame has been handed to the bus or port.  That
lateness is the send-time jitter; a step whose frames are out one whole period or more after
their release has missed its deadline (the next step was already due).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

SPIN_S = 0.0005  # busy-wait the last 0.5 ms before a release


@dataclass
class Pacer:
    period_s: float
    speed: float = 1.0  # 2.0: twice real time (for emulated targets whose clock runs fast)
    lateness_us: list[float] = field(default_factory=list)
    t0: float | None = None

    @property
    def interval_s(self) -> float:
        return self.period_s / self.speed

    def release(self, k: int) -> float:
        return self.t0 + k * self.interval_s if self.t0 is not None else time.monotonic()

    def wait(self, k: int) -> None:
        """Sleep until step k's release (the first call starts the clock)."""
        now = time.monotonic()
        if self.t0 is None:
            self.t0 = now - k * self.interval_s
        release = self.release(k)
        if release - now > SPIN_S:
            time.sleep(release - now - SPIN_S)
        while time.monotonic() < release:
            pass

    def sent(self, k: int) -> float:
        """Record that step k's frames are out; returns how late, in microseconds."""
        late = (time.monotonic() - self.release(k)) * 1e6
        self.lateness_us.append(late)
        return late

    @property
    def deadline_misses(self) -> int:
        limit = self.interval_s * 1e6
        return sum(1 for x in self.lateness_us if x >= limit)

    def jitter_us(self) -> dict[str, float]:
        """Send-time lateness percentiles p50, p99 and the maximum (microseconds)."""
        if not self.lateness_us:
            return {"p50": 0.0, "p99": 0.0, "max": 0.0}
        a = np.asarray(self.lateness_us)
        return {
            "p50": round(float(np.percentile(a, 50)), 1),
            "p99": round(float(np.percentile(a, 99)), 1),
            "max": round(float(a.max()), 1),
        }

    def report(self) -> dict:
        """The JSON fields of a paced run."""
        return {
            "period_us": round(self.interval_s * 1e6, 3),
            "speed": self.speed,
            "steps_paced": len(self.lateness_us),
            "deadline_misses": self.deadline_misses,
            "jitter_us": self.jitter_us(),
        }
