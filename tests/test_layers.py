"""The layers point one way (DESIGN.md): the reference ``busr/`` and its protocol model import
nothing from ``codegen``, ``sil``, ``pil`` or the transports ``bus``; inside ``busr/`` each folder
imports only the folders below it, ``control/`` (the C's source) only ``numeric/``; no import circle,
no import hidden in a function but a command front end's lazy ones; the firmware's C repeats no
framing code.  ``busr/cli/dispatch.py`` is the dispatcher on top of every layer and names the command
modules as strings, so it is the one module left out of the first check."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
UPPER = ("codegen", "sil", "pil", "bus", "campaign")
DISPATCHER = ROOT / "busr" / "cli" / "dispatch.py"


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


def test_campaign_sits_above_sil_and_below_the_cli():
    """campaign/ builds on sil/ and busr/; nothing below it (busr, codegen, sil) imports it."""
    below = {
        f"{p.relative_to(ROOT)}: {name}"
        for d in ("busr", "codegen", "sil")
        for p in sorted((ROOT / d).rglob("*.py"))
        if p != DISPATCHER
        for name in _imported(p)
        if name.split(".")[0] == "campaign"
    }
    assert not below, "a layer below campaign/ imports it:\n" + "\n".join(sorted(below))
    used = {name.split(".")[0] for p in (ROOT / "campaign").rglob("*.py") for name in _imported(p)}
    assert {"sil", "busr"} <= used and not used & {"pil", "bus"}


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


# ----------------------------------------------------------------------------------------
# inside busr/: one folder per concern, arrows one way

PACKAGES = ("busr", "codegen", "sil", "pil", "bus", "campaign")
BUSR_FOLDERS = {
    # folder -> the busr folders it may import (besides itself and busr.errors)
    "numeric": set(),
    "control": {"numeric"},
    "protocol": set(),
    "scenario": {"numeric", "control"},
    "sim": {"numeric", "control", "scenario"},
    "analysis": {"numeric", "control", "scenario", "sim"},
    "cli": {"numeric", "control", "protocol", "scenario", "sim", "analysis"},
}

# First-party imports inside functions: only a command's front end defers what only some of its
# commands need (python-can, cffi and compiled C, matplotlib, Dask, cryptography), so that
# ``busr --help`` and every other command start without them.  Nothing else defers an import:
# a circle is undone by moving the shared piece where both sides can import it.
LAZY_CLI_IMPORTS = {
    "busr/cli/comms.py": {"busr.cli.comms_plot"},
    "busr/cli/sim.py": {"busr.cli.plot"},
    "sil/cli.py": {"sil.junit"},
    "pil/cli.py": {"pil.export", "pil.node_run", "pil.size_report", "pil.elf", "sil.junit"},
    "bus/cli.py": {
        "bus.auth_link", "bus.can_bus", "bus.confirm", "bus.realtime", "bus.logs", "busr.protocol.keys",
        "bus.serial_node", "bus.serial_port", "busr.protocol.dbc", "codegen.protocol_gen",
    },
    "bus/link_cli.py": {"bus.can_bus", "bus.serial_port"},
    "bus/stream_cli.py": {
        "bus.logs", "busr.cli.sim", "bus.stream_verdict", "bus.stream", "busr.protocol.receiver",
    },
    "campaign/cli.py": {"sil.coverage", "campaign.distributed"},
}


def _sources() -> list[Path]:
    return [p for d in PACKAGES for p in sorted((ROOT / d).rglob("*.py"))]


def _first_party(name: str) -> bool:
    return name.split(".")[0] in PACKAGES


def _imports_by_depth(path: Path) -> tuple[set[str], set[str]]:
    """(modules imported at module level, first-party modules imported inside a function)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    top: set[str] = set()
    inner: set[str] = set()

    def names(node: ast.AST) -> set[str]:
        if isinstance(node, ast.Import):
            return {a.name for a in node.names}
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            return {node.module} | {f"{node.module}.{a.name}" for a in node.names}
        return set()

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            found = {n for n in names(child) if _first_party(n)}
            (inner if in_function else top).update(found)
            visit(child, in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)))

    visit(tree, False)
    return top, inner


def _module_name(path: Path) -> str:
    return ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")


def _modules() -> set[str]:
    return {_module_name(p) for p in _sources()}


def _only_modules(names: set[str], modules: set[str]) -> set[str]:
    """``from a.b import c``: the module ``a.b.c`` if it is one, else ``a.b``."""
    return {n for n in names if n in modules}


def test_each_busr_folder_imports_only_the_folders_below_it():
    modules = _modules()
    wrong = []
    for p in sorted((ROOT / "busr").rglob("*.py")):
        rel = p.relative_to(ROOT / "busr").parts
        if len(rel) == 1:
            continue  # busr/__init__.py, __main__.py, errors.py
        folder = rel[0]
        top, inner = _imports_by_depth(p)
        for name in _only_modules(top | inner, modules):
            parts = name.split(".")
            if parts[0] != "busr" or name == "busr.errors" or len(parts) < 3:
                continue
            if parts[1] != folder and parts[1] not in BUSR_FOLDERS[folder]:
                wrong.append(f"{p.relative_to(ROOT)} imports {name}")
    assert not wrong, "\n".join(wrong)
    assert set(BUSR_FOLDERS) == {d.name for d in (ROOT / "busr").iterdir() if (d / "__init__.py").is_file()}


def test_control_imports_only_numeric_and_is_what_the_tracer_traces():
    """The C is made of busr/control/ only; it builds on busr/numeric/ and nothing else of busr."""
    from codegen import trace

    for p in sorted((ROOT / "busr" / "control").glob("*.py")):
        top, inner = _imports_by_depth(p)
        busr_names = {n for n in top | inner if n.startswith("busr.")}
        other = {n for n in busr_names if not n.startswith(("busr.numeric", "busr.control"))}
        assert not other, f"{p.relative_to(ROOT)}: {sorted(other)}"
    assert Path(trace._REFERENCE_DIR) == ROOT / "busr" / "control"


def test_no_first_party_import_inside_a_function_but_the_listed_lazy_cli_ones():
    modules = _modules()
    found: dict[str, set[str]] = {}
    for p in _sources():
        _, inner = _imports_by_depth(p)
        if inner := _only_modules(inner, modules):
            found[str(p.relative_to(ROOT))] = inner
    assert found == LAZY_CLI_IMPORTS


def _circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The import circles of ``graph`` (module -> modules it imports): Tarjan's strongly connected
    components of more than one module."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    circles = []

    def connect(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            scc = []
            while True:
                w = stack.pop()
                scc.append(w)
                if w == v:
                    break
            if len(scc) > 1:
                circles.append(sorted(scc))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    return circles


def test_the_circle_finder_finds_circles():
    assert _circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _circles({"a": {"b"}, "b": set()}) == []


def test_no_import_circle_among_the_modules():
    """Module-level imports form no circle; with no function-local imports but the listed lazy CLI
    ones (above), no circle is hidden either."""
    modules = _modules()
    graph = {}
    for p in _sources():
        top, _ = _imports_by_depth(p)
        name = _module_name(p)
        graph[name] = {m for m in _only_modules(top, modules) if m != name and not name.startswith(m + ".")}
    assert not _circles(graph)


def test_config_error_is_imported_only_from_where_it_is_defined():
    wrong = []
    files = [*_sources(), *(p for d in ("tests", "benchmarks") for p in sorted((ROOT / d).rglob("*.py")))]
    for p in files:
        for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            named = isinstance(node, ast.ImportFrom) and any(a.name == "ConfigError" for a in node.names)
            if named and node.module != "busr.errors":
                wrong.append(f"{p.relative_to(ROOT)}:{node.lineno}: from {node.module}")
    assert not wrong, "\n".join(wrong)
