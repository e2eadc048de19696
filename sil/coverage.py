"""Line and branch coverage of the generated C under SIL (gcc ``--coverage``, ``gcov -b``).

``coverage_build(numeric)`` compiles the host sources with the numeric contract's flags plus
``--coverage -O0`` (``-O0`` so that every ``?:``, ``&&`` and ``if`` of the generated C stays a
branch gcov can count) into a persistent folder of the cache, keyed by content hash like every
build, and loads it as a ``sil.build.Build``.  The cffi module also exports
``busr_cov_reset`` and ``busr_cov_dump`` (libgcov's ``__gcov_reset`` / ``__gcov_dump``).

``collect(builds)`` writes the counters of this process since the last ``reset`` into a private
folder (``GCOV_PREFIX``), runs ``gcov --json-format`` on them and returns the counts per
generated file (``Counts``); counts from many processes or machines add up (``merge``), and
``summary`` turns them into covered/total lines and branches per file.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import subprocess
import sysconfig
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import cffi

from codegen.generator import generate
from codegen.targets import TARGETS
from sil.build import Build
from sil.cmodule import BuildError, _load, cache_dir, compile_sources, content_key, host_compiler

COVERAGE_FLAGS = ("--coverage", "-O0")
_CDEF = "void busr_cov_dump(void);\nvoid busr_cov_reset(void);\n"
_PREAMBLE = (
    "\nextern void __gcov_dump(void);\nextern void __gcov_reset(void);\n"
    "void busr_cov_dump(void) { __gcov_dump(); }\nvoid busr_cov_reset(void) { __gcov_reset(); }\n"
)

Counts = dict[str, dict[str, dict[str, int]]]
"""file -> {"lines": {line: count}, "branches": {"line:index": count}}"""

_builds: dict[str, tuple[Build, Path, list[str]]] = {}


def gcov_command() -> list[str]:
    """gcov of the host compiler (``$GCOV``, default gcov)."""
    return (os.environ.get("GCOV") or "gcov").split()


def require_gcov() -> None:
    """A BuildError naming the package when gcov is missing."""
    try:
        subprocess.run([*gcov_command(), "--version"], capture_output=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        raise BuildError("coverage needs gcov (Debian: apt-get install gcc, which ships it)") from None


def coverage_build(numeric: str, max_neighbours: int | None = None) -> Build:
    """The instrumented host build of ``numeric`` (cached by content hash)."""
    code = generate("host", numeric, max_neighbours=max_neighbours)
    files = code.all_files()
    cc = host_compiler()
    flags = [*TARGETS["host"].flags, *COVERAGE_FLAGS, "-fPIC"]
    cdef = code.files["busr.cdef"] + _CDEF
    preamble = code.preamble + _PREAMBLE
    key = content_key(files, cc, flags, extra=cdef + preamble + " ".join(code.sources))
    if key in _builds:
        return _builds[key][0]
    name = f"_busr_cov_{code.numeric}_{key[:16]}"
    out = cache_dir() / "cov" / name
    so = out / (name + (sysconfig.get_config_var("EXT_SUFFIX") or ".so"))
    out.mkdir(parents=True, exist_ok=True)
    with open(out / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # one process builds, the others wait and load
        if not so.is_file():
            objects = compile_sources(files, code.sources, out, cc, flags)
            ffi = cffi.FFI()
            ffi.cdef(cdef)
            ffi.set_source(name, preamble, include_dirs=[str(out / "src")],
                           extra_objects=[str(o) for o in objects], libraries=["m"],
                           extra_link_args=["--coverage"])  # fmt: skip
            with tempfile.TemporaryDirectory(dir=out) as tmp:
                try:
                    built = Path(ffi.compile(tmpdir=tmp, verbose=False))
                except Exception as e:  # setuptools raises its own error types
                    raise BuildError(f"cffi build of {name} failed: {e}") from e
                os.replace(built, so)
    module = _load(name, so)
    b = Build(key, code.numeric, int(code.manifest["inputs"]["max_neighbours"]), so, module)
    _builds[key] = (b, out, list(code.sources))
    return b


def reset() -> None:
    """Zero the counters of every coverage build loaded in this process."""
    for b, _, _ in _builds.values():
        b.lib.busr_cov_reset()


def collect() -> Counts:
    """The counts of every coverage build loaded in this process since the last ``reset``
    (which this also does)."""
    require_gcov()
    counts: Counts = {}
    with tempfile.TemporaryDirectory(prefix="busr-gcov-") as tmp:
        saved = {k: os.environ.get(k) for k in ("GCOV_PREFIX", "GCOV_PREFIX_STRIP")}
        os.environ["GCOV_PREFIX"] = tmp
        os.environ["GCOV_PREFIX_STRIP"] = "0"
        try:
            for b, _, _ in _builds.values():
                b.lib.busr_cov_dump()
                b.lib.busr_cov_reset()
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        for b, out, sources in _builds.values():
            mirror = Path(tmp + str(out))
            if not mirror.is_dir():
                continue
            for src in sources:
                stem = Path(src).stem
                shutil.copy(out / f"{stem}.gcno", mirror / f"{stem}.gcno")
                _add(counts, b.numeric, _gcov_json(mirror, out / "src" / src))
    return counts


def _gcov_json(objdir: Path, source: Path) -> list[dict[str, Any]]:
    proc = subprocess.run(
        [*gcov_command(), "-b", "-j", "-t", "-o", str(objdir), str(source)],
        capture_output=True, text=True, cwd=objdir,
    )  # fmt: skip
    if proc.returncode != 0:
        raise BuildError(f"gcov failed on {source.name}: {proc.stderr.strip()}")
    files: list[dict[str, Any]] = []
    for line in proc.stdout.splitlines():
        line = line.strip()
        if line.startswith("{"):
            files += json.loads(line).get("files", [])
    return files


def _add(counts: Counts, numeric: str, files: Iterable[dict[str, Any]]) -> None:
    for f in files:
        name = f"{numeric}/{Path(f['file']).name}"
        entry = counts.setdefault(name, {"lines": {}, "branches": {}})
        for ln in f.get("lines", []):
            key = str(ln["line_number"])
            entry["lines"][key] = entry["lines"].get(key, 0) + int(ln["count"])
            for i, br in enumerate(ln.get("branches", [])):
                bkey = f"{key}:{i}"
                entry["branches"][bkey] = entry["branches"].get(bkey, 0) + int(br["count"])


def merge(a: Counts, b: Counts) -> Counts:
    """Counts of two collections added up (``a`` is updated and returned)."""
    for name, entry in b.items():
        dst = a.setdefault(name, {"lines": {}, "branches": {}})
        for kind in ("lines", "branches"):
            for k, v in entry[kind].items():
                dst[kind][k] = dst[kind].get(k, 0) + v
    return a


def summary(counts: Counts) -> dict[str, dict[str, Any]]:
    """file -> {"lines": {covered, total, percent}, "branches": {covered, total, percent,
    "uncovered": ["line:index", ...]}}."""
    out: dict[str, dict[str, Any]] = {}
    for name in sorted(counts):
        entry = counts[name]
        row: dict[str, Any] = {}
        for kind in ("lines", "branches"):
            values = entry[kind]
            covered = sum(1 for v in values.values() if v > 0)
            total = len(values)
            row[kind] = {"covered": covered, "total": total,
                         "percent": round(100.0 * covered / total, 2) if total else 100.0}  # fmt: skip
        row["branches"]["uncovered"] = sorted(
            (k for k, v in entry["branches"].items() if v == 0), key=lambda k: tuple(map(int, k.split(":")))
        )
        out[name] = row
    return out


@contextlib.contextmanager
def counting() -> Any:
    """``with counting() as got:`` resets the counters, and on exit puts the counts in ``got``."""
    reset()
    got: Counts = {}
    yield got
    got.update(collect())
