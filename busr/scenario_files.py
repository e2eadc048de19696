"""The scenarios shipped with the package (busr/scenarios/*.toml)."""

from __future__ import annotations

from pathlib import Path

from busr.params import Config, ConfigError, load_config

SCENARIO_DIR = Path(__file__).parent / "scenarios"


def shipped_scenarios() -> list[str]:
    """Names of the shipped scenarios, sorted."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def scenario_path(name: str) -> Path:
    if name not in shipped_scenarios():
        raise ConfigError(f"scenario: unknown scenario {name!r} (shipped: {', '.join(shipped_scenarios())})")
    return SCENARIO_DIR / f"{name}.toml"


def load_scenario(name: str) -> Config:
    """A shipped scenario by name."""
    return load_config(scenario_path(name))
