"""Cross-compiled firmware: warning-free builds, sizes well inside the STM32F407, toolchain messages."""

from __future__ import annotations

import argparse
import json
import subprocess
from pathlib import Path

import pytest
from pil_support import firmware, need_toolchain

from busr.errors import ConfigError
from busr.numeric.backends import make_backend
from codegen.targets import TARGETS, resolve
from pil import cli, toolchain
from pil.build import FLASH_BYTES, SRAM_BYTES, build_firmware

BUILDS = [
    ("stm32f407", "f32"),
    ("stm32f407", "fixed"),
    ("jetson", "f64"),
    ("jetson", "f32"),
    ("jetson-aarch64", "f64"),
    ("jetson-aarch64", "f32"),
]


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("firmware")


@pytest.mark.parametrize("target, numeric", BUILDS)
def test_builds_warning_free_with_the_numeric_contract(root: Path, target: str, numeric: str) -> None:
    fw = firmware(target, numeric, root)  # build_firmware fails on any compiler diagnostic
    for flag in ("-Wall", "-Wextra", "-Werror", "-Wdouble-promotion", "-ffp-contract=off", "-std=c99"):
        assert flag in fw.flags
    for im in fw.images.values():
        assert Path(im.path).is_file()
        assert im.stack > 0 and im.stack_path[0] == "main"
    report = json.loads((Path(fw.out) / "build.json").read_text())
    assert report["target"] == target and report["layout_hash"] == fw.layout_hash
    assert report["config_robots"] == [1, 2, 3]  # straight's parameters are built in
    assert "#define BUSR_CONFIG_ROBOTS 3" in (Path(fw.out) / "gen" / "busr_config.h").read_text()


@pytest.mark.parametrize("numeric", ["f32", "fixed"])
def test_stm32_images_fit_well_inside_the_mcu(root: Path, numeric: str) -> None:
    fw = firmware("stm32f407", numeric, root)
    for name, im in fw.images.items():
        assert im.flash < FLASH_BYTES // 16, name  # under 64 KiB of 1 MiB
        assert im.ram + im.stack_reserved < SRAM_BYTES // 4, name  # under 32 KiB of 128 KiB
        assert im.stack_with_irqs < im.stack_reserved, name  # the reserved stack holds the worst case
    pil = fw.images["pil"]
    assert "busr_step" in pil.stack_path  # the controller is on the deepest path of the PIL image
    assert "fw" in fw.images and "busr_rx_frame" in " ".join(fw.images["fw"].stack_path)
    assert "busr_step" in fw.images["onboard"].stack_path  # the on-board controller image


def test_the_report_prints_flash_ram_and_stack(root: Path) -> None:
    text = firmware("stm32f407", "f32", root).report()
    assert "flash" in text and "RAM" in text and "deepest stack" in text and "% of 1 MiB" in text


def test_jetson_has_no_fixed_point(root: Path) -> None:
    with pytest.raises(ConfigError, match="^numeric: "):
        build_firmware(TARGETS["jetson"], make_backend("fixed"), root / "bad")


def test_a_missing_toolchain_names_the_packages(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setattr(toolchain.shutil, "which", lambda cmd: None)
    with pytest.raises(toolchain.ToolchainMissingError) as e:
        build_firmware(*resolve("stm32f407", "f32"), tmp_path)
    assert "apt-get install" in str(e.value)
    assert {"gcc-arm-none-eabi", "binutils-arm-none-eabi"} <= set(e.value.packages)
    with pytest.raises(toolchain.ToolchainMissingError, match="qemu-user"):
        toolchain.require("jetson")


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="busr")
    cli.register(parser.add_subparsers(dest="command", required=True))
    return parser.parse_args(argv)


def test_cli_build_prints_the_report_and_writes_json(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    need_toolchain("stm32f407")
    out, js = tmp_path / "fw", tmp_path / "fw.json"
    args = _parse(["firmware", "build", "--target", "stm32f407", "--numeric", "f32", "--out", str(out)])
    args.json = str(js)
    assert args.handler(args) == 0
    text = capsys.readouterr().out
    assert "flash" in text and "deepest stack" in text
    assert json.loads(js.read_text())["images"]["pil"]["flash"] > 0


def test_cli_without_toolchain_exits_3_naming_packages(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    monkeypatch.setattr(toolchain.shutil, "which", lambda cmd: None)
    args = _parse(["firmware", "build", "--target", "jetson", "--numeric", "f64", "--out", str(tmp_path)])
    assert args.handler(args) == cli.EXIT_ENVIRONMENT
    assert "gcc-arm-linux-gnueabihf" in capsys.readouterr().err


def test_deployment_images_authenticate_by_default_and_plain_is_explicit(tmp_path: Path, capsys) -> None:
    need_toolchain("stm32f407")
    from busr.cli.dispatch import main
    from busr.protocol.keys import load_keys

    keys = tmp_path / "fleet.keys"
    assert main(["keys", "new", "--robot", "3", "--out", str(keys)]) == 0
    fw = build_firmware(*resolve("stm32f407", "f32"), tmp_path / "auth", robot_id=3, key_file=keys)
    assert fw.authenticated and fw.robot_id == 3 and fw.key_file == str(keys)
    key = load_keys(str(keys))[3]
    assert key in fw.image("fw").read_bytes()  # built in (its C source is not kept: test_firmware_key_files)
    assert key.hex() not in fw.report() and key.hex() not in (Path(fw.out) / "build.json").read_text()
    assert "busr_secoc_mac" in " ".join(fw.images["fw"].stack_path)  # the MAC check is on the deepest path
    default = build_firmware(*resolve("stm32f407", "f32"), tmp_path / "default")
    assert default.authenticated and Path(default.key_file) == tmp_path / "robot-1.keys"
    plain = build_firmware(*resolve("stm32f407", "f32"), tmp_path / "plain", plain=True)
    assert not plain.authenticated and "plain E2E" in plain.report()
    assert plain.images["fw"].flash < fw.images["fw"].flash
    with pytest.raises(ConfigError, match="^key: "):
        build_firmware(*resolve("stm32f407", "f32"), tmp_path / "both", key_file=keys, plain=True)


def _defined(fw, image: str) -> set[str]:
    nm = toolchain.require(fw.target).size.replace("-size", "-nm")
    out = subprocess.run(
        [nm, "--defined-only", str(fw.image(image))], capture_output=True, text=True, check=True
    )
    return {line.split()[-1] for line in out.stdout.splitlines() if line.strip()}


def test_bench_weak_nonce_is_an_explicit_build_option(root: Path, tmp_path: Path, capsys) -> None:
    default = firmware("stm32f407", "f32", root)
    bench = firmware("stm32f407", "f32", root, bench=True)
    assert not default.bench_weak_nonce and bench.bench_weak_nonce and bench.authenticated
    assert "bench build" in bench.report() and "bench build" not in default.report()
    assert json.loads((Path(bench.out) / "build.json").read_text())["bench_weak_nonce"] is True
    # only the bench build links the RNG-less variation into the command node; both keep the boot count
    assert "rng_weak_seed" in _defined(bench, "fw") and "rng_weak_seed" not in _defined(default, "fw")
    assert "bootlog_next" in _defined(default, "fw") and "can_rx_isr_estop" in _defined(default, "fw")
    with pytest.raises(ConfigError, match="^bench-weak-nonce: "):
        build_firmware(*resolve("stm32f407", "f32"), tmp_path / "x", plain=True, bench_weak_nonce=True)
    with pytest.raises(SystemExit):
        _parse(["firmware", "build", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--bench-weak-nonce" in text and "for emulators and benches only" in text
