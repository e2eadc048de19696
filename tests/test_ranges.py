"""``python -m busr.cli.ranges``: the range table of docs/numerics.md, its runs in worker processes, with
progress lines on a stderr that is no terminal."""

from __future__ import annotations

import dataclasses
import os

import busr.cli.util
from busr.analysis import ranges
from busr.cli import ranges as ranges_cli
from busr.scenario.files import load_scenario, shipped_scenarios


def _short(monkeypatch) -> None:
    """Two scenarios cut to 1 s (the workers are forked: they see the same)."""
    short = lambda n: dataclasses.replace(load_scenario(n), duration=1.0)  # noqa: E731
    for module in (ranges, ranges_cli):
        monkeypatch.setattr(module, "load_scenario", short)
        monkeypatch.setattr(
            module,
            "shipped_scenarios",
            lambda examples=False: shipped_scenarios(examples) if examples else ["straight"],
        )


def test_the_parallel_table_is_the_runs_one_by_one(monkeypatch) -> None:
    _short(monkeypatch)
    rows = ranges.range_table(workers=2).splitlines()[2:]
    assert rows == [ranges._row("straight", c, a) for c, a in ranges.RUNS]
    assert rows[0].startswith("| straight | adrc | ideal | ") and rows[0].endswith(" | leso | 12 | q19 |")


def test_progress_lines_name_the_runs_and_count_the_steps(monkeypatch, capsys) -> None:
    _short(monkeypatch)
    monkeypatch.setattr(busr.cli.util, "PROGRESS_EVERY_S", 0.0)
    assert ranges_cli.main([]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err[0] == (
        "busr: range analysis: 4 float64 runs (straight; adrc and pid; ideal and limited) recording the "
        f"peak of every op, in {min(4, os.cpu_count() or 1)} processes"
    )
    assert err[-1].startswith("busr: range analysis: 200 of 200 steps (100 %)")
