"""Shared helpers of the firmware and PIL tests: toolchain gating and cached builds."""

from __future__ import annotations

from pathlib import Path

import pytest

from busr.scenario.files import scenario_path
from codegen.config_file import read_config_file
from codegen.targets import resolve
from pil.build import FirmwareBuild, build_firmware
from pil.toolchain import ToolchainMissingError, in_ci, missing_tools

_builds: dict[tuple[str, str, tuple[str, ...]], FirmwareBuild] = {}


def need_toolchain(target: str) -> None:
    """Skip (naming the apt packages) when the target's tools are missing; fail under CI=true."""
    missing = missing_tools(target)
    if missing:
        msg = str(ToolchainMissingError(missing))
        if in_ci():
            pytest.fail(msg)
        pytest.skip(msg)


def firmware(
    target: str,
    numeric: str,
    root: Path,
    extra: tuple[str, ...] = (),
    plain: bool = False,
    bench: bool = False,
) -> FirmwareBuild:
    """The firmware of (target, numeric) for the straight scenario, built once per session; the
    deployment images authenticated (a key file beside the build folder) unless ``plain``; ``bench``:
    sessions without a working RNG (``--bench-weak-nonce``: QEMU models no RNG)."""
    need_toolchain(target)
    key = (target, numeric, extra, plain, bench)
    if key not in _builds:
        tags = (*(("plain",) if plain else ()), *(("bench",) if bench else ()))
        out = root / "-".join((target, numeric, *(e.strip("-") for e in extra), *tags))
        _builds[key] = build_firmware(
            *resolve(target, numeric), out, read_config_file(scenario_path("straight")), extra_cflags=extra,
            plain=plain, bench_weak_nonce=bench,
        )  # fmt: skip
    return _builds[key]
