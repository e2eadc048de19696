"""The firmware commands of README.md and docs/firmware.md, and the build line ``busr firmware
export`` prints, run as printed by a shell from the root of a fresh copy of the repository: they
build ``.elf``, ``.bin`` and ``.hex`` of every stm32f407 image (and the Jetson's program).

The one change to a printed line: the README's ``busr pil ... --elf`` run gets ``--steps 20``
appended (the full 3,000 steps take minutes on QEMU; ``tests/test_pil_runs.py`` covers them)."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest
from pil_support import need_toolchain

ROOT = Path(__file__).resolve().parent.parent
IMAGES = ("busr-pil", "busr-fw", "busr-onboard")
# what a fresh clone does not hold (.gitignore's build products)
NOT_IN_A_CLONE = shutil.ignore_patterns(
    ".git", "build", "dist", "__pycache__", "*.pyc", "*.egg-info", ".pytest_cache", ".ruff_cache",
    ".hypothesis", "out*", "fw[0-9]*", "*.so", ".venv", "*.keys", "busr_key.c",
)  # fmt: skip


def sh_blocks(markdown: Path) -> list[list[str]]:
    """The lines of every ```sh block of a Markdown file."""
    return [b.strip("\n").splitlines() for b in re.findall(r"```sh\n(.*?)```", markdown.read_text(), re.S)]


def firmware_lines(markdown: Path) -> list[str]:
    """The firmware export / CMake / firmware build / pil --elf lines of the first block that
    exports a project, in order."""
    block = next(b for b in sh_blocks(markdown) if any(line.startswith("busr firmware export") for line in b))
    builds = ("busr firmware export", "cmake ", "busr firmware build")
    pil_elf = [line for line in block if line.startswith("busr pil ") and " --elf " in line]
    return [line for line in block if line.startswith(builds) or line in pil_elf]


@pytest.fixture
def clone(tmp_path: Path) -> Path:
    """A fresh copy of the repository (its sources, no build products) to run commands in."""
    dest = tmp_path / "busr"
    shutil.copytree(ROOT, dest, ignore=NOT_IN_A_CLONE)
    return dest


def run(line: str, cwd: Path) -> subprocess.CompletedProcess:
    """One printed line, through bash, with the copy's sources first on the import path."""
    env = {**os.environ, "PYTHONPATH": str(cwd)}
    proc = subprocess.run(
        ["bash", "-e", "-o", "pipefail", "-c", line], cwd=cwd, env=env, capture_output=True, text=True
    )
    assert proc.returncode == 0, f"{line}\n{proc.stdout}{proc.stderr}"
    return proc


def _pil_short(line: str) -> str:
    return f"{line} --steps 20" if line.startswith("busr pil ") else line


@pytest.mark.parametrize("doc", ["README.md", "docs/firmware.md"])
def test_the_documented_firmware_commands_build_elf_bin_and_hex(doc: str, clone: Path, require_tool) -> None:
    require_tool("cmake", "cmake")
    require_tool("git", "git")
    need_toolchain("stm32f407")
    lines = firmware_lines(ROOT / doc)
    assert [line.split()[0:2] for line in lines][:2] == [["busr", "firmware"], ["cmake", "-S"]], lines
    printed = ""
    for line in lines:
        out = run(_pil_short(line), clone).stdout
        if line.startswith("busr firmware export"):
            printed = out
        if line.startswith("busr pil "):
            assert "0 differed" in out or "0 mismatches" in out, out
    # the build line the export prints is the documented one
    assert f"  build: {lines[1]}" in printed.splitlines(), printed
    folders = [Path(m) for line in lines for m in re.findall(r"-B (\S+)|--out (\S+)", line) for m in m if m]
    built = [clone / f for f in folders if (clone / f / "busr-fw.elf").is_file()]
    assert built, f"no images under {folders}"
    for folder in built:
        for name in IMAGES:
            for ext in (".elf", ".bin", ".hex"):
                assert (folder / f"{name}{ext}").is_file(), f"{folder.relative_to(clone)}/{name}{ext}"
            assert (folder / f"{name}.bin").read_bytes()  # not empty
            assert (folder / f"{name}.hex").read_text().startswith(":020000040800F2")  # at 0x08000000
    if doc == "docs/firmware.md":
        assert clone / "build" / "f32" in built  # `busr firmware build ... --out build/f32`: parents made
        assert not list((clone / "build" / "f32").glob("*.keys"))  # its key file lies beside it
    # every folder the commands made is one a `git status` of the clone would not show
    ignored = run("git init -q . && git check-ignore " + " ".join(map(str, folders)), clone).stdout.split()
    assert sorted(ignored) == sorted(map(str, folders)), ignored


def test_the_jetson_export_prints_a_build_line_that_works(clone: Path, require_tool) -> None:
    require_tool("cmake", "cmake")
    need_toolchain("jetson-aarch64")
    export = (
        "busr firmware export --target jetson-aarch64 --numeric f64 "
        "--config busr/scenarios/straight.toml --robot 1 --out fwj"
    )
    out = run(export, clone).stdout
    line = next(s.removeprefix("  build: ") for s in out.splitlines() if s.startswith("  build: "))
    assert line.startswith("cmake -S fwj -B fwj/build -DCMAKE_TOOLCHAIN_FILE=cmake/aarch64-linux-gnu.cmake ")
    run(line, clone)
    assert (clone / "fwj" / "build" / "busr-jetson").is_file()
