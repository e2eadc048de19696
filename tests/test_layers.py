"""The layers point one way (DESIGN.md): the reference ``busr/`` and its protocol model import
nothing from ``codegen``, ``sil``, ``pil`` or the transports ``bus``; the firmware's C repeats no
framing code.  ``busr/cli.py`` is the dispatcher on top of every layer and names the command
modules as strings, so it is the one module left out."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
UPPER = ("codegen", "sil", "pil", "bus")
DISPATCHER = ROOT / "busr" / "cli.py"


def _imported(path: Path) -> set[str]:
    """Every module an ``import`` or ``from ... import`` names, at any depth of the file."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
    return names


def _upper(name: str) -> bool:
    return name.split(".")[0] in UPPER


def test_busr_imports_nothing_from_the_layers_above():
    found = {
        f"{p.relative_to(ROOT)}: {name}"
        for p in sorted((ROOT / "busr").rglob("*.py"))
        if p != DISPATCHER
        for name in _imported(p)
        if _upper(name)
    }
    assert not found, "busr/ imports from a layer above it:\n" + "\n".join(sorted(found))


def test_the_check_sees_imports_inside_functions(tmp_path):
    p = tmp_path / "m.py"
    p.write_text("def f():\n    from sil.cmodule import cache_dir\n    import pil.link\n")
    assert {n for n in _imported(p) if _upper(n)} == {"sil.cmodule", "pil.link"}


def test_importing_every_busr_module_loads_no_upper_layer():
    modules = sorted(
        ".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
        for p in (ROOT / "busr").rglob("*.py")
        if p != DISPATCHER
    )
    code = (
        "import importlib, sys\n"
        f"for m in {modules!r}: importlib.import_module(m)\n"
        f"print(sorted(m for m in sys.modules if m.split('.')[0] in {UPPER!r}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert out.stdout.strip() == "[]"


C_FRAMING_DEF = re.compile(r"^[\w *]*\b\w*(cobs|crc|frame_rx|deframe)\w*\s*\([^;{]*\)\s*\{", re.I | re.M)


def test_protocol_framing_is_written_once():
    """No COBS or CRC code outside the generated framing (busr_frame_*) and its Python mirror."""
    sources = sorted((ROOT / "firmware").rglob("*.[ch]"))
    hand_written = [str(p.relative_to(ROOT)) for p in sources if C_FRAMING_DEF.search(p.read_text())]
    assert not hand_written, hand_written
    assert C_FRAMING_DEF.search("static long cobs_decode(const uint8_t *in, size_t n)\n{")
    assert not C_FRAMING_DEF.search("    if (data[0] != busr_e2e_crc(id, data)) {")  # a call
    python = [
        p.relative_to(ROOT)
        for d in ("pil", "sil", "bus", "codegen")
        for p in (ROOT / d).rglob("*.py")
        if "def cobs" in p.read_text() or "crc16" in p.read_text()
    ]
    assert not python, python


def test_firmware_spells_no_constant_the_generated_protocol_header_defines():
    """Control period, timeouts, bit rates, counter modulo and code scales come from
    busr_protocol.h (generated from busr/protocol/spec.py), not from literals in the firmware."""
    from busr.protocol import spec

    values = {
        spec.CONTROL_PERIOD_US,
        spec.DEFAULT_TIMEOUT_PERIODS * spec.CONTROL_PERIOD_US,
        spec.STATUS_PERIOD_US,
        spec.CAN_BITRATE,
        spec.SERIAL_BAUD,
        *(k * s.codes_per_unit for m in spec.MESSAGES for s in m.values if s.codes_per_unit for k in (1, 2)),
        *(s.raw_max for m in (spec.THRUST, spec.SERVO) for s in m.values),
    }
    firmware = ROOT / "firmware"
    files = sorted(str(p.relative_to(firmware)) for p in firmware.rglob("*.[ch]"))
    assert "stm32f407/boards/stm32f407zgt6.h" in files and "stm32f407/pwm.c" in files
    literal = re.compile(r"(?<![\w.])(\d+)u?\b")
    found = []
    for f in files:
        code = re.sub(r"/\*.*?\*/|//[^\n]*", "", (ROOT / "firmware" / f).read_text(), flags=re.S)
        code = re.sub(r"#define \w+_US_(MIN|MAX|NEUTRAL) \d+u", "", code)  # pulse widths: hardware
        code = re.sub(r"case (\d+):\s*return B\1;", "", code)  # termios speed table (jetson/link.c)
        found += [f"{f}: {m[1]}" for m in literal.finditer(code) if int(m[1]) in values]
        modulo = [m[1] for m in re.finditer(r"%\s*(\d+)", code) if int(m[1]) == spec.COUNTER_MODULO]
        found += [f"{f}: % {m}" for m in modulo]
    assert not found, found


def test_every_pin_is_written_in_its_board_header():
    """The drivers take every pin from the board header (firmware/stm32f407/boards/): each
    gpio_set_af call names a BOARD_PIN_ macro, and every board defines the same signals."""
    from pil.boards import BOARDS, read

    used = set()
    for p in sorted((ROOT / "firmware" / "stm32f407").glob("*.c")):
        code = re.sub(r"/\*.*?\*/", "", p.read_text(), flags=re.S)
        for m in re.finditer(r"\bgpio_set_af\(\s*([^,)]*)", code):
            arg = m[1].strip()
            if arg.startswith("uint32_t"):  # the definition
                continue
            assert arg.startswith("BOARD_PIN_"), f"{p.name}: gpio_set_af({arg}, ...)"
            used.add(arg.removeprefix("BOARD_PIN_"))
    assert len(used) == 12  # USART1 TX/RX, CAN1 RX/TX, 4 thrusters, 4 servos
    for name in BOARDS:
        info = read(name)
        assert {p.signal for p in info.pins} == used, name
        assert len({(p.port, p.pin) for p in info.pins}) == len(info.pins), f"{name}: a pin used twice"
