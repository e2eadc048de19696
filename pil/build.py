"""``busr firmware build``: generate the controller and protocol C, cross-compile the firmware with
the target's flags (codegen.targets: the numeric contract plus -Wall -Wextra -Werror), and report
flash, RAM and the deepest stack.

Output folder: ``gen/`` (generated controller + protocol + PIL glue), ``obj/`` (objects, ``.su``
and ``.ci`` files), the images, and ``build.json`` (the report).
  stm32f407: ``busr-pil.elf`` (PIL server on USART1, semihosting exit), ``busr-fw.elf`` (the
             50 Hz thruster/servo node: protocol receiver, PWM, watchdog, status heartbeat) and
             ``busr-onboard.elf`` (the same node with the controller on board: parameters and
             typed inputs over USART1, busr_step in the 50 Hz loop, telemetry).
  jetson:    ``busr-jetson`` (static ARMv7 Linux program: ``--pil`` or the deployment links).

The deployment images authenticate commands (``-DBUSR_AUTH``): the robot's key goes into
``gen/busr_key.c`` from its key file (``key``), or, without one, from a fresh key file
``robot-N.keys`` written into the output folder (mode 0600) for the host to use; ``plain`` builds
the E2E-only images for bench work.
"""

from __future__ import annotations

import json
import re
import subprocess
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

from busr.params import ConfigError, load_config
from busr.protocol.keys import load_keys, new_keys
from codegen.generator import generate
from codegen.protocol_gen import render as render_protocol
from codegen.targets import resolve
from pil import glue
from pil.stack import CallGraph
from pil.toolchain import require
from sil.layout import wire_layout

FIRMWARE_DIR = Path(__file__).resolve().parent.parent / "firmware"
MAX_ROBOTS = 8  # robots one PIL image can hold (the host runs a whole formation on one target)
ANALYSIS_FLAGS = ("-fstack-usage", "-fcallgraph-info=su", "-ffunction-sections", "-fdata-sections", "-g")
FLASH_BYTES = 1024 * 1024  # STM32F407VG
SRAM_BYTES = 128 * 1024
EXCEPTION_FRAME = 104  # bytes stacked per exception with the FP context (PM0214 2.3.7)
STM32_BOARD = ("vectors.c", "rcc.c", "usart.c", "bxcan.c", "pwm.c", "systick.c", "watchdog.c", "rng.c")
STM32_ISRS = ("USART1_IRQHandler", "CAN1_RX0_IRQHandler", "SysTick_Handler")


class BuildError(RuntimeError):
    """The cross compiler or linker failed (the message holds its output)."""


@dataclass
class Image:
    path: str
    flash: int  # bytes in flash (code, constants, .data image)
    ram: int  # static RAM (.data + .bss)
    stack_reserved: int = 0
    stack: int = 0  # deepest call path from main
    stack_path: list[str] = field(default_factory=list)
    stack_with_irqs: int = 0  # + every ISR nested once, each with its exception frame
    stack_unknown: list[str] = field(default_factory=list)


@dataclass
class FirmwareBuild:
    target: str
    numeric: str
    out: str
    flags: list[str]
    max_neighbours: int
    max_robots: int
    layout_hash: int
    images: dict[str, Image]
    robot: int = 1  # BUSR_ROBOT_ID of the deployment images
    authenticated: bool = False  # the deployment images require authenticated commands
    key_file: str = ""  # where the built-in key came from (the key itself is not in the report)

    def image(self, name: str) -> Path:
        return Path(self.images[name].path)

    def to_dict(self) -> dict:
        return asdict(self)

    def report(self) -> str:
        lines = [f"busr firmware: {self.target} {self.numeric} -> {self.out}"]
        if self.authenticated:
            lines.append(f"  robot {self.robot}, authenticated commands, key from {self.key_file}")
        else:
            lines.append(f"  robot {self.robot}, plain E2E commands (no authentication: bench work only)")
        for name, im in self.images.items():
            if self.target == "stm32f407":
                lines.append(
                    f"  {name:<7} flash {im.flash:>7} B ({100 * im.flash / FLASH_BYTES:4.1f} % of 1 MiB)  "
                    f"RAM {im.ram:>6} B ({100 * im.ram / SRAM_BYTES:4.1f} % of 128 KiB) "
                    f"+ {im.stack_reserved} B stack reserved  "
                    f"deepest stack {im.stack} B (with interrupts {im.stack_with_irqs} B)"
                )
            else:
                lines.append(
                    f"  {name:<7} text+rodata {im.flash:>7} B  data+bss {im.ram:>6} B (static, libc included)"
                    f"  deepest stack {im.stack} B"
                )
            lines.append(f"          deepest path: {' > '.join(im.stack_path)}")
            if im.stack_unknown:
                shown = ", ".join(im.stack_unknown[:6])
                more = f" and {len(im.stack_unknown) - 6} more" if len(im.stack_unknown) > 6 else ""
                lines.append(f"          not counted (library code, indirect calls): {shown}{more}")
        return "\n".join(lines)


def _run(cmd: list[str], cwd: Path | None = None) -> str:
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd)
    if proc.returncode != 0:
        raise BuildError(f"{' '.join(cmd)}\n{proc.stdout}{proc.stderr}")
    if proc.stderr.strip():  # -Werror turns warnings into errors; anything left is still shown
        raise BuildError(f"{' '.join(cmd)} printed diagnostics:\n{proc.stderr}")
    return proc.stdout


def build_firmware(
    target: str,
    numeric: str,
    out: Path,
    config: Path | None = None,
    *,
    extra_cflags: tuple[str, ...] = (),
    max_robots: int = MAX_ROBOTS,
    robot: int = 1,
    key_file: Path | None = None,
    plain: bool = False,
    progress: Callable[[str], None] | None = None,
) -> FirmwareBuild:
    """Generate, cross-compile and link the firmware of (target, numeric) into ``out``; the
    deployment images of ``robot`` hold its key from ``key_file`` (default: a new key file in
    ``out``) unless ``plain``.

    ``progress(name)`` is called after each compiled object and linked image."""
    if target not in ("stm32f407", "jetson"):
        raise ConfigError(f"target: firmware targets are stm32f407 and jetson, not {target!r}")
    tgt, b = resolve(target, numeric)
    tools = require(target, emulator=False)
    if not FIRMWARE_DIR.is_dir():
        raise ConfigError(f"firmware: sources not found at {FIRMWARE_DIR} (use a source checkout)")
    if config is not None:
        load_config(config)  # a bad config is a ConfigError before anything is compiled
    if plain and key_file is not None:
        raise ConfigError("key: --plain builds without authentication, give no key file")
    code = generate(target, numeric, config)
    max_nb = int(code.manifest["inputs"]["max_neighbours"])
    lay = wire_layout(b, max_nb)

    out = out.resolve()
    gen, obj = out / "gen", out / "obj"
    for d in (gen, obj):
        d.mkdir(parents=True, exist_ok=True)
    code.write(gen)
    for name, text in {**render_protocol().files, **glue.render(b, lay, max_robots)}.items():
        (gen / name).write_text(text, encoding="utf-8")
    auth_defines: tuple[str, ...] = (f"-DBUSR_ROBOT_ID={robot}u",)
    key_source = ""
    if not plain and (target == "stm32f407" or key_file is not None):  # a Jetson signs with a given key
        if key_file is None:
            key_file = out / f"robot-{robot}.keys"
            if not key_file.exists():
                new_keys(key_file, [robot])
        keys = load_keys(str(key_file))
        (gen / "busr_key.c").write_text(_key_source(keys.for_robot(robot), robot), encoding="utf-8")
        (gen / "busr_key.c").chmod(0o600)
        auth_defines += ("-DBUSR_AUTH",)
        key_source = str(key_file)

    common = FIRMWARE_DIR / "common"
    board = FIRMWARE_DIR / target
    cflags = [*tgt.flags, *ANALYSIS_FLAGS, *extra_cflags, "-I", str(gen), "-I", str(common), "-I", str(board)]
    sources = [gen / s for s in code.sources]
    sources += [gen / n for n in sorted(render_protocol().files) if n.endswith(".c")]
    sources += [gen / "pil_glue.c", common / "pil_server.c"]

    def run(cmd: list[str]) -> None:
        _run(cmd)
        if progress is not None:
            progress(Path(cmd[-1]).name)

    def compile_one(src: Path, name: str | None = None, defines: tuple[str, ...] = ()) -> Path:
        o = obj / f"{name or src.stem}.o"
        run([tools.cc, *cflags, *defines, "-c", str(src), "-o", str(o)])
        return o

    objects = [compile_one(s) for s in sources]
    images: dict[str, Image] = {}
    if target == "stm32f407":
        objects += [compile_one(board / s) for s in STM32_BOARD]
        start = obj / "startup.o"
        run([tools.cc, *tgt.arch_flags, "-c", str(board / "startup.s"), "-o", str(start)])
        objects.append(start)
        pil_objs = [
            compile_one(board / "main_pil.c"),
            compile_one(board / "semihost.c", "semihost_pil", ("-DBUSR_SEMIHOSTING",)),
        ]
        key_objs = [compile_one(gen / "busr_key.c")] if key_source else []
        fw_objs = [compile_one(board / "main.c", defines=auth_defines), compile_one(board / "semihost.c")]
        fw_objs += key_objs
        onboard_objs = [
            *key_objs,
            compile_one(board / "main.c", "main_onboard", ("-DBUSR_ONBOARD", *auth_defines)),
            compile_one(board / "onboard.c"),
            fw_objs[1],
        ]
        ld = [
            *tgt.arch_flags,
            "-T",
            str(board / "stm32f407vg.ld"),
            "-nostartfiles",
            "--specs=nano.specs",
            "-Wl,--gc-sections",
            "-Wl,--fatal-warnings",
        ]
        for name, extra in (("pil", pil_objs), ("fw", fw_objs), ("onboard", onboard_objs)):
            elf = out / f"busr-{name}.elf"
            run(
                [
                    tools.cc,
                    *ld,
                    f"-Wl,-Map={out / f'busr-{name}.map'}",
                    *map(str, objects + extra),
                    "-lm",
                    "-o",
                    str(elf),
                ]
            )
            images[name] = _stm32_image(tools.size, elf, obj, [*objects, *extra])
    else:
        key_objs = [compile_one(gen / "busr_key.c")] if key_source else []
        objects += [compile_one(board / "main.c", defines=auth_defines), compile_one(board / "link.c")]
        objects += key_objs
        exe = out / "busr-jetson"
        run(
            [
                tools.cc,
                *tgt.arch_flags,
                "-static",
                "-Wl,--gc-sections",
                *map(str, objects),
                "-lm",
                "-o",
                str(exe),
            ]
        )
        images["jetson"] = _linux_image(tools.size, exe, [*objects])

    result = FirmwareBuild(
        target,
        b.name,
        str(out),
        [*tgt.flags, *extra_cflags],
        max_nb,
        max_robots,
        lay.digest(),
        images,
        robot,
        bool(key_source),
        key_source,
    )
    (out / "build.json").write_text(json.dumps(result.to_dict(), indent=2) + "\n", encoding="utf-8")
    return result


def _key_source(key: bytes, robot: int) -> str:
    """The C file holding a robot's key (only ever in a build folder, never in the repository)."""
    body = ", ".join(f"0x{b:02X}u" for b in key)
    return (
        f"/* The AES-128 key of robot {robot}, from its key file (busr keys new). Secret: do not commit. */\n"
        '#include "busr_protocol.h"\n\n'
        f"const uint8_t busr_robot_key[BUSR_KEY_BYTES] = {{{body}}};\n"
    )


def _sections(size_tool: str, elf: Path) -> dict[str, int]:
    rows = {}
    for line in _run([size_tool, "-A", str(elf)]).splitlines():
        m = re.match(r"^(\.\S+)\s+(\d+)\s+(\d+)", line)
        if m:
            rows[m.group(1)] = int(m.group(2))
    return rows


def _stack(
    objects: list[Path], entry: str, isrs: tuple[str, ...] = ()
) -> tuple[int, list[str], int, list[str]]:
    g = CallGraph.read([o.with_suffix(".ci") for o in objects if o.with_suffix(".ci").is_file()])
    depth, path, unknown = g.deepest(entry)
    total = depth
    for isr in isrs:
        d, _, u = g.deepest(isr)
        total += d + EXCEPTION_FRAME
        unknown = sorted(set(unknown) | set(u))
    return depth, path, total, unknown


def _stm32_image(size_tool: str, elf: Path, obj: Path, objects: list[Path]) -> Image:
    s = _sections(size_tool, elf)
    flash = sum(s.get(k, 0) for k in (".isr_vector", ".text", ".ARM.exidx", ".data"))
    ram = s.get(".data", 0) + s.get(".bss", 0)
    depth, path, total, unknown = _stack(objects, "main", STM32_ISRS)
    return Image(str(elf), flash, ram, s.get(".stack_reserve", 0), depth, path, total, unknown)


def _linux_image(size_tool: str, exe: Path, objects: list[Path]) -> Image:
    s = _sections(size_tool, exe)
    text = sum(v for k, v in s.items() if k.startswith((".text", ".rodata", ".init", ".fini", ".ARM")))
    ram = sum(v for k, v in s.items() if k.startswith((".data", ".bss", ".tbss", ".tdata")))
    depth, path, _, unknown = _stack(objects, "main")
    return Image(str(exe), text, ram, 0, depth, path, depth, unknown)
