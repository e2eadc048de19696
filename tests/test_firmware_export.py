"""``busr firmware export``: a project folder that builds on its own, with CMake from a clean
folder and with make, into the very images ``busr firmware build`` links, warning-free; its
README's pin map is the board header's, its flash commands name OpenOCD files that exist."""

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
from pil import boards
from pil.build import build_firmware
from pil.export import export_project
from pil.size_report import FLASH_BYTES

ROOT = Path(__file__).resolve().parent.parent
STRAIGHT = scenario_path("straight")
STRAIGHT_FILE = read_config_file(STRAIGHT)
IMAGES = ("busr-pil", "busr-fw", "busr-onboard")


def _run(cmd: list[str], cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, check=False)


@pytest.fixture(scope="module")
def project(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("export") / "robot1"
    rc = busr_main(
        ["firmware", "export", "--target", "stm32f407", "--numeric", "f32", "--config", str(STRAIGHT),
         "--robot", "1", "--out", str(out)]
    )  # fmt: skip
    assert rc == 0
    return out


@pytest.fixture(scope="module")
def cmake_build(project: Path, require_tool) -> tuple[Path, str]:
    """The README's build, from a clean folder: (build folder, everything CMake printed)."""
    cmake = require_tool("cmake", "cmake")
    need_toolchain("stm32f407")
    build = project / "build"
    conf = _run(
        [
            cmake,
            "-S",
            str(project),
            "-B",
            str(build),
            f"-DCMAKE_TOOLCHAIN_FILE={project}/cmake/arm-none-eabi.cmake",
        ]
    )
    assert conf.returncode == 0, conf.stdout + conf.stderr
    assert conf.stderr == "", conf.stderr  # no CMake warning
    made = _run([cmake, "--build", str(build)])
    assert made.returncode == 0, made.stdout + made.stderr
    assert made.stderr == "", made.stderr  # no compiler, linker or CMake diagnostic
    return build, conf.stdout + made.stdout


def test_the_folder_is_self_contained_and_reproducible(project: Path, tmp_path: Path) -> None:
    files = sorted(
        p for p in project.rglob("*") if p.is_file() and "build" not in p.relative_to(project).parts
    )
    names = {str(p.relative_to(project)) for p in files}
    for must in ("CMakeLists.txt", "Makefile", "README.md", "cmake/arm-none-eabi.cmake", "busr-export.json",
                 "generated/busr_config.c", "generated/busr_controller.c", "generated/busr_protocol.h",
                 "firmware/stm32f407/boards/stm32f407zgt6.h", "firmware/stm32f407/stm32f407xg.ld",
                 "tools/size_report.py", "tools/pil/stack.py", "scenario/straight.toml"):  # fmt: skip
        assert must in names, must
    for p in files:
        assert str(ROOT) not in p.read_text(encoding="utf-8", errors="replace"), f"{p} names the checkout"
    record = json.loads((project / "busr-export.json").read_text())
    assert record["robot"] == 1 and record["target"] == "stm32f407" and record["board"] == "stm32f407zgt6"
    assert "busr_config_robot1 = {" in (project / "generated/busr_config.c").read_text()
    assert "busr_config_robot2" not in (project / "generated/busr_config.c").read_text()
    again = export_project(*resolve("stm32f407", "f32"), STRAIGHT_FILE, 1, tmp_path / "again")
    for name in again.files:
        assert (tmp_path / "again" / name).read_bytes() == (project / name).read_bytes(), name
    # into an earlier export: fine
    export_project(*resolve("stm32f407", "f32"), STRAIGHT_FILE, 1, tmp_path / "again")


def test_cmake_builds_the_three_images_with_bin_hex_and_size_report(cmake_build: tuple[Path, str]) -> None:
    build, printed = cmake_build
    assert "warning" not in printed.lower()
    for name in IMAGES:
        for ext in (".elf", ".bin", ".hex", ".map", ".size.json"):
            assert (build / f"{name}{ext}").is_file(), name + ext
        size = json.loads((build / f"{name}.size.json").read_text())
        assert 0 < size["flash"] < FLASH_BYTES // 16
        assert size["ram"] > 0
        assert 0 < size["stack"] <= size["stack_with_irqs"] < size["stack_reserved"]
        assert size["stack_path"][0] == "main"
        # the raw image is the flash content from 0x08000000; the hex file says the same address
        assert (build / f"{name}.bin").stat().st_size == size["flash"]
        hexfile = (build / f"{name}.hex").read_text().splitlines()
        assert hexfile[0] == ":020000040800F2" and hexfile[-1] == ":00000001FF"
    assert re.search(r"onboard flash +\d+ B .* deepest stack \d+ B \(with interrupts \d+ B\)", printed)
    assert "busr_step" in json.loads((build / "busr-onboard.size.json").read_text())["stack_path"]


def test_make_and_busr_firmware_build_link_the_same_images(
    project: Path, cmake_build: tuple[Path, str], tmp_path: Path, require_tool
) -> None:
    build, _ = cmake_build
    make = require_tool("make", "make")
    r = _run([make, "-C", str(project), f"OUT={tmp_path / 'out'}"])
    assert r.returncode == 0 and r.stderr == "", r.stderr
    # an export holds no key: its deployment images are the plain build's
    fw = build_firmware(*resolve("stm32f407", "f32"), tmp_path / "fw", STRAIGHT_FILE, robots="1", plain=True)
    objcopy = require_tool("arm-none-eabi-objcopy", "binutils-arm-none-eabi")
    for name in IMAGES:
        cmake_bin = (build / f"{name}.bin").read_bytes()
        assert (tmp_path / "out" / f"{name}.bin").read_bytes() == cmake_bin, f"make {name}"
        raw = tmp_path / f"{name}.bin"
        subprocess.run(
            [objcopy, "-O", "binary", str(fw.image(name.removeprefix("busr-"))), str(raw)], check=True
        )
        assert raw.read_bytes() == cmake_bin, f"busr firmware build {name}"


def test_the_readme_gives_the_board_pins_and_working_flash_commands(project: Path, require_tool) -> None:
    readme = (project / "README.md").read_text()
    info = boards.read("stm32f407zgt6")
    assert "STM32F407ZGT6 (LQFP144)" in readme and "Crystal 8 MHz" in readme
    for p in info.pins:
        assert re.search(rf"\| {p.signal} \| {p.name} \| AF{p.af} \|", readme), p
    m = re.search(
        r'^openocd (-f \S+ -f \S+) -c "program build/busr-onboard\.elf verify reset exit"$', readme, re.M
    )
    assert m, "no OpenOCD program command"
    assert "st-flash --reset write build/busr-onboard.bin 0x08000000" in readme
    assert (
        "busr pil --target stm32f407 --numeric f32 --config scenario/straight.toml --elf build/busr-pil.elf"
        in readme
    )
    openocd = require_tool("openocd", "openocd")
    # the interface and target scripts exist and parse (flashing itself needs a probe)
    r = _run([openocd, *m.group(1).split(), "-c", "shutdown"])
    assert r.returncode == 0, r.stderr
    assert _run(
        [openocd, "-f", "interface/stlink.cfg", "-f", "target/no-such-mcu.cfg", "-c", "shutdown"]
    ).returncode


@pytest.mark.parametrize("board", ["stm32f407vg", "netduinoplus2"])
def test_every_board_variant_builds(board: str, tmp_path: Path, require_tool) -> None:
    """The drivers with each board header; the README follows the board."""
    need_toolchain("stm32f407")
    out = tmp_path / board
    export_project(*resolve("stm32f407", "f32"), STRAIGHT_FILE, 1, out, board=board)
    info = boards.read(board)
    readme = (out / "README.md").read_text()
    assert f"{info.title} ({info.package})" in readme and f"| SERVO1 | {info.pins[8].name} |" in readme
    make = require_tool("make", "make")
    r = _run([make, "-C", str(out)])
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert (out / "out" / "busr-onboard.hex").is_file()


def test_jetson_aarch64_export_cross_builds_with_cmake(tmp_path: Path, require_tool) -> None:
    cmake = require_tool("cmake", "cmake")
    need_toolchain("jetson-aarch64")
    out = tmp_path / "jetson"
    ex = export_project(*resolve("jetson-aarch64", "f64"), STRAIGHT_FILE, 2, out)
    assert ex.toolchain_file == "cmake/aarch64-linux-gnu.cmake"
    conf = _run(
        [cmake, "-S", str(out), "-B", str(out / "build"), f"-DCMAKE_TOOLCHAIN_FILE={out / ex.toolchain_file}"]
    )
    assert conf.returncode == 0 and conf.stderr == "", conf.stderr
    made = _run([cmake, "--build", str(out / "build")])
    assert made.returncode == 0 and made.stderr == "", made.stderr
    exe = (out / "build" / "busr-jetson").read_bytes()
    assert exe[:4] == b"\x7fELF" and exe[4] == 2 and exe[18] == 183  # 64-bit, EM_AARCH64
    assert "busr-jetson --robot 2" in (out / "README.md").read_text()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--robot", "4"], "robot: must be 1..3"),
        (["--robot", "0"], "robot: must be 1..3"),
        (
            ["--target", "jetson", "--numeric", "f64", "--board", "stm32f407vg"],
            "board: boards are for the stm32f407",
        ),
        (["--numeric", "f64"], "numeric: stm32f407 supports"),
    ],
)
def test_bad_exports_are_one_line_errors(argv: list[str], message: str, tmp_path: Path, capsys) -> None:
    base = {"--target": "stm32f407", "--numeric": "f32", "--config": str(STRAIGHT), "--robot": "1"}
    for k, v in zip(argv[::2], argv[1::2], strict=True):
        base[k] = v
    args = ["firmware", "export", *(x for kv in base.items() for x in kv), "--out", str(tmp_path / "x")]
    assert busr_main(args) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err


def test_an_export_refuses_a_step_the_firmware_loop_does_not_run(tmp_path: Path, capsys) -> None:
    cfg = tmp_path / "fast.toml"
    cfg.write_text(STRAIGHT.read_text().replace("step = 0.02 ", "step = 0.01 "))
    args = ["firmware", "export", "--target", "stm32f407", "--numeric", "f32", "--config", str(cfg)]
    assert busr_main([*args, "--robot", "1", "--out", str(tmp_path / "x")]) == 2
    assert "simulation.step: the firmware's control period is 0.02 s" in capsys.readouterr().err
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "mine.txt").write_text("not an export")
    assert busr_main([*args[:-1], str(STRAIGHT), "--robot", "1", "--out", str(tmp_path / "full")]) == 2
    assert "not empty" in capsys.readouterr().err


def test_the_readme_gives_the_sizes_the_build_reports(cmake_build: tuple[Path, str]) -> None:
    """The README's flash / RAM figures of the exported f32 images are this build's size report
    (KB = 1000 B, one decimal; within 3 %: another compiler release moves them a little)."""
    build, _ = cmake_build
    text = " ".join((ROOT / "README.md").read_text().split())
    m = re.search(
        r"\(robot 1, f32\): PIL ([\d.]+) KB flash / ([\d.]+) KB RAM, command node ([\d.]+) KB / ([\d.]+) KB, "
        r"on-board controller ([\d.]+) KB / ([\d.]+) KB, of 1 MiB / 128 KiB, "
        r"deepest stack at most ([\d.]+) KB",
        text,
    )
    assert m, "the README's export sizes sentence"
    said = [float(x) * 1000 for x in m.groups()]
    size = {n: json.loads((build / f"{n}.size.json").read_text()) for n in IMAGES}
    measured = [size[n][k] for n in IMAGES for k in ("flash", "ram")]
    measured.append(max(s["stack_with_irqs"] for s in size.values()))
    for doc, got in zip(said, measured, strict=True):
        assert abs(doc - got) <= 0.03 * got + 50, (said, measured)
