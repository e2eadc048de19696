"""Compile generated C into a cffi (API mode) module, cached by content hash.

Shared by the controller's SIL builds (``sil.build``) and the protocol codec's
(``sil.protocol_build``).  The generated translation units are compiled with exactly the
caller's flags (the numeric contract plus -Werror) and linked into a cffi extension whose own
wrapper code is compiled with Python's defaults.  Builds live under ``$BUSR_CACHE`` (default
``$XDG_CACHE_HOME/busr`` or ``~/.cache/busr``); each is made in a private temporary folder and
moved into place with an atomic rename, so parallel runs are safe.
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
from collections.abc import Iterable, Mapping
from functools import cache
from pathlib import Path
from types import ModuleType

import cffi

CACHE_ENV = "BUSR_CACHE"
PIC_FLAGS = ("-fPIC",)


class BuildError(RuntimeError):
    """The generated C did not compile (the message holds the compiler's output)."""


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
def compiler_version(cc: tuple[str, ...]) -> str:
    try:
        out = subprocess.run([*cc, "--version"], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError) as e:
        raise BuildError(f"host compiler {' '.join(cc)!r} is not usable: {e}") from None
    return out.splitlines()[0] if out else ""


def content_key(files: Mapping[str, str], cc: list[str], flags: Iterable[str], extra: str = "") -> str:
    """Hash of everything that determines a built module."""
    blob = json.dumps(
        {
            "files": dict(files),
            "cc": cc,
            "cc_version": compiler_version(tuple(cc)),
            "flags": list(flags),
            "cffi": cffi.__version__,
            "abi": sysconfig.get_config_var("EXT_SUFFIX"),
            "python": sys.version,
            "extra": extra,
        },
        sort_keys=True,
    )
    return hashlib.sha256(blob.encode("utf-8")).hexdigest()


def compile_sources(
    files: Mapping[str, str],
    sources: Iterable[str],
    out: Path,
    cc: list[str],
    flags: Iterable[str],
    src_subdir: str = "src",
) -> list[Path]:
    """Write ``files`` into ``out/src_subdir`` and compile each of ``sources`` into ``out``;
    returns the objects."""
    src = out / src_subdir
    src.mkdir(parents=True, exist_ok=True)
    for fname, text in files.items():
        (src / fname).write_text(text, encoding="utf-8")
    objects = []
    for fname in sources:
        obj = out / (Path(fname).stem + ".o")
        cmd = [*cc, *flags, "-I", str(src), "-c", str(src / fname), "-o", str(obj)]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise BuildError(f"{' '.join(cmd)}\n{proc.stdout}{proc.stderr}")
        objects.append(obj)
    return objects


def cached_module(
    prefix: str,
    files: Mapping[str, str],
    sources: Iterable[str],
    cdef: str,
    preamble: str,
    flags: Iterable[str],
    subdir: str,
) -> tuple[str, Path, ModuleType]:
    """Build (or take from the cache) and load a cffi module; returns (key, path, module)."""
    cc = host_compiler()
    flags = [*flags, *PIC_FLAGS]
    sources = list(sources)
    key = content_key(files, cc, flags, extra=cdef + preamble + " ".join(sources))
    name = f"{prefix}_{key[:16]}"
    so_dir = cache_dir() / subdir
    so_path = so_dir / (name + (sysconfig.get_config_var("EXT_SUFFIX") or ".so"))
    if not so_path.is_file():
        so_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(prefix=f"{name}.", dir=so_dir) as tmp:
            objects = compile_sources(files, sources, Path(tmp), cc, flags)
            ffi = cffi.FFI()
            ffi.cdef(cdef)
            ffi.set_source(
                name,
                preamble,
                include_dirs=[str(Path(tmp) / "src")],
                extra_objects=[str(o) for o in objects],
                libraries=["m"],
            )
            try:
                built = Path(ffi.compile(tmpdir=tmp, verbose=False))
            except Exception as e:  # setuptools raises its own CompileError/LinkError types
                raise BuildError(f"cffi build of {name} failed: {e}") from e
            os.replace(built, so_path)
    return key, so_path, _load(name, so_path)


def _load(name: str, path: Path) -> ModuleType:
    if name in sys.modules:
        return sys.modules[name]
    loader = importlib.machinery.ExtensionFileLoader(name, str(path))
    spec = importlib.util.spec_from_file_location(name, str(path), loader=loader)
    if spec is None:
        raise BuildError(f"cannot load {path}")
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    sys.modules[name] = module
    return module
