"""The STM32F407 command-node image (busr-fw.elf) on QEMU with USART1 on a pseudo-terminal, and
QEMU's monitor to read the node's memory and registers (what the firmware holds, not only what
it reports): ``busr firmware run --qemu`` and the firmware tests.

QEMU polls a pty whose other end is closed about once a second, and meanwhile neither reads it
nor writes to it, and it starts reading a newly connected pty only some time after it writes to
it.  So the node keeps one handle open from the start (not read after the first bytes), and
``__enter__`` returns once a probe frame (addressed to another robot) has reached the receiver:
from then on every opener finds the line connected both ways."""

from __future__ import annotations

import contextlib
import os
import re
import socket
import subprocess
import termios
import time
import tty
from pathlib import Path

from busr.protocol import codec, spec
from busr.protocol.receiver import IGNORED
from busr.protocol.serial import frame_packet
from pil.build import FirmwareBuild
from pil.toolchain import require
from sil import protocol_build

PTY_LINE = re.compile(r"char device redirected to (\S+) \(label serial0\)")
TIM3_CCR1 = 0x40000434  # thrusters 1..4 (us), RM0090 18.4.13
TIM4_CCR1 = 0x40000834  # servos 1..4 (us)


def raise_priority() -> None:
    """For a child process that must keep real time on a loaded host (the emulated node's 100 ms
    watchdog runs on the host's clock, and so must the stream feeding it): a higher scheduling
    priority where that is allowed (root), the default elsewhere."""
    with contextlib.suppress(OSError):
        os.nice(-10)


def symbol(build: FirmwareBuild, name: str, image: str = "fw") -> tuple[int, int]:
    """(address, size) of a data symbol of the image."""
    nm = require(build.target).size.replace("-size", "-nm")
    out = subprocess.run([nm, "-S", str(build.image(image))], capture_output=True, text=True, check=True)
    hits = [line.split() for line in out.stdout.splitlines() if line.split()[-1:] == [name]]
    if len(hits) != 1:
        raise LookupError(f"{name}: {len(hits)} symbols in {build.image(image)}")
    return int(hits[0][0], 16), int(hits[0][1], 16)


class QemuNode:
    """``with QemuNode(build, tmp) as q``: the node runs; ``q.pty`` is its USART1."""

    def __init__(self, build: FirmwareBuild, tmp: Path) -> None:
        """``tmp``: a folder for QEMU's monitor socket and its log."""
        self.build = build
        self.sock = str(tmp / "monitor.sock")
        self.log = tmp / "qemu.log"
        self.probe_robot = 15 if build.robot_id != 15 else 14  # a robot the node is not

    def __enter__(self) -> QemuNode:
        try:
            self._start()
        except BaseException:
            self.__exit__()
            raise
        return self

    def _start(self) -> None:
        cmd = [
            require("stm32f407").emulator,
            "-M", "netduinoplus2",
            "-display", "none",
            "-monitor", f"unix:{self.sock},server=on,wait=off",
            "-serial", "pty",
            "-kernel", str(self.build.image("fw")),
        ]  # fmt: skip
        self._out = self.log.open("wb")
        self.proc = subprocess.Popen(
            cmd, stdin=subprocess.DEVNULL, stdout=self._out, stderr=self._out, preexec_fn=raise_priority
        )
        end = time.monotonic() + 30
        while not (m := PTY_LINE.search(self.log.read_text(errors="replace"))):
            if self.proc.poll() is not None or time.monotonic() > end:
                raise RuntimeError(f"QEMU gave no pty: {self.log.read_text(errors='replace')}")
            time.sleep(0.05)
        self.pty = m.group(1)
        self._hold = os.open(self.pty, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(self._hold, termios.TCSANOW)
        self.mon = socket.socket(socket.AF_UNIX)
        while True:
            try:
                self.mon.connect(self.sock)
                break
            except (FileNotFoundError, ConnectionRefusedError):
                if time.monotonic() > end:
                    raise
                time.sleep(0.05)
        self._until_prompt()
        r = self.probe_robot
        probe = codec.encode(spec.THRUST, {f"thrust_{i}": 0.0 for i in range(1, 5)}, r, 0).data
        while self.rx_state().count[IGNORED] == 0:  # the receiver hears the line
            os.write(self._hold, frame_packet(spec.THRUST.can_id(r), probe))
            if time.monotonic() > end:
                raise RuntimeError("the node's USART receives nothing")
            time.sleep(0.05)

    def rx_state(self):
        """The node's receiver state (``busr_rx_state_t`` of main.c, the host's layout of it)."""
        m = protocol_build.load()
        addr, size = symbol(self.build, "rx")
        if size != m.ffi.sizeof("busr_rx_state_t"):
            raise RuntimeError("busr_rx_state_t differs between the Cortex-M4 and the host")
        st = m.ffi.new("busr_rx_state_t *")
        m.ffi.memmove(st, self.read(addr, size), size)
        return st

    def _until_prompt(self) -> str:
        buf = b""
        self.mon.settimeout(10)
        while not buf.endswith(b"(qemu) "):
            chunk = self.mon.recv(65536)
            if not chunk:
                raise RuntimeError("QEMU monitor closed")
            buf += chunk
        return buf.decode(errors="replace")

    def words(self, addr: int, n: int) -> list[int]:
        """n 32-bit words of physical memory (RAM or peripheral registers) from addr."""
        self.mon.sendall(f"xp /{n}wx 0x{addr:08x}\n".encode())
        text = self._until_prompt()
        out = []
        for line in text.splitlines():
            if m := re.match(r"^\s*([0-9a-f]{8,16}):((?:\s+0x[0-9a-f]+)+)", line.strip()):
                out += [int(w, 16) for w in m.group(2).split()]
        if len(out) != n:
            raise RuntimeError(f"xp gave {len(out)} words, expected {n}: {text!r}")
        return out

    def read(self, addr: int, size: int) -> bytes:
        words = self.words(addr & ~3, (size + (addr & 3) + 3) // 4)
        raw = b"".join(w.to_bytes(4, "little") for w in words)
        return raw[addr & 3 : (addr & 3) + size]

    def running(self) -> bool:
        return self.proc.poll() is None

    def __exit__(self, *exc) -> None:
        """Stop QEMU (SIGTERM, SIGKILL after 10 s); also after a start that failed half-way."""
        if hasattr(self, "mon"):
            self.mon.close()
        if hasattr(self, "_hold"):
            os.close(self._hold)
        if hasattr(self, "proc"):
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
            self._out.close()
