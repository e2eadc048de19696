"""Range analysis for the fixed-point formats: the peak |value| of every op, per block.

``RangeRecorder`` is the F64 backend that also records, for each controller function that
computes, the largest magnitude any op result reached.  Running a scenario with it gives the
integer bits a Q format needs; ``check_fixed_range`` turns that into a config error when the
chosen format is too narrow (docs/numerics.md has the table for the shipped scenarios).
"""

from __future__ import annotations

import math
import sys
from collections import defaultdict
from collections.abc import Callable

from busr.numeric import F64, Backend, Fixed
from busr.params import Config, ConfigError

MARGIN = 2.0  # required headroom: peak * MARGIN must fit the format


def _recorded(op: Callable) -> Callable:
    def f(self: RangeRecorder, *args: float) -> float:
        return self._rec(op(*args))

    return f


class RangeRecorder(F64):
    """F64 arithmetic that records max |result| per calling function."""

    name = "f64"

    def __init__(self) -> None:
        self.peaks: dict[str, float] = defaultdict(float)

    def _rec(self, v: float) -> float:
        site = sys._getframe(2).f_code.co_name
        a = math.fabs(v)
        if a > self.peaks[site] and math.isfinite(a):
            self.peaks[site] = a
        return v

    add = _recorded(F64.add)
    sub = _recorded(F64.sub)
    mul = _recorded(F64.mul)
    div = _recorded(F64.div)
    neg = _recorded(F64.neg)
    sqrt = _recorded(F64.sqrt)
    mul_int = _recorded(F64.mul_int)

    @property
    def peak(self) -> float:
        return max(self.peaks.values(), default=0.0)


def scenario_ranges(
    cfg: Config, controller: str, actuators: str, progress: Callable[[int, int], None] | None = None
) -> dict[str, float]:
    """Peak |value| per block over a float64 run of the scenario."""
    from busr.simulate import simulate  # local: simulate imports this module's users

    rec = RangeRecorder()
    simulate(cfg, rec, controller, actuators, progress=progress)
    return dict(sorted(rec.peaks.items(), key=lambda kv: -kv[1]))


def integer_bits_needed(peak: float) -> int:
    """Integer bits (sign excluded) a Q format needs to hold peak * MARGIN."""
    return max(0, math.ceil(math.log2(max(peak * MARGIN, 1.0))))


def check_fixed_limits(cfg: Config, b: Backend) -> None:
    """Raise ConfigError if the input limits do not fit fixed-point backend ``b``."""
    if not isinstance(b, Fixed):
        return
    for name, lim in (("limits.position", cfg.pos_limit), ("limits.velocity", cfg.vel_limit)):
        if lim >= b.max_real:
            raise ConfigError(
                f"{name}: {lim:g} does not fit {b.name} (|x| < {b.max_real:g}); "
                f"lower it or use fewer fractional bits"
            )


def fixed_overflow_error(cfg: Config, b: Fixed, controller: str, actuators: str) -> ConfigError:
    """The config error for a run in which fixed-point ops saturated, with the format to use."""
    peaks = scenario_ranges(cfg, controller, actuators)
    block, peak = next(iter(peaks.items()), ("", 0.0))
    bits = 31 - integer_bits_needed(peak)
    return ConfigError(
        f"numeric: {b.name} (|x| < {b.max_real:g}) is too narrow for this scenario: {b.saturations} ops "
        f"saturated, first in {b.first_saturation}; the range analysis finds {peak:.4g} in {block}, "
        f"so use q{bits} or fewer fractional bits"
    )


def range_table(progress: Callable[[int, int], None] | None = None) -> str:
    """Markdown table of the range analysis over the shipped scenarios (for docs/numerics.md)."""
    from busr.scenario_files import load_scenario, shipped_scenarios

    rows = [
        "| scenario | controller | actuators | peak abs value | in | integer bits (2x margin) | widest Q |",
        "|---|---|---|---|---|---|---|",
    ]
    for name in shipped_scenarios():
        cfg = load_scenario(name)
        for controller in ("adrc", "pid"):
            for actuators in ("ideal", "limited"):
                peaks = scenario_ranges(cfg, controller, actuators, progress)
                block, peak = next(iter(peaks.items()))
                bits = integer_bits_needed(peak)
                rows.append(
                    f"| {name} | {controller} | {actuators} | {peak:.1f} | {block} | {bits} | q{31 - bits} |"
                )
    return "\n".join(rows)


def main() -> None:
    """``python -m busr.ranges``: the table, with a progress bar over the 12 runs."""
    from busr.cliutil import progress
    from busr.scenario_files import load_scenario, shipped_scenarios

    total = 4 * sum(load_scenario(name).steps for name in shipped_scenarios())
    with progress(total, "range analysis") as bar:
        table = range_table(lambda k, n: bar.update(1))
    print(table)


if __name__ == "__main__":
    main()
