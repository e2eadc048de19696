"""The scenarios shipped with the package (busr/scenarios/*.toml)."""

from __future__ import annotations

from pathlib import Path

from busr.errors import ConfigError
from busr.scenario.parse import load_config
from busr.scenario.schema import Config

SCENARIO_DIR = Path(__file__).resolve().parent.parent / "scenarios"


EXAMPLES = ("pentagon", "pentagon_outage", "straight_delay", "straight_lossy", "straight_outage", "swarm1000")
"""Shipped scenarios that are examples of scale, not the paper's: loadable by name, left out of
``all`` (``busr sil --scenario all``, the range table, the per-scenario tests)."""


def shipped_scenarios(examples: bool = False) -> list[str]:
    """Names of the shipped scenarios (the paper's; ``examples``: the large examples too), sorted."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml") if examples or p.stem not in EXAMPLES)


def scenario_path(name: str) -> Path:
    if name not in shipped_scenarios(examples=True):
        known = ", ".join(shipped_scenarios(examples=True))
        raise ConfigError(f"scenario: unknown scenario {name!r} (shipped: {known})")
    return SCENARIO_DIR / f"{name}.toml"


def load_scenario(name: str) -> Config:
    """A shipped scenario by name."""
    return load_config(scenario_path(name))
