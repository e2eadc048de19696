"""``busr firmware build``: generate the controller and protocol C, cross-compile the firmware with
the target's flags (codegen.targets: the numeric contract plus -Wall -Wextra -Werror), and report
flash, RAM and the deepest stack.

Output folder: ``gen/`` (generated controller + busr_config + protocol + PIL glue), ``obj/``
(objects, ``.su`` and ``.ci`` files), the images, and ``build.json`` (the report).
  stm32f407: ``busr-pil.elf`` (PIL server on USART1, semihosting exit), ``busr-fw.elf`` (the
             50 Hz thruster/servo node: protocol receiver, PWM, watchdog, status heartbeat) and
             ``busr-onboard.elf`` (the same node with the controller on board: typed inputs over
             USART1, busr_step in the 50 Hz loop, telemetry; the scenario's parameters built in).
  jetson, jetson-aarch64:
             ``busr-jetson`` (static Linux program: ``--pil`` or the deployment links).
What goes into each image is ``pil.project``'s description, shared with ``busr firmware export``.

The deployment images authenticate commands (``-DBUSR_AUTH``): the robot's key comes from its key
file (``key_file``), or, without one, from the key file ``robot-N.keys`` beside the output folder
(in its parent; created with mode 0600 for the host to use when it does not exist yet), never
inside it; ``plain`` builds the E2E-only images for bench work.  The PIL image never holds a key.
Every file that holds the key is written mode 0600 and never readable by others on the way: the
key's C file and object are made in a private (0700) folder and removed after the link, and the
images that link them (``.elf``, ``.bin``, ``.hex``) are linked there, made 0600 (``busr-jetson``:
0700, runnable by its owner) and only then moved into the output folder.  The stm32f407 images get
``.bin`` (the flash content from 0x08000000) and ``.hex`` beside their ``.elf``, as an exported
project's build does.
``bench_weak_nonce`` (``-DBUSR_BENCH_WEAK_NONCE``, emulators and benches only) lets an authenticated
node start sessions without a working RNG (by default it reports WEAK_NONCE and refuses
authenticated commands).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import tempfile
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from busr.errors import ConfigError
from busr.numeric.backends import Backend
from busr.protocol.keys import load_keys, new_keys
from codegen.config_file import ConfigFile
from codegen.targets import Target
from pil.project import FIRMWARE_DIR, MAX_ROBOTS, Project, Unit, make_project
from pil.size_report import (
    EXCEPTION_FRAME,
    FLASH_BYTES,
    SRAM_BYTES,
    STM32_ISRS,
    Image,
    call_graph_files,
    linux_image,
    parse_sections,
    report_lines,
    stm32_image,
)
from pil.toolchain import Tools, require

ANALYSIS_FLAGS = ("-fstack-usage", "-fcallgraph-info=su", "-ffunction-sections", "-fdata-sections", "-g")
STM32_LINK = ("-nostartfiles", "--specs=nano.specs", "-Wl,--gc-sections", "-Wl,--fatal-warnings")
LINUX_LINK = ("-static", "-Wl,--gc-sections")

__all__ = [
    "EXCEPTION_FRAME",
    "FIRMWARE_DIR",
    "FLASH_BYTES",
    "MAX_ROBOTS",
    "SRAM_BYTES",
    "STM32_ISRS",
    "BuildError",
    "FirmwareBuild",
    "Image",
    "build_firmware",
]


class BuildError(RuntimeError):
    """The cross compiler or linker failed (the message holds its output)."""


@dataclass
class FirmwareBuild:
    target: str
    numeric: str
    out: str
    flags: list[str]
    max_neighbours: int | None  # None: an image built elsewhere, read from its hello
    max_robots: int
    layout_hash: int
    images: dict[str, Image]
    board: str | None = None
    robot_id: int = 1
    config_robots: list[int] = field(default_factory=list)  # robots whose parameters are built in
    authenticated: bool = False  # the deployment images require authenticated commands
    key_file: str = ""  # where the built-in key came from (the key itself is not in the report)
    bench_weak_nonce: bool = False  # sessions without a working RNG (emulators, benches)

    def image(self, name: str) -> Path:
        return Path(self.images[name].path)

    def to_dict(self) -> dict:
        return asdict(self)

    def report(self) -> str:
        board = f" ({self.board})" if self.board else ""
        lines = [f"busr firmware: {self.target}{board} {self.numeric} -> {self.out}"]
        if self.authenticated:
            lines.append(f"  robot {self.robot_id}, authenticated commands, key from {self.key_file}")
            if self.bench_weak_nonce:
                lines.append("  bench build: sessions start without a working RNG (emulators only)")
        else:
            lines.append(f"  robot {self.robot_id}, plain E2E commands (no authentication: bench work only)")
        for name, im in self.images.items():
            lines += report_lines(name, im, self.target == "stm32f407")
        return "\n".join(lines)


def _run(cmd: list[str], cwd: Path | None = None) -> str:
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd)
    if proc.returncode != 0:
        raise BuildError(f"{' '.join(cmd)}\n{proc.stdout}{proc.stderr}")
    if proc.stderr.strip():  # -Werror turns warnings into errors; anything left is still shown
        raise BuildError(f"{' '.join(cmd)} printed diagnostics:\n{proc.stderr}")
    return proc.stdout


def build_firmware(
    target: Target,
    backend: Backend,
    out: Path,
    config: ConfigFile | None = None,
    *,
    extra_cflags: tuple[str, ...] = (),
    max_robots: int = MAX_ROBOTS,
    board: str | None = None,
    robots: str | None = None,
    robot_id: int | None = None,
    key_file: Path | None = None,
    plain: bool = False,
    bench_weak_nonce: bool = False,
    perturb: dict[str, int] | None = None,
    progress: Callable[[str], None] | None = None,
) -> FirmwareBuild:
    """Generate, cross-compile and link the firmware of ``target`` with ``backend`` into ``out``
    (``config``: the scenario file, read once by the caller).

    ``robots`` / ``robot_id`` / ``board`` / ``perturb``: as ``pil.project.make_project``.  The
    deployment images of robot ``robot_id`` hold its key from ``key_file`` (default: a new key file
    beside ``out``) unless ``plain``.  ``progress(name)`` is called after each compiled object and
    linked image."""
    if plain and key_file is not None:
        raise ConfigError("key: --plain builds without authentication, give no key file")
    if plain and bench_weak_nonce:
        raise ConfigError("bench-weak-nonce: a --plain build has no session nonce")
    proj = make_project(
        target,
        backend,
        config,
        robots=robots,
        robot_id=robot_id,
        board=board,
        max_robots=max_robots,
        perturb=perturb,
    )
    tools = require(target.name, emulator=False)
    out = out.resolve()
    gen, obj = out / "gen", out / "obj"
    for d in (gen, obj):
        d.mkdir(parents=True, exist_ok=True)
    for name, text in proj.generated.items():
        (gen / name).write_bytes(text.encode("utf-8"))
    _remove_stale_key_files(out)
    key_source = ""
    secret: Path | None = None  # the private folder of the key's C file, object and images
    if not plain and (proj.mcu or key_file is not None):  # a Jetson signs only with a given key
        if key_file is None:
            key_file = default_key_file(out, proj.robot_id)
            if not key_file.exists():
                new_keys(key_file, [proj.robot_id])
        keys = load_keys(str(key_file))
        secret = Path(tempfile.mkdtemp(prefix=".busr-key-", dir=out))  # mode 0700
        _write_private(secret / KEY_SOURCE, _key_source(keys.for_robot(proj.robot_id), proj.robot_id))
        key_source = str(key_file)
    try:
        return _compile_and_link(
            proj, out, tools, secret, key_source, extra_cflags, max_robots, progress,
            bench_weak_nonce,
        )  # fmt: skip
    finally:
        if secret is not None:
            shutil.rmtree(secret, ignore_errors=True)


KEY_SOURCE = "busr_key.c"


def default_key_file(out: Path, robot: int) -> Path:
    """Where a build without ``--key`` keeps robot ``robot``'s key: beside the build folder, so
    that copying or sharing the folder never carries the key, and builds of one robot in one place
    (``build/f32``, ``build/fixed``) share it."""
    return out.resolve().parent / f"robot-{robot}.keys"


def _write_private(path: Path, text: str) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(text)


def _remove_stale_key_files(out: Path) -> None:
    """Key copies an earlier build (of an older busr) left in the folder: its key C file and objects."""
    for stale in (out / "gen" / KEY_SOURCE, *(out / "obj").glob("*/busr_key.*")):
        stale.unlink(missing_ok=True)


def _compile_and_link(
    proj: Project,
    out: Path,
    tools: Tools,
    secret: Path | None,
    key_source: str,
    extra_cflags: tuple[str, ...],
    max_robots: int,
    progress: Callable[[str], None] | None,
    bench_weak_nonce: bool = False,
) -> FirmwareBuild:
    """Compile and link every image of ``proj`` into ``out``; the keyed ones (when ``secret``, the
    private folder holding the key's C file, is given) through ``secret``."""
    gen, obj = out / "gen", out / "obj"
    roots = {"gen": gen, "fw": FIRMWARE_DIR, "secret": secret or out}

    def src(u: Unit) -> Path:
        return roots[u.root] / u.path

    includes = [a for root, path in proj.include_dirs for a in ("-I", str(roots[root] / path))]
    defines = [f"-D{d}" for d in proj.defines]
    cflags = [*proj.target.flags, *ANALYSIS_FLAGS, *extra_cflags, *defines, *includes]

    def run(cmd: list[str]) -> None:
        _run(cmd)
        if progress is not None:
            progress(Path(cmd[-1]).name)

    def compile_unit(u: Unit, where: Path, image_defines: tuple[str, ...] = ()) -> Path:
        where.mkdir(parents=True, exist_ok=True)
        o = where / f"{u.stem}.o"
        flags = list(proj.target.arch_flags) if u.is_asm else [*cflags, *(f"-D{d}" for d in image_defines)]
        run([tools.cc, *flags, "-c", str(src(u)), "-o", str(o)])
        return o

    common = [compile_unit(u, obj) for u in proj.common]
    images: dict[str, Image] = {}
    for spec in proj.images:
        keyed = secret is not None and spec.name != "pil"  # the deployment images check every MAC
        if keyed:
            auth = ("BUSR_AUTH", "BUSR_BENCH_WEAK_NONCE") if bench_weak_nonce else ("BUSR_AUTH",)
            spec = replace(spec, defines=(*spec.defines, *auth))
        objects = [
            compile_unit(u, obj / spec.name, spec.defines) for u in spec.units
        ] + common  # as CMake links
        if keyed:
            assert secret is not None
            objects.append(compile_unit(Unit("secret", KEY_SOURCE), secret / spec.name, spec.defines))
        exe = out / spec.file
        made = (secret if keyed else out) / spec.file  # a keyed image is linked in the private folder
        if proj.mcu:
            assert proj.linker_script is not None
            link = [*proj.target.arch_flags, "-T", str(FIRMWARE_DIR / proj.linker_script), *STM32_LINK]
            link.append(f"-Wl,-Map={exe.with_suffix('.map')}")
        else:
            link = [*proj.target.arch_flags, *LINUX_LINK]
        run([tools.cc, *link, *map(str, objects), "-lm", "-o", str(made)])
        outputs = [made]
        if proj.mcu:  # the raw flash image and Intel hex, as the exported project's build writes
            objcopy = _objcopy(tools.size)
            for fmt, suffix in (("binary", ".bin"), ("ihex", ".hex")):
                _run([objcopy, "-O", fmt, str(made), str(made.with_suffix(suffix))])
                outputs.append(made.with_suffix(suffix))
        if keyed:
            for f in outputs:  # in the 0700 folder, then moved: never readable by others
                f.chmod(0o600 if proj.mcu else 0o700)  # a Linux program stays runnable by its owner
                os.replace(f, out / f.name)
        sections = parse_sections(_run([tools.size, "-A", str(exe)]))
        ci = call_graph_files(objects)
        images[spec.name] = stm32_image(exe, sections, ci) if proj.mcu else linux_image(exe, sections, ci)

    result = FirmwareBuild(
        proj.target.name,
        proj.backend.name,
        str(out),
        [*proj.target.flags, *extra_cflags],
        proj.max_neighbours,
        max_robots,
        proj.layout_hash,
        images,
        proj.board,
        proj.robot_id,
        list(proj.config_robots),
        bool(key_source),
        key_source,
        bool(key_source) and bench_weak_nonce,
    )
    (out / "build.json").write_text(json.dumps(result.to_dict(), indent=2) + "\n", encoding="utf-8")
    return result


def _objcopy(size: str) -> str:
    """The toolchain's objcopy, beside its size tool."""
    return size.removesuffix("size") + "objcopy"


def _key_source(key: bytes, robot: int) -> str:
    """The C file holding a robot's key (only ever in a build folder, never in the repository)."""
    body = ", ".join(f"0x{b:02X}u" for b in key)
    return (
        f"/* The AES-128 key of robot {robot}, from its key file (busr keys new). Secret: do not commit. */\n"
        '#include "busr_protocol.h"\n\n'
        f"const uint8_t busr_robot_key[BUSR_KEY_BYTES] = {{{body}}};\n"
    )
