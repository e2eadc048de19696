"""Cached cffi (API mode) builds of the generated controller C for SIL and tests.

The generated translation units are compiled by the host compiler with exactly the flags of
the numeric contract (``codegen.targets``: -std=c99 -O2 -ffp-contract=off -fno-math-errno
plus -Wall -Wextra -Werror -Wdouble-promotion); compiling, caching and loading are
``sil.cmodule``'s.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

from codegen.generator import GeneratedCode, generate
from codegen.targets import TARGETS
from sil.cmodule import BuildError, cache_dir, cached_module

__all__ = ["Build", "BuildError", "build", "build_numeric", "cache_dir"]


@dataclass(frozen=True)
class Build:
    """A loaded build: its cffi ``ffi`` and ``lib``, and what it was generated from."""

    key: str
    numeric: str
    max_neighbours: int
    path: Path
    module: ModuleType

    @property
    def ffi(self) -> Any:
        return self.module.ffi

    @property
    def lib(self) -> Any:
        return self.module.lib


_loaded: dict[str, Build] = {}


def build(code: GeneratedCode) -> Build:
    """Build (or fetch from the cache) and load the cffi module of host sources ``code``."""
    if code.target != "host":
        raise ValueError(f"SIL builds need host sources, not {code.target}")
    files = code.all_files()
    key, path, module = cached_module(
        f"_busr_sil_{code.numeric}",
        files,
        code.sources,
        code.files["busr.cdef"],
        code.preamble,
        TARGETS["host"].flags,
        "sil",
    )
    if key not in _loaded:
        _loaded[key] = Build(key, code.numeric, int(code.manifest["inputs"]["max_neighbours"]), path, module)
    return _loaded[key]


def build_numeric(
    numeric: str, *, max_neighbours: int | None = None, perturb: Mapping[str, int] | None = None
) -> Build:
    """Generate the host sources of ``numeric`` (default config) and build them."""
    return build(generate("host", numeric, max_neighbours=max_neighbours, perturb=perturb))
