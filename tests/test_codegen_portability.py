"""The generated C keeps its numeric contract under anyone's build flags: C99-pedantic, C11 and
gnu11 clean, headers usable from C++, no FMA even under -ffp-contract=fast, and a refusal to
build with -ffast-math or -ffinite-math-only."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from codegen.generator import generate
from codegen.targets import PAIRS, TARGETS

STANDARDS = ("-std=c99", "-std=c11", "-std=gnu11")
WARNINGS = ("-pedantic", "-Wall", "-Wextra", "-Werror", "-Wdouble-promotion")
APT = {
    "gcc": "gcc",
    "arm-none-eabi-gcc": "gcc-arm-none-eabi",
    "arm-linux-gnueabihf-gcc": "gcc-arm-linux-gnueabihf",
}


def _compile(
    cc: str, flags: list[str], src: Path, out: Path | None = None
) -> subprocess.CompletedProcess[str]:
    cmd = [cc, *flags, "-c", str(src), "-o", str(out) if out else "/dev/null"]
    return subprocess.run(cmd, capture_output=True, text=True, check=False)


@pytest.mark.parametrize("pair", PAIRS, ids=lambda p: "-".join(p))
def test_every_file_is_clean_c99_c11_and_gnu11(pair: tuple[str, str], tmp_path: Path, require_tool) -> None:
    tgt = TARGETS[pair[0]]
    cc = require_tool(tgt.compiler, " ".join(tgt.apt_packages))
    code = generate(*pair)
    code.write(tmp_path)
    for std in STANDARDS:
        flags = [*tgt.arch_flags, std, "-O2", *WARNINGS]
        for name in code.sources:
            r = _compile(cc, flags, tmp_path / name)
            assert r.returncode == 0, f"{' '.join(pair)} {std} {name}:\n{r.stderr}"


@pytest.mark.parametrize("numeric", ["f64", "f32", "fixed"])
def test_headers_compile_as_cpp(numeric: str, tmp_path: Path, require_tool) -> None:
    gxx = require_tool("g++", "g++")
    code = generate("host", numeric)
    code.write(tmp_path)
    cpp = tmp_path / "use.cpp"
    cpp.write_text(
        code.preamble + "int main() { busr_state s; busr_initial_state(&s); return s.saturated; }\n",
        encoding="utf-8",
    )
    r = subprocess.run(
        [gxx, "-std=c++17", "-pedantic", "-Wall", "-Wextra", "-Werror", "-I", str(tmp_path), "-c", str(cpp),
         "-o", "/dev/null"],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert 'extern "C"' in code.files["busr_controller.h"]


FUSED = ("vfma", "vfms", "vfnm", "fmadd", "fmsub", "fnmadd", "fnmsub", "fmla", "fmls")
"""Fused multiply-adds: ARMv7 VFP/NEON (vfma.f32/f64, ...) and AArch64 (fmadd, vector fmla, ...)."""


@pytest.mark.parametrize(
    ("target", "numeric"),
    [
        ("stm32f407", "f32"),
        ("jetson", "f64"),
        ("jetson", "f32"),
        ("jetson-aarch64", "f64"),
        ("jetson-aarch64", "f32"),
    ],
)
def test_no_fused_multiply_add_under_ide_flags(
    target: str, numeric: str, tmp_path: Path, require_tool
) -> None:
    """STM32CubeIDE-style flags (gnu11, -Os, sections) and even -ffp-contract=fast: no vfma."""
    tgt = TARGETS[target]
    cc = require_tool(tgt.compiler, " ".join(tgt.apt_packages))
    objdump = require_tool(tgt.compiler.replace("gcc", "objdump"), " ".join(tgt.apt_packages))
    code = generate(target, numeric)
    code.write(tmp_path)
    ide = [*tgt.arch_flags, "-std=gnu11", "-Os", "-ffunction-sections", "-fdata-sections"]
    for extra in ([], ["-ffp-contract=fast"], ["-funsafe-math-optimizations"]):
        for name in code.sources:
            obj = tmp_path / f"{name}.o"
            r = _compile(cc, [*ide, *extra], tmp_path / name, obj)
            assert r.returncode == 0, r.stderr
            dis = subprocess.run([objdump, "-d", str(obj)], capture_output=True, text=True, check=True).stdout
            fused = [ln for ln in dis.splitlines() if any(f"\t{op}" in ln for op in FUSED)]
            assert fused == [], f"{name} {extra}: {fused[:3]}"


@pytest.mark.parametrize(
    ("flag", "why"),
    [("-ffast-math", "never build with fast-math flags"), ("-ffinite-math-only", "finite-math-only mode")],
)
def test_unsafe_flags_refuse_to_build(flag: str, why: str, tmp_path: Path, host_compiler: str) -> None:
    code = generate("host", "f32")
    code.write(tmp_path)
    r = _compile(host_compiler, ["-std=c99", "-O2", flag], tmp_path / "busr_adrc.c")
    assert r.returncode != 0
    assert why in r.stderr
