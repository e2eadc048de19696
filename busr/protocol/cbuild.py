"""Build the generated C protocol code as a cffi extension, cached by content hash.

The generated sources are compiled on their own with the strict flags below (``-Werror``: the
generated C must stay warning-free), then linked into a cffi API-mode module.  The cache folder is
``$BUSR_CACHE_DIR/protocol`` (default ``~/.cache/busr/protocol``); a change to a template, the
spec, the flags or the compiler gives a new key.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from functools import cache
from pathlib import Path
from types import ModuleType

CC = os.environ.get("CC", "cc")
CFLAGS = [
    "-std=c99",
    "-O2",
    "-Wall",
    "-Wextra",
    "-Werror",
    "-Wconversion",
    "-Wsign-conversion",
    "-Wdouble-promotion",
    "-Wshadow",
    "-Wstrict-prototypes",
    "-pedantic",
    "-ffp-contract=off",
    "-fno-math-errno",
    "-fPIC",
]


def cache_root() -> Path:
    base = os.environ.get("BUSR_CACHE_DIR") or os.path.join(os.path.expanduser("~"), ".cache", "busr")
    return Path(base) / "protocol"


def _compiler_id() -> str:
    try:
        return subprocess.run([CC, "--version"], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError) as e:
        raise RuntimeError(f"C compiler {CC!r} not usable: {e}") from None


def compile_objects(files: dict[str, str], out: Path, cflags: list[str] | None = None) -> list[Path]:
    """Write ``files`` into ``out`` and compile every .c with the strict flags; returns the objects."""
    out.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        (out / name).write_text(text, encoding="utf-8")
    objs = []
    for name in sorted(files):
        if name.endswith(".c"):
            obj = out / (name[:-2] + ".o")
            cmd = [CC, *(cflags or CFLAGS), "-I", str(out), "-c", str(out / name), "-o", str(obj)]
            r = subprocess.run(cmd, capture_output=True, text=True)
            if r.returncode != 0:
                raise RuntimeError(f"compiling {name} failed:\n{r.stderr}")
            objs.append(obj)
    return objs


def _build(key: str, files: dict[str, str], cdef: str, dest: Path) -> None:
    import cffi

    dest.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f"{key}-", dir=dest.parent))
    try:
        objs = compile_objects(files, work / "src")
        ffi = cffi.FFI()
        ffi.cdef(cdef)
        ffi.set_source(
            f"_busr_protocol_{key}",
            '#include "busr_protocol.h"',
            include_dirs=[str(work / "src")],
            extra_objects=[str(o) for o in objs],
            extra_compile_args=["-std=c99", "-O2"],
        )
        ffi.compile(tmpdir=str(work / "build"), verbose=False)
        (work / "out").mkdir()
        for so in (work / "build").glob(f"_busr_protocol_{key}*"):
            if so.suffix in (".so", ".pyd"):
                shutil.copy2(so, work / "out" / so.name)
        for name, text in files.items():
            (work / "out" / name).write_text(text, encoding="utf-8")
        try:
            os.replace(work / "out", dest)
        except OSError:
            if not dest.is_dir():  # another process may have won the race
                raise
    finally:
        shutil.rmtree(work, ignore_errors=True)


@cache
def load(template_dir: str | None = None) -> ModuleType:
    """The compiled cffi module (``.ffi``, ``.lib``) of the generated protocol code."""
    from codegen.protocol_gen import render

    r = render(Path(template_dir) if template_dir else None)
    h = hashlib.sha256()
    for name in sorted(r.files):
        h.update(name.encode() + b"\0" + r.files[name].encode() + b"\0")
    h.update(r.cdef.encode())
    h.update(" ".join(CFLAGS).encode())
    h.update(_compiler_id().encode())
    h.update(f"{sys.version_info[:2]} {sysconfig.get_platform()}".encode())
    key = h.hexdigest()[:16]
    dest = cache_root() / key
    if not any(dest.glob(f"_busr_protocol_{key}*")):
        _build(key, r.files, r.cdef, dest)
    so = next(dest.glob(f"_busr_protocol_{key}*"))
    spec = importlib.util.spec_from_file_location(f"_busr_protocol_{key}", so)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod
