"""A scenario TOML file read once: its validated config and the bytes it was read from.

The generator builds the config in and records the file's name and hash; a firmware export copies
the bytes.  Reading it once (at the command line) hands every stage the same content.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

from busr.errors import ConfigError
from busr.scenario.parse import load_config
from busr.scenario.schema import Config


@dataclass(frozen=True)
class ConfigFile:
    path: Path
    cfg: Config
    data: bytes  # the file's bytes as read

    @property
    def name(self) -> str:
        return self.path.name

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.data).hexdigest()


def read_config_file(path: str | Path) -> ConfigFile:
    """Read and validate the scenario file ``path`` (a ConfigError names what is wrong)."""
    p = Path(path)
    cfg = load_config(p)
    try:
        data = p.read_bytes()
    except OSError as e:
        raise ConfigError(f"config: cannot read {p}: {e.strerror}") from None
    return ConfigFile(p, cfg, data)


__all__ = ["ConfigFile", "read_config_file"]
