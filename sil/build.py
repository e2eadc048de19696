"""Cached cffi (API mode) builds of the generated C for SIL and tests.

The generated translation units are compiled by the host compiler with exactly the flags of
the numeric contract (``codegen.targets``: -std=c99 -O2 -ffp-contract=off -fno-math-errno
plus -Wall -Wextra -Werror -Wdouble-promotion) and linked into a cffi extension whose own
wrapper code is compiled with Python's defaults.  Builds are cached by a content hash of the
sources, flags, compiler and Python ABI under ``$BUSR_CACHE`` (default
``$XDG_CACHE_HOME/busr`` or ``~/.cache/busr``).  Each build happens in a private temporary
folder and is moved into place with an atomic rename, so parallel runs are safe.
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import json
import os
import shlex
import subprocess
import sys
import sysconfig
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from types import ModuleType
from typing import Any

import cffi

from codegen.generator import GeneratedCode, generate
from codegen.targets import TARGETS

CACHE_ENV = "BUSR_CACHE"
PIC_FLAGS = ("-fPIC",)
PREAMBLE = "".join(
    f'#include "{h}"\n'
    for h in (
        "busr_numeric.h",
        "busr_trig.h",
        "busr_frames.h",
        "busr_consensus.h",
        "busr_adrc.h",
        "busr_pid.h",
        "busr_allocation.h",
        "busr_controller.h",
    )
)


class BuildError(RuntimeError):
    """The generated C did not compile (the message holds the compiler's output)."""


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


def cache_dir() -> Path:
    """Where builds are kept: $BUSR_CACHE, else $XDG_CACHE_HOME/busr, else ~/.cache/busr."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "busr"


def host_compiler() -> list[str]:
    """The host C compiler command ($CC, default gcc)."""
    return shlex.split(os.environ.get("CC") or "gcc")


@cache
def _compiler_version(cc: tuple[str, ...]) -> str:
    try:
        out = subprocess.run([*cc, "--version"], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError) as e:
        raise BuildError(f"host compiler {' '.join(cc)!r} is not usable: {e}") from None
    return out.splitlines()[0] if out else ""


def compile_flags() -> list[str]:
    """Flags for the generated sources of the host build."""
    return [*TARGETS["host"].flags, *PIC_FLAGS]


def build_key(code: GeneratedCode, cc: list[str], flags: list[str]) -> str:
    """Content hash of everything that determines the built module."""
    blob = json.dumps(
        {
            "files": code.all_files(),
            "cc": cc,
            "cc_version": _compiler_version(tuple(cc)),
            "flags": flags,
            "cffi": cffi.__version__,
            "abi": sysconfig.get_config_var("EXT_SUFFIX"),
            "python": sys.version,
            "preamble": PREAMBLE,
        },
        sort_keys=True,
    )
    return hashlib.sha256(blob.encode("utf-8")).hexdigest()


_loaded: dict[str, Build] = {}


def build(code: GeneratedCode) -> Build:
    """Build (or fetch from the cache) and load the cffi module of host sources ``code``."""
    if code.target != "host":
        raise ValueError(f"SIL builds need host sources, not {code.target}")
    cc = host_compiler()
    flags = compile_flags()
    key = build_key(code, cc, flags)
    if key in _loaded:
        return _loaded[key]
    name = f"_busr_sil_{code.numeric}_{key[:16]}"
    so_dir = cache_dir() / "sil"
    so_path = so_dir / (name + (sysconfig.get_config_var("EXT_SUFFIX") or ".so"))
    if not so_path.is_file():
        so_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(prefix=f"{name}.", dir=so_dir) as tmp:
            built = _compile(code, name, Path(tmp), cc, flags)
            os.replace(built, so_path)
    module = _load(name, so_path)
    b = Build(key, code.numeric, int(code.manifest["inputs"]["max_neighbours"]), so_path, module)
    _loaded[key] = b
    return b


def build_numeric(
    numeric: str, *, max_neighbours: int | None = None, perturb: Mapping[str, int] | None = None
) -> Build:
    """Generate the host sources of ``numeric`` (default config) and build them."""
    return build(generate("host", numeric, max_neighbours=max_neighbours, perturb=perturb))


def _compile(code: GeneratedCode, name: str, tmp: Path, cc: list[str], flags: list[str]) -> Path:
    src = tmp / "src"
    src.mkdir()
    for fname, text in code.all_files().items():
        (src / fname).write_text(text, encoding="utf-8")
    objects = []
    for fname in code.sources:
        obj = tmp / (Path(fname).stem + ".o")
        cmd = [*cc, *flags, "-I", str(src), "-c", str(src / fname), "-o", str(obj)]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise BuildError(f"{' '.join(cmd)}\n{proc.stdout}{proc.stderr}")
        objects.append(str(obj))
    ffi = cffi.FFI()
    ffi.cdef(code.files["busr.cdef"])
    ffi.set_source(name, PREAMBLE, include_dirs=[str(src)], extra_objects=objects, libraries=["m"])
    try:
        return Path(ffi.compile(tmpdir=str(tmp), verbose=False))
    except Exception as e:  # distutils/setuptools raise their own CompileError/LinkError types
        raise BuildError(f"cffi build of {name} failed: {e}") from e


def _load(name: str, path: Path) -> ModuleType:
    loader = importlib.machinery.ExtensionFileLoader(name, str(path))
    spec = importlib.util.spec_from_file_location(name, str(path), loader=loader)
    if spec is None:
        raise BuildError(f"cannot load {path}")
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module
