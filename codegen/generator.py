"""The generator: reference blocks -> C99 sources for one (target, numeric) pair.

``generate_for`` (a resolved target and backend, a scenario file read once; ``generate``: the same
by name and path) traces the reference blocks (``codegen.blocks``: one C function per block, one C
file per reference module) and renders them into the file skeletons of ``codegen/templates``,
beside the numeric ops, the constants as exact literals, the structs of the struct model and
the cffi declarations.  The output depends only on its inputs (target, numeric, config file,
templates, maximum neighbour count), so the same inputs give byte-identical files; the
manifest records those inputs and a hash of every file.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jinja2

import busr
from busr.control import controller as ctl
from busr.errors import ConfigError
from busr.numeric import structs
from busr.numeric.backends import Backend, Fixed, Value
from busr.numeric.constants import constants
from codegen.blocks import ModuleCode, controller_modules
from codegen.config_c import parse_robots, render_config
from codegen.config_file import ConfigFile, read_config_file
from codegen.cprint import dims_text
from codegen.literals import c_literal, real_literal
from codegen.targets import Target, resolve
from codegen.templating import environment

TEMPLATE_DIR = Path(__file__).parent / "templates"
DEFAULT_MAX_NEIGHBOURS = 8
"""Neighbour slots of a build without a config: enough for rings, grids and small meshes."""

NUMERIC_OPS = (
    "busr_real busr_add(busr_real a, busr_real b)",
    "busr_real busr_sub(busr_real a, busr_real b)",
    "busr_real busr_mul(busr_real a, busr_real b)",
    "busr_real busr_div(busr_real a, busr_real b)",
    "busr_real busr_neg(busr_real a)",
    "busr_real busr_abs(busr_real a)",
    "busr_real busr_sqrt(busr_real a)",
    "busr_real busr_mul_int(busr_real a, int32_t k)",
    "int32_t busr_round_to_int(busr_real a)",
    "int busr_lt(busr_real a, busr_real b)",
    "int busr_le(busr_real a, busr_real b)",
    "int busr_gt(busr_real a, busr_real b)",
    "int busr_ge(busr_real a, busr_real b)",
    "int busr_eq(busr_real a, busr_real b)",
    "busr_real busr_min(busr_real a, busr_real b)",
    "busr_real busr_max(busr_real a, busr_real b)",
    "busr_real busr_clamp(busr_real a, busr_real lo, busr_real hi)",
    "int busr_within(busr_real a, busr_real limit)",
)
"""The ops of busr_numeric.h as cffi declares them (they are static inline in the header)."""

SKELETONS = (
    "busr_numeric.h.j2",
    "busr_constants.h.j2",
    "busr_types.h.j2",
    "busr_block.h.j2",
    "busr_block.c.j2",
    "busr_batch.h.j2",
    "busr_batch.c.j2",
    "busr.cdef.j2",
    "_macros.j2",
)
"""Every template: file skeletons, struct declarations, the numeric ops and the batch loop."""
CONFIG_TEMPLATES = ("busr_config.h.j2", "busr_config.c.j2")
"""The skeletons of busr_config.h/.c (rendered with ``--robot``)."""
MANIFEST = "manifest.json"


@dataclass
class GeneratedCode:
    """Generated sources (name -> text) and the manifest that describes them."""

    target: str
    numeric: str
    files: dict[str, str]
    manifest: dict[str, Any]
    overridden_templates: list[str] = field(default_factory=list)

    @property
    def headers(self) -> list[str]:
        """The generated headers, in dependency order."""
        return [n for n in self.files if n.endswith(".h")]

    @property
    def preamble(self) -> str:
        """``#include`` of every generated header (for a cffi module or a test harness)."""
        return "".join(f'#include "{h}"\n' for h in self.headers)

    @property
    def sources(self) -> list[str]:
        """The C translation units."""
        return [n for n in self.files if n.endswith(".c")]

    def all_files(self) -> dict[str, str]:
        """Every output file, manifest included."""
        return {**self.files, MANIFEST: json.dumps(self.manifest, indent=2, sort_keys=True) + "\n"}

    def write(self, out: Path) -> list[Path]:
        """Write every file to ``out`` (created if needed); returns the paths written."""
        out.mkdir(parents=True, exist_ok=True)
        paths = []
        for name, text in self.all_files().items():
            p = out / name
            p.write_bytes(text.encode("utf-8"))
            paths.append(p)
        return paths


def _sha256(data: bytes | str) -> str:
    return hashlib.sha256(data.encode("utf-8") if isinstance(data, str) else data).hexdigest()


def _environment(template_dir: Path | None) -> jinja2.Environment:
    env = environment(*([template_dir] if template_dir is not None else []), TEMPLATE_DIR)
    env.filters["dims"] = _dims
    return env


def _dims(dims: tuple[int | str, ...], max_neighbours: int | None = None) -> str:
    return dims_text(dims, max_neighbours)


def _perturbed(b: Backend, v: Value, delta: int) -> Value:
    """``v`` with ``delta`` added to its raw bit pattern (one ulp / one LSB per unit)."""
    return b.from_bits(b.bits(v) + delta)


def _constant_table(b: Backend, perturb: Mapping[str, int]) -> tuple[list[dict], dict[str, int]]:
    """Rows {macro, literal, value, name} for busr_constants.h, and the polynomial lengths."""
    rows: list[dict] = []
    lengths: dict[str, int] = {}
    unused = set(perturb)

    def row(name: str, macro: str, v: Value) -> None:
        if name in perturb:
            v = _perturbed(b, v, perturb[name])
            unused.discard(name)
        rows.append({"name": name, "macro": macro, "literal": c_literal(b, v), "value": repr(b.to_float(v))})

    for name, v in constants(b).items():
        macro = f"BUSR_K_{name.upper()}"
        if isinstance(v, tuple):
            lengths[name] = len(v)
            for i, c in enumerate(v):
                row(f"{name}[{i}]", f"{macro}_{i}", c)
        else:
            row(name, macro, v)
    if unused:
        raise ValueError(f"perturb: no constant named {sorted(unused)[0]!r}")
    return rows, lengths


def _numeric_context(b: Backend) -> dict[str, Any]:
    ctx: dict[str, Any] = {"name": b.name, "kind": b.kind, "c_type": b.c_type, "bits": b.bits_width}
    if isinstance(b, Fixed):
        ctx.update(frac_bits=b.frac_bits, one=b.one, half=b.half, lsb=repr(b.lsb), max_real=repr(b.max_real))
    else:
        ctx.update(
            suffix="f" if b.bits_width == 32 else "",
            fabs="fabsf" if b.bits_width == 32 else "fabs",
            sqrt="sqrtf" if b.bits_width == 32 else "sqrt",
        )
    return ctx


def generate(
    target: str,
    numeric: str,
    config: str | Path | None = None,
    *,
    max_neighbours: int | None = None,
    template_dir: str | Path | None = None,
    perturb: Mapping[str, int] | None = None,
    robots: str | None = None,
    controller: str | None = None,
    actuators: str | None = None,
) -> GeneratedCode:
    """``generate_for`` of a (target, numeric) pair by name and a scenario file by path."""
    tgt, b = resolve(target, numeric)
    return generate_for(
        tgt,
        b,
        read_config_file(config) if config is not None else None,
        max_neighbours=max_neighbours,
        template_dir=template_dir,
        perturb=perturb,
        robots=robots,
        controller=controller,
        actuators=actuators,
    )


def generate_for(
    target: Target,
    backend: Backend,
    config: ConfigFile | None = None,
    *,
    max_neighbours: int | None = None,
    template_dir: str | Path | None = None,
    perturb: Mapping[str, int] | None = None,
    robots: str | None = None,
    controller: str | None = None,
    actuators: str | None = None,
) -> GeneratedCode:
    """Generate the C sources of ``target`` with ``backend``.

    ``config`` (a scenario file, read) sets BUSR_MAX_NEIGHBOURS to its largest in-degree
    unless ``max_neighbours`` is given; without either it is DEFAULT_MAX_NEIGHBOURS.
    Templates found in ``template_dir`` replace the built-in ones of the same name.
    ``perturb`` (constant name -> raw-bit delta, e.g. {"inv_sqrt2": 1}) is a test hook that
    shifts constants by ulps/LSBs; it is recorded in the manifest and in the constants header.
    ``robots`` (``"N"`` or ``"all"``, with ``config``) also writes busr_config.h/.c: those robots'
    parameters as ``const busr_params`` (controller: the scenario's unless given; actuators:
    ``limited`` on a firmware target, as the firmware always runs, the scenario's on the host).
    """
    tgt, b = target, backend
    config_info = None
    needed = 1
    if robots is not None and config is None:
        raise ConfigError("robot: needs --config FILE (the scenario the robots come from)")
    if config is not None:
        needed = config.cfg.max_neighbours
        config_info = {"name": config.cfg.name, "file": config.name, "sha256": config.sha256}
    if max_neighbours is None:
        max_neighbours = needed if config is not None else DEFAULT_MAX_NEIGHBOURS
    if not needed <= max_neighbours <= 1024:
        raise ConfigError(
            f"max_neighbours: must be {needed}..1024 (the config's largest in-degree is {needed})"
        )

    tdir = Path(template_dir) if template_dir is not None else None
    if tdir is not None and not tdir.is_dir():
        raise ConfigError(f"templates: {tdir} is not a directory")
    env = _environment(tdir)
    perturb = dict(perturb or {})
    ctx = _context(tgt, b, max_neighbours, perturb)

    template_hashes: dict[str, dict[str, str]] = {}
    overridden: list[str] = []
    cfg = config.cfg if config is not None else None
    with_config = robots is not None and cfg is not None
    for name in sorted((*SKELETONS, *(CONFIG_TEMPLATES if with_config else ()))):
        source, origin = _template_source(env, name, tdir)
        template_hashes[name] = {"sha256": _sha256(source), "origin": origin}
        if origin == "override":
            overridden.append(name)
    files = _render_files(env, ctx, tgt, controller_modules(b, max_neighbours), max_neighbours)
    if with_config:
        chosen = parse_robots(robots, cfg.n)
        files.update(
            render_config(
                env,
                b,
                cfg,
                chosen,
                controller or cfg.controller,
                actuators or ("limited" if tgt.name != "host" else cfg.actuators),
                config.name,
            )
        )

    manifest = {
        "generator": "busr codegen",
        "version": busr.__version__,
        "inputs": {
            "target": tgt.name,
            "numeric": b.name,
            "config": config_info,
            "max_neighbours": max_neighbours,
            "templates": template_hashes,
            "perturbed": perturb or None,
        },
        "compiler": {"command": tgt.compiler, "flags": list(tgt.flags)},
        "files": {n: {"sha256": _sha256(t), "bytes": len(t.encode("utf-8"))} for n, t in files.items()},
    }
    return GeneratedCode(tgt.name, b.name, files, manifest, overridden)


def _render_files(
    env: jinja2.Environment, ctx: dict[str, Any], tgt: Target, modules: list[ModuleCode], max_neighbours: int
) -> dict[str, str]:
    """Every output file, in dependency order."""

    def render(template: str, out: str, **extra: Any) -> None:
        files[out] = env.get_template(template).render(ctx, filename=out, **extra)

    files: dict[str, str] = {}
    render("busr_numeric.h.j2", "busr_numeric.h")
    render("busr_constants.h.j2", "busr_constants.h")
    render("busr_types.h.j2", "busr_types.h")
    for m in modules:
        common = {"summary": m.summary, "mirrors": m.mirrors}
        render("busr_block.h.j2", m.header, prototypes=m.prototypes, **common)
        includes = sorted(m.includes | {"busr_constants.h"})
        render(
            "busr_block.c.j2", m.source, header=m.header, includes=includes, functions=m.functions, **common
        )
    render("busr_batch.h.j2", "busr_batch.h")
    render("busr_batch.c.j2", "busr_batch.c")
    if tgt.name == "host":
        render(
            "busr.cdef.j2",
            "busr.cdef",
            numeric_ops=NUMERIC_OPS,
            cdef_prototypes=[(m.header, m.cdef_prototypes) for m in modules],
        )
    return files


def _template_source(env: jinja2.Environment, name: str, tdir: Path | None) -> tuple[str, str]:
    source, _, _ = env.loader.get_source(env, name)  # type: ignore[union-attr]
    origin = "override" if tdir is not None and (tdir / name).is_file() else "builtin"
    return source, origin


def _context(tgt: Target, b: Backend, max_neighbours: int, perturb: Mapping[str, int]) -> dict[str, Any]:
    rows, lengths = _constant_table(b, perturb)
    return {
        "version": busr.__version__,
        "target": tgt,
        "num": _numeric_context(b),
        "lit": lambda x: real_literal(b, x),
        "constants": rows,
        "poly": lengths,
        "perturbed": dict(perturb),
        "max_neighbours": max_neighbours,
        "structs": [structs.describe(cls) for cls in ctl.STRUCTS],
        "c_constants": ctl.C_CONSTANTS,
    }
