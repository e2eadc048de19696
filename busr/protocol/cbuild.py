"""Build the generated C protocol code as a cffi extension, cached by content hash.

The generated sources are compiled on their own with the strict flags below (``-Werror``: the
generated C must stay warning-free), then linked into a cffi API-mode module by
``sil.cmodule`` (cache folder ``$BUSR_CACHE/protocol``, default ``~/.cache/busr/protocol``); a
change to a template, the spec, the flags or the compiler gives a new key.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path
from types import ModuleType

from sil.cmodule import BuildError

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
]


def compile_objects(files: dict[str, str], out: Path, cflags: list[str] | None = None) -> list[Path]:
    """Write ``files`` into ``out`` and compile every .c with the strict flags; returns the objects."""
    from sil.cmodule import compile_sources, host_compiler

    sources = sorted(name for name in files if name.endswith(".c"))
    try:
        return compile_sources(files, sources, out, host_compiler(), cflags or CFLAGS, src_subdir="")
    except BuildError as e:
        raise RuntimeError(str(e)) from None


@cache
def load(template_dir: str | None = None) -> ModuleType:
    """The compiled cffi module (``.ffi``, ``.lib``) of the generated protocol code."""
    from codegen.protocol_gen import render
    from sil.cmodule import cached_module

    r = render(Path(template_dir) if template_dir else None)
    sources = sorted(name for name in r.files if name.endswith(".c"))
    _, _, module = cached_module(
        "_busr_protocol", r.files, sources, r.cdef, '#include "busr_protocol.h"', CFLAGS, "protocol"
    )
    return module
