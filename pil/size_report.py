"""Flash, RAM and the deepest stack of a firmware image.

Flash and RAM come from ``<prefix>size -A``; the stack from GCC's ``-fcallgraph-info=su`` call
graph (``stack.py``): the largest sum of frames along a call path from ``main``, and on the
STM32 that plus every interrupt handler nested once with its exception frame.

Standard library only, so an exported project runs it from its ``tools/`` folder after each
link (``python3 tools/size_report.py --elf busr-pil.elf --objects DIR ...``, with ``pil/stack.py``
copied to ``tools/pil/``); ``busr firmware build`` uses the same functions.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

from pil.stack import CallGraph  # in an exported project: tools/pil/stack.py, beside this file

FLASH_BYTES = 1024 * 1024  # STM32F407xG (ZGT6, VG)
SRAM_BYTES = 128 * 1024
EXCEPTION_FRAME = 104  # bytes stacked per exception with the FP context (PM0214 2.3.7)
STM32_ISRS = (
    "USART1_IRQHandler",
    "CAN1_TX_IRQHandler",
    "CAN1_RX0_IRQHandler",
    "CAN1_RX1_IRQHandler",
    "SysTick_Handler",
)


@dataclass
class Image:
    path: str
    flash: int  # bytes in flash (code, constants, .data image); Linux: text + rodata
    ram: int  # static RAM (.data + .bss)
    stack_reserved: int = 0
    stack: int = 0  # deepest call path from main
    stack_path: list[str] = field(default_factory=list)
    stack_with_irqs: int = 0  # + every ISR nested once, each with its exception frame
    stack_unknown: list[str] = field(default_factory=list)


FLASH_BASE = 0x08000000
FLASH_SECTIONS = (".isr_vector", ".text", ".ARM.exidx")  # run from flash (the .data image follows them)


def parse_sections(size_a_output: str) -> dict[str, tuple[int, int]]:
    """``size -A`` output -> {section: (bytes, address)}."""
    rows = {}
    for line in size_a_output.splitlines():
        m = re.match(r"^(\.\S+)\s+(\d+)\s+(\d+)", line)
        if m:
            rows[m.group(1)] = (int(m.group(2)), int(m.group(3)))
    return rows


def call_graph_files(objects: list[Path]) -> list[Path]:
    """The ``.ci`` files of objects (``x.o`` -> ``x.ci``, ``x.c.obj`` -> ``x.c.ci``) or, for a
    folder, every ``.ci`` file under it."""
    out: list[Path] = []
    for o in objects:
        if o.is_dir():
            out += sorted(o.rglob("*.ci"))
        elif o.with_suffix(".ci").is_file():
            out.append(o.with_suffix(".ci"))
    return out


def stack(
    ci_files: list[Path], entry: str = "main", isrs: tuple[str, ...] = ()
) -> tuple[int, list[str], int, list[str]]:
    """(deepest stack from entry, its path, that plus every ISR nested once, functions without a
    frame size)."""
    g = CallGraph.read(ci_files)
    depth, path, unknown = g.deepest(entry)
    total = depth
    for isr in isrs:
        d, _, u = g.deepest(isr)
        total += d + EXCEPTION_FRAME
        unknown = sorted(set(unknown) | set(u))
    return depth, path, total, unknown


def stm32_image(elf: Path, sections: dict[str, tuple[int, int]], ci_files: list[Path]) -> Image:
    """Flash: from 0x08000000 to the end of the ``.data`` image (alignment gaps included, so it is
    the size of the ``.bin``); RAM: ``.data`` + ``.bss``."""
    size = {k: v[0] for k, v in sections.items()}
    ends = [a + n for k, (n, a) in sections.items() if k in FLASH_SECTIONS and n]
    flash = (max(ends) - FLASH_BASE if ends else 0) + size.get(".data", 0)
    ram = size.get(".data", 0) + size.get(".bss", 0)
    depth, path, total, unknown = stack(ci_files, "main", STM32_ISRS)
    return Image(str(elf), flash, ram, size.get(".stack_reserve", 0), depth, path, total, unknown)


def linux_image(exe: Path, sections: dict[str, tuple[int, int]], ci_files: list[Path]) -> Image:
    size = {k: v[0] for k, v in sections.items()}
    text = sum(v for k, v in size.items() if k.startswith((".text", ".rodata", ".init", ".fini", ".ARM")))
    ram = sum(v for k, v in size.items() if k.startswith((".data", ".bss", ".tbss", ".tdata")))
    depth, path, _, unknown = stack(ci_files, "main")
    return Image(str(exe), text, ram, 0, depth, path, depth, unknown)


def report_lines(name: str, im: Image, mcu: bool) -> list[str]:
    """The report of one image (``busr firmware build`` prints one per image)."""
    if mcu:
        lines = [
            f"  {name:<7} flash {im.flash:>7} B ({100 * im.flash / FLASH_BYTES:4.1f} % of 1 MiB)  "
            f"RAM {im.ram:>6} B ({100 * im.ram / SRAM_BYTES:4.1f} % of 128 KiB) "
            f"+ {im.stack_reserved} B stack reserved  "
            f"deepest stack {im.stack} B (with interrupts {im.stack_with_irqs} B)"
        ]
    else:
        lines = [
            f"  {name:<7} text+rodata {im.flash:>7} B  data+bss {im.ram:>6} B (static, libc included)"
            f"  deepest stack {im.stack} B"
        ]
    lines.append(f"          deepest path: {' > '.join(im.stack_path)}")
    if im.stack_unknown:
        shown = ", ".join(im.stack_unknown[:6])
        more = f" and {len(im.stack_unknown) - 6} more" if len(im.stack_unknown) > 6 else ""
        lines.append(f"          not counted (library code, indirect calls): {shown}{more}")
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="flash, RAM and deepest stack of a linked firmware image")
    p.add_argument("--elf", required=True, help="the linked image")
    p.add_argument("--size", default="arm-none-eabi-size", help="the toolchain's size program")
    p.add_argument("--linux", action="store_true", help="a Linux program (no interrupts, no flash)")
    p.add_argument("--objects", nargs="+", required=True, help="object files or folders with their .ci files")
    p.add_argument("--json", help="also write the numbers as JSON")
    a = p.parse_args(argv)
    elf = Path(a.elf)
    proc = subprocess.run([a.size, "-A", str(elf)], capture_output=True, text=True)
    if proc.returncode != 0:
        print(proc.stderr, file=sys.stderr)
        return 1
    ci = call_graph_files([Path(o) for o in a.objects])
    if not ci:
        print("size_report: no .ci files (compile with -fstack-usage -fcallgraph-info=su)", file=sys.stderr)
        return 1
    sections = parse_sections(proc.stdout)
    im = linux_image(elf, sections, ci) if a.linux else stm32_image(elf, sections, ci)
    name = elf.name.removeprefix("busr-").split(".")[0]
    print("\n".join(report_lines(name, im, not a.linux)))
    if a.json:
        Path(a.json).write_text(json.dumps(asdict(im), indent=2) + "\n", encoding="utf-8")
    if not a.linux and im.stack_with_irqs > im.stack_reserved:
        print(
            f"size_report: the deepest stack with interrupts ({im.stack_with_irqs} B) exceeds the "
            f"{im.stack_reserved} B the linker script reserves",
            file=sys.stderr,
        )
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
