"""The cross toolchains and emulators, and what to install when one is missing."""

from __future__ import annotations

import os
import shutil
import subprocess
from dataclasses import dataclass

APT = {
    "arm-none-eabi-gcc": "gcc-arm-none-eabi",
    "arm-none-eabi-size": "binutils-arm-none-eabi",
    "newlib (libc_nano.a)": "libnewlib-arm-none-eabi",
    "qemu-system-arm": "qemu-system-arm",
    "arm-linux-gnueabihf-gcc": "gcc-arm-linux-gnueabihf",
    "arm-linux-gnueabihf-size": "binutils-arm-linux-gnueabihf",
    "armhf libc (libc.a)": "libc6-dev-armhf-cross",
    "qemu-arm": "qemu-user",
    "aarch64-linux-gnu-gcc": "gcc-aarch64-linux-gnu",
    "aarch64-linux-gnu-size": "binutils-aarch64-linux-gnu",
    "arm64 libc (libc.a)": "libc6-dev-arm64-cross",
    "qemu-aarch64": "qemu-user",
}


@dataclass(frozen=True)
class Tools:
    cc: str
    size: str
    emulator: str
    libc_probe: str  # a library the link needs: missing -> the C library package is missing
    libc_name: str
    sysroot: str = ""  # Linux targets: the C library's root (qemu-user -L, for dynamic images)


TOOLS = {
    "stm32f407": Tools(
        "arm-none-eabi-gcc",
        "arm-none-eabi-size",
        "qemu-system-arm",
        "-print-file-name=thumb/v7e-m+fp/hard/libc_nano.a",
        "newlib (libc_nano.a)",
    ),
    "jetson": Tools(
        "arm-linux-gnueabihf-gcc",
        "arm-linux-gnueabihf-size",
        "qemu-arm",
        "-print-file-name=libc.a",
        "armhf libc (libc.a)",
        "/usr/arm-linux-gnueabihf",
    ),
    "jetson-aarch64": Tools(
        "aarch64-linux-gnu-gcc",
        "aarch64-linux-gnu-size",
        "qemu-aarch64",
        "-print-file-name=libc.a",
        "arm64 libc (libc.a)",
        "/usr/aarch64-linux-gnu",
    ),
}

FIRMWARE_TARGETS = tuple(TOOLS)
"""The targets with firmware (``busr firmware``, ``busr pil``)."""
LINUX_TARGETS = ("jetson", "jetson-aarch64")


class ToolchainMissingError(RuntimeError):
    """A cross compiler, its C library or the emulator is not installed."""

    def __init__(self, missing: list[str]) -> None:
        self.missing = missing
        self.packages = sorted({APT[m] for m in missing})
        super().__init__(
            f"missing {', '.join(missing)}: install with "
            f"`apt-get install --no-install-recommends {' '.join(self.packages)}`"
        )


def in_ci() -> bool:
    return os.environ.get("CI", "").lower() in ("1", "true", "yes")


def missing_tools(target: str, emulator: bool = True, compiler: bool = True) -> list[str]:
    """What ``target`` needs and this machine lacks (empty: everything is there).
    ``compiler=False``: only the emulator (running an image built elsewhere)."""
    t = TOOLS[target]
    missing = [c for c in (t.cc, t.size) if compiler and shutil.which(c) is None]
    if compiler and t.cc not in missing:
        probe = subprocess.run([t.cc, t.libc_probe], capture_output=True, text=True).stdout.strip()
        if not os.path.isabs(probe):
            missing.append(t.libc_name)
    if emulator and shutil.which(t.emulator) is None:
        missing.append(t.emulator)
    return missing


def require(target: str, emulator: bool = True, compiler: bool = True) -> Tools:
    """The tools of ``target``, or ToolchainMissingError naming the apt packages."""
    missing = missing_tools(target, emulator, compiler)
    if missing:
        raise ToolchainMissingError(missing)
    return TOOLS[target]
