"""What an ELF image given to ``busr pil --elf`` is, checked before an emulator is started: the
architecture, where it loads, and (unless stripped) whether it holds the PIL server."""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

from busr.params import ConfigError

EM_ARM = 40
EM_AARCH64 = 183
PT_LOAD = 1
SHT_SYMTAB = 2
STM32_FLASH = (0x08000000, 0x08100000)  # 1 MiB at the flash alias QEMU boots from

MACHINE = {"stm32f407": (EM_ARM, 32), "jetson": (EM_ARM, 32), "jetson-aarch64": (EM_AARCH64, 64)}
NAMES = {(EM_ARM, 32): "32-bit ARM", (EM_AARCH64, 64): "AArch64"}


@dataclass(frozen=True)
class ElfInfo:
    machine: int
    bits: int
    load_addresses: tuple[int, ...]  # physical addresses of the PT_LOAD segments
    symbols: frozenset[str] | None  # None: stripped

    @property
    def arch(self) -> str:
        return NAMES.get((self.machine, self.bits), f"machine {self.machine}, {self.bits}-bit")


def read_elf(path: Path) -> ElfInfo:
    """The header, load segments and symbol names of an ELF file (ConfigError if it is none)."""
    try:
        data = path.read_bytes()
    except OSError as e:
        raise ConfigError(f"elf: cannot read {path} ({e.strerror})") from None
    if data[:4] != b"\x7fELF" or len(data) < 52 or data[4] not in (1, 2) or data[5] != 1:
        raise ConfigError(f"elf: {path} is not a little-endian ELF file")
    wide = data[4] == 2
    try:
        if wide:
            (machine,) = struct.unpack_from("<H", data, 18)
            phoff, shoff = struct.unpack_from("<QQ", data, 32)
            phentsize, phnum, shentsize, shnum = struct.unpack_from("<HHHH", data, 54)
        else:
            (machine,) = struct.unpack_from("<H", data, 18)
            phoff, shoff = struct.unpack_from("<II", data, 28)
            phentsize, phnum, shentsize, shnum = struct.unpack_from("<HHHH", data, 42)
        loads = []
        for i in range(phnum):
            off = phoff + i * phentsize
            if wide:
                p_type, _, _, _, p_paddr = struct.unpack_from("<IIQQQ", data, off)
            else:
                p_type, _, _, p_paddr = struct.unpack_from("<IIII", data, off)
            if p_type == PT_LOAD:
                loads.append(p_paddr)
        sections = []
        for i in range(shnum):
            off = shoff + i * shentsize
            if wide:
                _, sh_type, _, _, sh_offset, sh_size, sh_link = struct.unpack_from("<IIQQQQI", data, off)
            else:
                _, sh_type, _, _, sh_offset, sh_size, sh_link = struct.unpack_from("<IIIIIII", data, off)
            sections.append((sh_type, sh_offset, sh_size, sh_link))
        symbols: set[str] | None = None
        for sh_type, sh_offset, sh_size, sh_link in sections:
            if sh_type != SHT_SYMTAB:
                continue
            _, str_off, str_size, _ = sections[sh_link]
            strtab = data[str_off : str_off + str_size]
            size = 24 if wide else 16
            symbols = set()
            for k in range(sh_offset, sh_offset + sh_size, size):
                (name,) = struct.unpack_from("<I", data, k)
                end = strtab.find(b"\0", name)
                symbols.add(strtab[name:end].decode("ascii", "replace"))
    except (struct.error, IndexError):
        raise ConfigError(f"elf: {path} is a truncated or damaged ELF file") from None
    return ElfInfo(
        machine, 64 if wide else 32, tuple(loads), frozenset(symbols) if symbols is not None else None
    )


def check_node_image(path: Path) -> ElfInfo:
    """``path`` is the STM32F407 command node (``busr-fw.elf``: its receiver state ``rx``, which
    ``busr firmware run`` reads through QEMU's monitor, and no PIL server), or a ConfigError."""
    info = _check_machine(path, "stm32f407")
    if info.symbols is not None and "pil_serve" in info.symbols:
        raise ConfigError(f"elf: {path} is a PIL image (pil_serve): give the command node busr-fw.elf")
    if info.symbols is None or "rx" not in info.symbols:
        raise ConfigError(f"elf: {path} has no receiver state (no symbol rx): give busr-fw.elf, not stripped")
    return info


def check_image(path: Path, target: str) -> ElfInfo:
    """``path`` is an image the target's emulator can run as a PIL server, or a ConfigError
    saying what it is instead."""
    info = _check_machine(path, target)
    if info.symbols is not None and "pil_serve" not in info.symbols:
        raise ConfigError(
            f"elf: {path} has no PIL server (no pil_serve): give the PIL image "
            f"({'busr-pil.elf' if target == 'stm32f407' else 'busr-jetson'}), not a deployment image"
        )
    return info


def _check_machine(path: Path, target: str) -> ElfInfo:
    """``path`` is an ELF image for the target's processor, loaded where the target runs it."""
    info = read_elf(path)
    want = MACHINE[target]
    if (info.machine, info.bits) != want:
        raise ConfigError(f"elf: {path} is an {info.arch} image, --target {target} runs {NAMES[want]} images")
    if target == "stm32f407" and not any(STM32_FLASH[0] <= a < STM32_FLASH[1] for a in info.load_addresses):
        raise ConfigError(
            f"elf: {path} loads nothing into the STM32F407's flash at 0x08000000 (a Linux program, "
            "or another MCU's image?)"
        )
    if target != "stm32f407" and any(STM32_FLASH[0] <= a < STM32_FLASH[1] for a in info.load_addresses):
        raise ConfigError(f"elf: {path} is a bare-metal image at 0x08000000, not a Linux program")
    return info
