"""What an ELF image given to ``busr pil --elf`` is, checked before an emulator is started: the
architecture, where it loads, and (unless stripped) whether it holds the PIL server."""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from busr.errors import ConfigError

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


MAX_ELF_BYTES = 64 << 20  # the PIL images are tens of KiB; with debug info a few MiB


def check_regular(path: Path) -> int:
    """The size of ``path`` if it is a regular file of at most ``MAX_ELF_BYTES`` (checked with
    ``stat``, before anything opens it: a FIFO would block, ``/dev/zero`` never ends)."""
    import os
    import stat

    try:
        st = os.stat(path)
    except OSError as e:
        raise ConfigError(f"elf: cannot read {path} ({e.strerror})") from None
    if stat.S_ISDIR(st.st_mode):
        raise ConfigError(f"elf: {path} is a folder; give a file")
    if not stat.S_ISREG(st.st_mode):
        raise ConfigError(f"elf: {path} is not a regular file (a device or a pipe); give an ELF image")
    if st.st_size > MAX_ELF_BYTES:
        raise ConfigError(
            f"elf: {path} is {st.st_size / 2**20:.0f} MiB, more than any firmware image "
            f"(limit {MAX_ELF_BYTES >> 20} MiB); give the PIL image"
        )
    return st.st_size


class _Reader:
    """Reads only the byte ranges the headers point to, each checked against the file size."""

    def __init__(self, f: BinaryIO, size: int) -> None:
        self.f, self.size = f, size

    def read(self, offset: int, length: int) -> bytes:
        if offset < 0 or length < 0 or offset + length > self.size:
            raise struct.error("outside the file")
        self.f.seek(offset)
        data = self.f.read(length)
        if len(data) != length:
            raise struct.error("short read")
        return data


def read_elf(path: Path) -> ElfInfo:
    """The header, load segments and symbol names of an ELF file (ConfigError if it is none);
    reads the header, the two header tables and the symbol and string tables, nothing else."""
    size = check_regular(path)
    try:
        with path.open("rb") as f:
            return _parse(_Reader(f, size), path)
    except OSError as e:
        raise ConfigError(f"elf: cannot read {path} ({e.strerror})") from None
    except (struct.error, IndexError):
        raise ConfigError(f"elf: {path} is a truncated or damaged ELF file") from None


def _parse(r: _Reader, path: Path) -> ElfInfo:
    head = r.f.read(64)
    if head[:4] != b"\x7fELF" or len(head) < 52 or head[4] not in (1, 2) or head[5] != 1:
        raise ConfigError(f"elf: {path} is not a little-endian ELF file")
    wide = head[4] == 2
    (machine,) = struct.unpack_from("<H", head, 18)
    if wide:
        phoff, shoff = struct.unpack_from("<QQ", head, 32)
        phentsize, phnum, shentsize, shnum = struct.unpack_from("<HHHH", head, 54)
    else:
        phoff, shoff = struct.unpack_from("<II", head, 28)
        phentsize, phnum, shentsize, shnum = struct.unpack_from("<HHHH", head, 42)
    ph = r.read(phoff, phentsize * phnum)
    loads = []
    for i in range(phnum):
        if wide:
            p_type, _, _, _, p_paddr = struct.unpack_from("<IIQQQ", ph, i * phentsize)
        else:
            p_type, _, _, p_paddr = struct.unpack_from("<IIII", ph, i * phentsize)
        if p_type == PT_LOAD:
            loads.append(p_paddr)
    sh = r.read(shoff, shentsize * shnum)
    sections = []
    for i in range(shnum):
        if wide:
            _, sh_type, _, _, sh_offset, sh_size, sh_link = struct.unpack_from("<IIQQQQI", sh, i * shentsize)
        else:
            _, sh_type, _, _, sh_offset, sh_size, sh_link = struct.unpack_from("<IIIIIII", sh, i * shentsize)
        sections.append((sh_type, sh_offset, sh_size, sh_link))
    symbols: set[str] | None = None
    for sh_type, sh_offset, sh_size, sh_link in sections:
        if sh_type != SHT_SYMTAB:
            continue
        _, str_off, str_size, _ = sections[sh_link]
        strtab = r.read(str_off, str_size)
        table = r.read(sh_offset, sh_size)
        size = 24 if wide else 16
        symbols = set()
        for k in range(0, len(table) - size + 1, size):
            (name,) = struct.unpack_from("<I", table, k)
            end = strtab.find(b"\0", name)
            symbols.add(strtab[name:end].decode("ascii", "replace"))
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
