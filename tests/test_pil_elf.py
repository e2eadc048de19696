"""``busr pil --elf``: images built elsewhere, here the exported project built with an IDE's flags,
through the same bit-exact PIL.

STM32CubeIDE compiles with ``-std=gnu11 -Os -ffunction-sections -fdata-sections`` and no
contraction flag, and GNU C modes contract ``a * b + c`` into ``vfma`` by default; the generated
sources pin their contract, so that build, and one with ``-ffp-contract=fast`` forced, must run
bit for bit.  Like the other STM32 PIL tests these run the first STEPS steps of straight (the
transient with the largest values and the settling); ``busr pil`` runs the whole scenario."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import pytest
from pil_support import need_toolchain

from busr.cli.dispatch import main as busr_main
from busr.scenario.files import scenario_path
from codegen.config_file import read_config_file
from codegen.targets import resolve
from pil.export import export_project

STRAIGHT = scenario_path("straight")
STRAIGHT_FILE = read_config_file(STRAIGHT)
STEPS = 500
IDE_FLAGS = "-std=gnu11 -Os -ffunction-sections -fdata-sections"  # STM32CubeIDE's release defaults
FUSED = ("\tvfma", "\tvfms", "\tvfnm", "\tfmadd", "\tfmsub", "\tfnmadd", "\tfnmsub", "\tfmla", "\tfmls")


def _build(project: Path, build: Path, toolchain: str, c_flags: str, cmake: str) -> None:
    conf = subprocess.run(
        [cmake, "-S", str(project), "-B", str(build), f"-DCMAKE_TOOLCHAIN_FILE={project / toolchain}",
         f"-DBUSR_C_FLAGS={c_flags}"],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert conf.returncode == 0 and conf.stderr == "", conf.stderr
    made = subprocess.run([cmake, "--build", str(build)], capture_output=True, text=True, check=False)
    assert made.returncode == 0 and made.stderr == "", made.stdout + made.stderr
    flags = (build / "CMakeFiles" / "busr_common.dir" / "flags.make").read_text()
    assert c_flags in flags and "-ffp-contract=off" not in flags.replace(c_flags, "")


def _fused(objdump: str, elf: Path, ours: bool = False) -> list[str]:
    """The fused multiply-adds in elf (``ours``: only in busr_*, pil_* and main, not the C library),
    each as "function: instruction"."""
    dis = subprocess.run([objdump, "-d", str(elf)], capture_output=True, text=True, check=True).stdout
    found, function = [], ""
    for ln in dis.splitlines():
        m = re.match(r"^[0-9a-f]+ <(\S+)>:$", ln)
        if m:
            function = m[1]
        elif any(op in ln for op in FUSED) and (not ours or function.startswith(("busr_", "pil_", "main"))):
            found.append(f"{function}: {ln.strip()}")
    return found


def _functions(objdump: str, elf: Path) -> set[str]:
    dis = subprocess.run([objdump, "-d", str(elf)], capture_output=True, text=True, check=True).stdout
    return set(re.findall(r"^[0-9a-f]+ <(\S+)>:$", dis, re.M))


def _pil(target: str, numeric: str, elf: Path, js: Path, steps: int | None = STEPS) -> dict:
    argv = ["pil", "--target", target, "--numeric", numeric, "--scenario", "straight", "--elf", str(elf)]
    argv += ["--json", str(js), *(["--steps", str(steps)] if steps else [])]
    assert busr_main(argv) == 0
    return json.loads(js.read_text())


@pytest.fixture(scope="module")
def stm32_project(tmp_path_factory: pytest.TempPathFactory) -> Path:
    need_toolchain("stm32f407")
    out = tmp_path_factory.mktemp("ide") / "project"
    export_project(*resolve("stm32f407", "f32"), STRAIGHT_FILE, 1, out)
    return out


CONTRACTION = {"ide-defaults": "", "contract-fast": " -ffp-contract=fast"}


@pytest.fixture(scope="module")
def ide_builds(
    stm32_project: Path, tmp_path_factory: pytest.TempPathFactory, require_tool
) -> dict[str, Path]:
    cmake = require_tool("cmake", "cmake")
    root = tmp_path_factory.mktemp("ide-builds")
    for name, contraction in CONTRACTION.items():
        _build(stm32_project, root / name, "cmake/arm-none-eabi.cmake", IDE_FLAGS + contraction, cmake)
    return {name: root / name for name in CONTRACTION}


def test_ide_flags_fuse_nothing_and_contraction_changes_no_byte(
    ide_builds: dict[str, Path], require_tool
) -> None:
    objdump = require_tool("arm-none-eabi-objdump", "binutils-arm-none-eabi")
    for image in ("busr-pil", "busr-fw", "busr-onboard"):
        for build in ide_builds.values():
            assert _fused(objdump, build / f"{image}.elf") == [], build / image  # the pragmas win
        bins = {name: (build / f"{image}.bin").read_bytes() for name, build in ide_builds.items()}
        assert bins["ide-defaults"] == bins["contract-fast"], image


@pytest.mark.parametrize("build", list(CONTRACTION))
def test_the_exported_pil_image_built_with_ide_flags_is_bit_exact(
    ide_builds: dict[str, Path], build: str, tmp_path: Path
) -> None:
    r = _pil("stm32f407", "f32", ide_builds[build] / "busr-pil.elf", tmp_path / "pil.json")
    assert r["mismatches"] == 0, r["first_mismatch"]
    assert r["steps"] == STEPS and r["values_compared"] == STEPS * 3 * (23 + 17)


def test_an_aarch64_build_at_o3_with_contraction_is_bit_exact(tmp_path: Path, require_tool) -> None:
    """The 64-bit Jetson build of the export with GCC's most aggressive safe optimisation (its
    AArch64 default contracts to fmadd) runs the whole scenario bit for bit."""
    cmake = require_tool("cmake", "cmake")
    need_toolchain("jetson-aarch64")
    objdump = require_tool("aarch64-linux-gnu-objdump", "binutils-aarch64-linux-gnu")
    project = tmp_path / "jetson"
    export_project(*resolve("jetson-aarch64", "f64"), STRAIGHT_FILE, 1, project)
    flags = "-std=gnu11 -O3 -ffp-contract=fast"
    _build(project, tmp_path / "build", "cmake/aarch64-linux-gnu.cmake", flags, cmake)
    exe = tmp_path / "build" / "busr-jetson"
    assert _fused(objdump, exe, ours=True) == []  # glibc's own fma() may use fmadd: not ours
    assert {"busr_step", "busr_leso", "pil_serve"} <= _functions(objdump, exe)
    r = _pil("jetson-aarch64", "f64", exe, tmp_path / "pil.json", steps=None)
    assert r["mismatches"] == 0 and r["steps"] == 3000, r["first_mismatch"]


def test_images_that_are_not_pil_images_of_the_run_are_one_line_errors(
    stm32_project: Path, tmp_path: Path, capsys, require_tool
) -> None:
    cmake = require_tool("cmake", "cmake")
    build = tmp_path / "build"
    _build(stm32_project, build, "cmake/arm-none-eabi.cmake", "-std=c99 -O2", cmake)
    base = ["pil", "--scenario", "straight", "--steps", "2"]
    pil, fw = str(build / "busr-pil.elf"), str(build / "busr-fw.elf")
    readme = str(stm32_project / "README.md")
    cases = [
        ("stm32f407", "f32", fw, "no PIL server"),
        ("jetson", "f64", pil, "bare-metal image"),
        ("jetson-aarch64", "f64", pil, "32-bit ARM"),
        ("stm32f407", "f32", readme, "not a"),
        ("stm32f407", "q19", pil, "--numeric f32"),
    ]
    for target, numeric, elf, message in cases:
        argv = [*base, "--target", target, "--numeric", numeric, "--elf", elf]
        assert busr_main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert err and message in err[-1] and err[-1].startswith("busr: error: elf: "), err
