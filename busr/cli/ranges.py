"""``python -m busr.cli.ranges``: the fixed-point range table of docs/numerics.md."""

from __future__ import annotations

import os
import sys

from busr.analysis.ranges import RUNS, range_table
from busr.cli.checks import OneLineParser
from busr.cli.util import log, setup_logging
from busr.cli.util import progress as progress_bar
from busr.scenario.files import load_scenario, shipped_scenarios


def main(argv: list[str] | None = None) -> int:
    """``python -m busr.cli.ranges``: print the table (no options), with progress on stderr (a bar on a
    terminal, a line every 30 s otherwise)."""
    OneLineParser(
        prog="python -m busr.cli.ranges",
        description="Print the fixed-point range table of docs/numerics.md (the shipped scenarios, float64).",
    ).parse_args(argv)
    setup_logging(0, 0)
    names = shipped_scenarios()
    total = len(RUNS) * sum(load_scenario(name).steps for name in names)
    workers = min(4, os.cpu_count() or 1)
    log.info(
        f"range analysis: {len(RUNS) * len(names)} float64 runs ({', '.join(names)}; adrc and pid; ideal "
        f"and limited) recording the peak of every op, in {workers} processes"
    )
    with progress_bar(total, "range analysis") as bar:
        table = range_table(lambda done: bar.update(done - bar.n), workers)
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
