"""The STM32F407 boards: one header per board under firmware/stm32f407/boards/ holds every pin
and the crystal; this module names them and reads their pin tables (for an exported project's
README and for the tests), so the C header is the one place a pin is written."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from busr.errors import ConfigError

BOARD_DIR = Path(__file__).resolve().parent.parent / "firmware" / "stm32f407" / "boards"


@dataclass(frozen=True)
class Board:
    name: str  # the --board name, also the header's stem
    define: str  # the macro that selects it (board.h); "" for the default
    summary: str


BOARDS: dict[str, Board] = {
    b.name: b
    for b in (
        Board("stm32f407zgt6", "", "STM32F407ZGT6 (LQFP144), the paper's board"),
        Board("stm32f407vg", "BUSR_BOARD_STM32F407VG", "STM32F407VG (LQFP100), e.g. STM32F4-Discovery"),
        Board("netduinoplus2", "BUSR_BOARD_NETDUINOPLUS2", "QEMU's netduinoplus2 (STM32F405RG, LQFP64)"),
    )
}
DEFAULT_BOARD = "stm32f407zgt6"


@dataclass(frozen=True)
class Pin:
    signal: str  # USART1_TX, THRUSTER1, ...
    port: str  # "A"
    pin: int
    af: int
    comment: str  # "PA9  USART1_TX: to the Jetson's UART RX"

    @property
    def name(self) -> str:
        return f"P{self.port}{self.pin}"


@dataclass(frozen=True)
class BoardInfo:
    board: Board
    title: str  # BOARD_NAME
    package: str
    hse_hz: int
    pins: tuple[Pin, ...]


_PIN = re.compile(r"^#define BOARD_PIN_(\w+) GPIO([A-I])_BASE, (\d+)u, (\d+)u\s*/\*\s*(.*?)\s*\*/", re.M)
_STR = re.compile(r'^#define BOARD_(NAME|PACKAGE) "([^"]*)"', re.M)
_HSE = re.compile(r"^#define BOARD_HSE_HZ (\d+)u", re.M)


def board(name: str) -> Board:
    b = BOARDS.get(name)
    if b is None:
        raise ConfigError(f"board: unknown board {name!r} (one of {', '.join(BOARDS)})")
    return b


def header(name: str) -> Path:
    return BOARD_DIR / f"{board(name).name}.h"


def read(name: str) -> BoardInfo:
    """The pin table, crystal, name and package of a board header."""
    text = header(name).read_text(encoding="utf-8")
    strings = dict(_STR.findall(text))
    hse = _HSE.search(text)
    pins = tuple(Pin(s, port, int(p), int(af), c) for s, port, p, af, c in _PIN.findall(text))
    if not pins or hse is None or set(strings) != {"NAME", "PACKAGE"}:
        raise ValueError(f"{header(name)}: no BOARD_NAME, BOARD_PACKAGE, BOARD_HSE_HZ or pin lines")
    return BoardInfo(board(name), strings["NAME"], strings["PACKAGE"], int(hse.group(1)), pins)
