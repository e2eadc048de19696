"""Build the generated C protocol code as a cffi extension, cached by content hash.

The generated sources are compiled on their own with the host target's protocol flags
(``codegen.targets``: the numeric contract, ``-Werror`` and the strict warnings, so the generated C
must stay warning-free), then linked into a cffi API-mode module by ``sil.cmodule`` (cache folder
``$BUSR_CACHE/protocol``, default ``~/.cache/busr/protocol``); a change to a template, the spec,
the flags or the compiler gives a new key.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path
from types import ModuleType

from codegen.protocol_gen import render
from codegen.targets import TARGETS
from sil.cmodule import BuildError, cached_module, compile_sources, host_compiler

CFLAGS: tuple[str, ...] = TARGETS["host"].protocol_flags


def compile_objects(files: dict[str, str], out: Path, cflags: list[str] | None = None) -> list[Path]:
    """Write ``files`` into ``out`` and compile every .c with the strict flags; returns the objects."""
    sources = sorted(name for name in files if name.endswith(".c"))
    try:
        return compile_sources(files, sources, out, host_compiler(), cflags or CFLAGS, src_subdir="")
    except BuildError as e:
        raise RuntimeError(str(e)) from None


@cache
def load(template_dir: str | None = None) -> ModuleType:
    """The compiled cffi module (``.ffi``, ``.lib``) of the generated protocol code."""
    r = render(Path(template_dir) if template_dir else None)
    sources = sorted(name for name in r.files if name.endswith(".c"))
    _, _, module = cached_module(
        "_busr_protocol", r.files, sources, r.cdef, '#include "busr_protocol.h"', CFLAGS, "protocol"
    )
    return module
