"""The generated protocol C: golden copies (a change to generated C is always visible in review),
warning-free strict builds for the host and the STM32F407, no mutable global state, and template
overrides that are stated."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from busr.cli.dispatch import main
from codegen.protocol_gen import TEMPLATE_DIR, render
from codegen.targets import TARGETS
from sil.protocol_build import CFLAGS, compile_objects

GOLDEN = Path(__file__).parent / "golden" / "protocol"
REFRESH = (
    "pytest tests/test_protocol_golden.py --update-golden (or python -m codegen.protocol_gen --out "
    "tests/golden/protocol)"
)


def test_generated_c_matches_the_golden_files(request):
    files = render().files
    if request.config.getoption("--update-golden", default=False):
        GOLDEN.mkdir(parents=True, exist_ok=True)
        for name, text in files.items():
            (GOLDEN / name).write_text(text, encoding="utf-8")
    assert sorted(p.name for p in GOLDEN.iterdir()) == sorted(files), f"refresh with {REFRESH}"
    for name, text in files.items():
        assert (GOLDEN / name).read_text(encoding="utf-8") == text, f"{name} changed: refresh with {REFRESH}"


def _no_writable_data(objs: list[Path]) -> None:
    for obj in objs:
        syms = subprocess.run(["nm", str(obj)], capture_output=True, text=True, check=True).stdout.split("\n")
        writable = [s for s in syms if len(s.split()) == 3 and s.split()[1] in "DdBbCG"]
        assert not writable, f"{obj.name}: mutable global state {writable}"


def test_generated_c_builds_warning_free_and_has_no_mutable_global_state(tmp_path):
    files = render().files
    objs = compile_objects(files, tmp_path / "host")  # the strict protocol flags (CFLAGS)
    _no_writable_data(objs)
    text = "\n".join(files.values())
    assert "malloc" not in text and "free(" not in text
    if shutil.which("clang"):  # and clang's every warning, bar padding and C99 declaration placement
        flags = [f for f in CFLAGS if f != "-fPIC"]
        flags += [
            "-Weverything",
            "-Wno-padded",
            "-Wno-declaration-after-statement",
            "-Wno-unknown-warning-option",
            "-Wno-unsafe-buffer-usage",
        ]
        sources = [str(tmp_path / "host" / n) for n in files if n.endswith(".c")]
        r = subprocess.run(["clang", *flags, "-fsyntax-only", *sources], capture_output=True, text=True)
        assert r.returncode == 0 and "warning" not in r.stderr, r.stderr


def test_generated_c_builds_for_the_stm32f407_warning_free(tmp_path, require_tool):
    cc = require_tool("arm-none-eabi-gcc", "gcc-arm-none-eabi libnewlib-arm-none-eabi")
    flags = list(TARGETS["stm32f407"].protocol_flags)  # the strict flags with the Cortex-M4F's
    files = render().files
    out = tmp_path / "m4"
    out.mkdir()
    for name, text in files.items():
        (out / name).write_text(text, encoding="utf-8")
    objs = []
    for name in sorted(n for n in files if n.endswith(".c")):
        obj = out / (name[:-2] + ".o")
        r = subprocess.run(
            [cc, *flags, "-I", str(out), "-c", str(out / name), "-o", str(obj)],
            capture_output=True,
            text=True,
        )
        assert r.returncode == 0 and not r.stderr, r.stderr
        objs.append(obj)
    _no_writable_data(objs)


def test_a_template_folder_overrides_one_template_and_says_so(tmp_path, capsys):
    custom = tmp_path / "templates"
    custom.mkdir()
    original = (TEMPLATE_DIR / "busr_protocol.c.j2").read_text()
    (custom / "busr_protocol.c.j2").write_text(original + "/* site-specific note */\n")
    r = render(custom)
    assert r.overridden == ["busr_protocol.c.j2"]
    assert r.files["busr_protocol.c"].endswith("/* site-specific note */\n")
    assert r.files["busr_rx.c"] == render().files["busr_rx.c"]
    assert main(["protocol", "c", "--out", str(tmp_path / "out"), "--templates", str(custom)]) == 0
    said = capsys.readouterr().err
    assert f"template busr_protocol.c.j2 from {custom} (overrides the built-in one)" in said
    assert (tmp_path / "out" / "busr_protocol.c").read_text().endswith("/* site-specific note */\n")


@pytest.mark.parametrize("missing", ["nowhere"])
def test_a_missing_template_folder_is_a_config_error(tmp_path, missing, capsys):
    assert main(["protocol", "c", "--out", str(tmp_path / "o"), "--templates", str(tmp_path / missing)]) == 2
    assert "templates:" in capsys.readouterr().err
