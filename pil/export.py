"""``busr firmware export``: a self-contained firmware project for one robot of a scenario.

The folder holds the generated sources (controller, the robot's ``busr_config``, protocol, PIL
glue), the firmware glue copied from ``firmware/``, a ``CMakeLists.txt`` with a toolchain file
under ``cmake/``, a plain ``Makefile``, the size and stack report tool (``tools/``), the
scenario file, ``busr-export.json`` (the inputs) and a README with the board's pin map and how
to build, flash and connect.  Nothing in it refers back to this checkout; the same inputs give
byte-identical files.  What goes into each image is ``pil.project``'s description, the one
``busr firmware build`` compiles.
"""

from __future__ import annotations

import hashlib
import json
import shlex
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jinja2

import busr
from busr.errors import ConfigError
from busr.numeric.backends import Backend
from busr.protocol import spec
from codegen.config_file import ConfigFile
from codegen.targets import WARNING_FLAGS, Target
from codegen.templating import environment
from pil import boards
from pil.build import ANALYSIS_FLAGS, LINUX_LINK, STM32_LINK
from pil.project import FIRMWARE_DIR, Project, make_project
from pil.toolchain import TOOLS

TEMPLATES = Path(__file__).parent / "templates" / "export"
TOOLS_DIR = Path(__file__).parent
GENERATED = "generated"
EXPORT_JSON = "busr-export.json"

PREFIX = {
    "stm32f407": "arm-none-eabi",
    "jetson": "arm-linux-gnueabihf",
    "jetson-aarch64": "aarch64-linux-gnu",
}


@dataclass(frozen=True)
class Export:
    out: Path
    target: str
    numeric: str
    robot: int
    files: tuple[str, ...]  # every file written, relative to out
    toolchain_file: str
    images: tuple[str, ...]  # the files the build links: busr-pil.elf, ...

    def build_command(self) -> str:
        """The shell line that builds the folder with CMake, from wherever the export was run.

        The toolchain file is given relative to the project folder: CMake looks for a relative
        ``CMAKE_TOOLCHAIN_FILE`` in the build folder first, then in the source folder, so the line
        works from any directory (a path relative to the caller's directory does not)."""
        src = shlex.quote(str(self.out))
        build = shlex.quote(str(self.out / "build"))
        return (
            f"cmake -S {src} -B {build} -DCMAKE_TOOLCHAIN_FILE={self.toolchain_file} && cmake --build {build}"
        )

    def summary(self) -> str:
        return (
            f"busr firmware export: {self.target} {self.numeric}, robot {self.robot} -> {self.out} "
            f"({len(self.files)} files)\n"
            f"  build: {self.build_command()}\n"
            f"  images: {', '.join(self.images)} (see {self.out / 'README.md'})"
        )


def _env() -> jinja2.Environment:
    return environment(TEMPLATES)


def _src(root: str, path: str) -> str:
    return f"{GENERATED}/{path}" if root == "gen" else f"firmware/{path}"


def _make_objects(image: str, sources: list[str]) -> str:
    return " ".join(f"$(OUT)/{image}/{Path(src).with_suffix('.o')}" for src in sources)


def _context(proj: Project, config: ConfigFile, robot: int) -> dict[str, Any]:
    cfg = config.cfg
    t = proj.target
    common = [_src(u.root, u.path) for u in proj.common]
    images = [
        {
            "name": im.name,
            "target": Path(im.file).stem if im.file.endswith(".elf") else im.file,
            "file": im.file,
            "sources": [_src(u.root, u.path) for u in im.units],
            "objects": _make_objects(im.name, [_src(u.root, u.path) for u in im.units]),
            "defines": list(im.defines),
            "summary": im.summary,
        }
        for im in proj.images
    ]
    board_defines = [d for d in proj.defines if d.startswith("BUSR_BOARD_")]
    defines = [d for d in proj.defines if not d.startswith("BUSR_BOARD_")]
    board = boards.read(proj.board) if proj.board else None
    contract = [f for f in t.flags if f not in t.arch_flags and f not in WARNING_FLAGS]
    return {
        "version": busr.__version__,
        "target": t.name,
        "description": t.description,
        "numeric": proj.backend.name,
        "mcu": proj.mcu,
        "robot": robot,
        "robots": cfg.n,
        "scenario": cfg.name,
        "config_file": f"scenario/{config.name}",
        "prefix": PREFIX[t.name],
        "arch_flags": " ".join(t.arch_flags),
        "contract_flags": " ".join(contract),
        "warning_flags": " ".join(WARNING_FLAGS),
        "analysis_flags": " ".join(ANALYSIS_FLAGS),
        "link_flags": " ".join(STM32_LINK if proj.mcu else LINUX_LINK),
        "linker_script": f"firmware/{proj.linker_script}" if proj.linker_script else None,
        "defines": defines,
        "board_defines": board_defines,
        "boards": list(boards.BOARDS.values()),
        "board": board,
        "board_name": proj.board,
        "includes": [GENERATED if p == "." else _src(r, p) for r, p in proj.include_dirs],
        "common": common,
        "images": images,
        "toolchain_file": f"cmake/{PREFIX[t.name]}.cmake",
        "apt": " ".join(t.apt_packages),
        "emulator": TOOLS[t.name].emulator,
        "max_neighbours": proj.max_neighbours,
        "baud": spec.SERIAL_BAUD,
        "can_bitrate": spec.CAN_BITRATE,
        "period_ms": spec.CONTROL_PERIOD_US // 1000,
        "timeout_ms": spec.DEFAULT_TIMEOUT_PERIODS * spec.CONTROL_PERIOD_US // 1000,
        "status_ms": spec.STATUS_PERIOD_US // 1000,
        "quote": shlex.quote,
    }


def export_project(
    target: Target,
    backend: Backend,
    config: ConfigFile,
    robot: int,
    out: Path,
    *,
    board: str | None = None,
) -> Export:
    """Write the project of robot ``robot`` (1-based) of scenario ``config`` into ``out``."""
    if target.name not in PREFIX:
        raise ConfigError(f"target: firmware targets are {', '.join(PREFIX)}, not {target.name!r}")
    proj = make_project(target, backend, config, robots=str(robot), board=board)
    if out.exists() and any(out.iterdir()):
        old = out / EXPORT_JSON
        if not old.is_file():
            raise ConfigError(
                f"out: {out} is not empty and holds no earlier export (give a new or empty folder)"
            )
    ctx = _context(proj, config, robot)
    files: dict[str, bytes] = {}
    for name, text in proj.generated.items():
        files[f"{GENERATED}/{name}"] = text.encode("utf-8")
    for rel in proj.firmware_files:
        files[f"firmware/{rel}"] = (FIRMWARE_DIR / rel).read_bytes()
    files["tools/size_report.py"] = (TOOLS_DIR / "size_report.py").read_bytes()
    files["tools/pil/stack.py"] = (TOOLS_DIR / "stack.py").read_bytes()  # imported as pil.stack
    files["tools/pil/__init__.py"] = b'"""The call-graph analysis of busr, for tools/size_report.py."""\n'
    files[ctx["config_file"]] = config.data
    env = _env()
    rendered = {
        "CMakeLists.txt": "CMakeLists.txt.j2",
        "Makefile": "Makefile.j2",
        "README.md": "README.md.j2",
        ctx["toolchain_file"]: "toolchain.cmake.j2",
        ".gitignore": "gitignore.j2",
    }
    for name, template in rendered.items():
        files[name] = env.get_template(template).render(ctx).encode("utf-8")
    record = {
        "generator": "busr firmware export",
        "version": busr.__version__,
        "target": proj.target.name,
        "numeric": proj.backend.name,
        "board": proj.board,
        "robot": robot,
        "config": {
            "file": ctx["config_file"],
            "name": ctx["scenario"],
            "sha256": config.sha256,
        },
        "max_neighbours": proj.max_neighbours,
        "layout_hash": proj.layout_hash,
        "flags": list(proj.target.flags),
        "images": [im.file for im in proj.images],
        "files": {n: hashlib.sha256(b).hexdigest() for n, b in sorted(files.items())},
    }
    files[EXPORT_JSON] = (json.dumps(record, indent=2) + "\n").encode("utf-8")

    out.mkdir(parents=True, exist_ok=True)
    for sub in (GENERATED, "firmware", "tools", "cmake", "scenario"):
        if (out / sub).is_dir():
            shutil.rmtree(out / sub)  # a re-export leaves no stale source behind
    for name, data in sorted(files.items()):
        p = out / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(data)
    images = tuple(im["file"] for im in ctx["images"])
    return Export(
        out, proj.target.name, proj.backend.name, robot, tuple(sorted(files)), ctx["toolchain_file"], images
    )
