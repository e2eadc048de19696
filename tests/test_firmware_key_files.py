"""``busr firmware build`` with a key: every file of the build folder that holds the key's bytes
(found by searching every file for them, in raw, hex-text, C-literal and Intel HEX form) is mode
0600 even under a permissive umask; no key file and no key source is left in the folder; a fresh
clone's ``--out build/f32`` works (missing parents created) and gives ``.elf``, ``.bin`` and
``.hex`` of every stm32f407 image."""

from __future__ import annotations

import os
import stat
from collections.abc import Iterator
from pathlib import Path

import pytest
from pil_support import need_toolchain

from busr.cli.dispatch import main as busr_main
from busr.protocol.keys import load_keys
from busr.scenario.files import scenario_path

IMAGES = ("busr-pil", "busr-fw", "busr-onboard")


def _intel_hex_data(text: str) -> bytes:
    """The data bytes of an Intel HEX file's data records, in file order (b"" if it is none)."""
    out = bytearray()
    for line in text.splitlines():
        if not line.startswith(":") or len(line) < 11:
            return b""
        record = bytes.fromhex(line[1:])
        if record[3] == 0x00:  # data record: length, address, type, data, checksum
            out += record[4 : 4 + record[0]]
    return bytes(out)


def holds_key(path: Path, key: bytes) -> bool:
    """Does the file hold the key, as bytes, as hex text (either case), as C literals or inside
    Intel HEX records (where a 16-byte key may span two lines)?"""
    data = path.read_bytes()
    text = data.decode("latin-1")
    forms = (key.hex(), key.hex().upper(), ", ".join(f"0x{b:02X}u" for b in key))
    return key in data or any(f in text for f in forms) or key in _intel_hex_data(text)


def files(folder: Path) -> Iterator[Path]:
    return (p for p in sorted(folder.rglob("*")) if p.is_file())


@pytest.fixture
def permissive_umask() -> Iterator[None]:
    old = os.umask(0o022)  # what most shells have: new files readable by everyone
    try:
        yield
    finally:
        os.umask(old)


def _build(argv: list[str], cwd: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(cwd)
    assert busr_main(["-q", "firmware", "build", *argv]) == 0


def test_every_file_holding_the_key_is_0600_and_no_key_copy_stays(
    tmp_path: Path, permissive_umask: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    need_toolchain("stm32f407")
    keys = tmp_path / "fleet.keys"
    assert busr_main(["keys", "new", "--robot", "2", "--out", str(keys)]) == 0
    key = load_keys(str(keys)).for_robot(2)
    out = tmp_path / "build" / "f32"  # its parent does not exist yet: created
    _build(
        ["--target", "stm32f407", "--numeric", "f32", "--config", str(scenario_path("straight")),
         "--robot", "2", "--key", str(keys), "--out", "build/f32"],
        tmp_path, monkeypatch,
    )  # fmt: skip
    keyed = [p for p in files(out) if holds_key(p, key)]
    # the search finds the key where it must be (so the test can fail), and nowhere in the PIL image
    assert {p.name for p in keyed} == {f"{n}{ext}" for n in IMAGES[1:] for ext in (".elf", ".bin", ".hex")}
    for p in keyed:
        mode = stat.S_IMODE(p.stat().st_mode)
        assert mode == 0o600, f"{p.relative_to(out)} holds the key, mode {mode:o}"
    left = [p.relative_to(out) for p in files(out) if p.suffix == ".keys" or p.name.startswith("busr_key")]
    assert left == [], left
    assert not [p for p in out.rglob("*") if p.name.startswith(".busr-key-")]  # the private folder went


def test_without_key_the_new_key_file_lies_beside_the_build_folder(
    tmp_path: Path, permissive_umask: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    need_toolchain("stm32f407")
    _build(["--target", "stm32f407", "--numeric", "f32", "--out", "build/f32"], tmp_path, monkeypatch)
    out = tmp_path / "build" / "f32"
    key_file = tmp_path / "build" / "robot-1.keys"
    assert stat.S_IMODE(key_file.stat().st_mode) == 0o600
    key = load_keys(str(key_file)).for_robot(1)
    for name in IMAGES:
        for ext in (".elf", ".bin", ".hex"):
            assert (out / f"{name}{ext}").is_file(), name + ext
    keyed = [p for p in files(out) if holds_key(p, key)]
    assert (out / "busr-fw.elf") in keyed
    assert all(stat.S_IMODE(p.stat().st_mode) == 0o600 for p in keyed), keyed
    assert not [p for p in files(out) if p.suffix == ".keys" or p.name.startswith("busr_key")]
    # the raw image is the flash from 0x08000000: the ELF's flash size, and the hex starts there
    assert (out / "busr-fw.hex").read_text().splitlines()[0] == ":020000040800F2"
    # a second build of the same robot into another folder uses the same key file
    _build(["--target", "stm32f407", "--numeric", "fixed", "--out", "build/fixed"], tmp_path, monkeypatch)
    assert holds_key(tmp_path / "build" / "fixed" / "busr-fw.elf", key)


def test_a_jetson_build_with_a_key_writes_its_program_owner_only(
    tmp_path: Path, permissive_umask: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    need_toolchain("jetson-aarch64")
    keys = tmp_path / "fleet.keys"
    assert busr_main(["keys", "new", "--robot", "1", "--out", str(keys)]) == 0
    key = load_keys(str(keys)).for_robot(1)
    _build(
        ["--target", "jetson-aarch64", "--numeric", "f64", "--key", str(keys), "--out", "out/j"],
        tmp_path, monkeypatch,
    )  # fmt: skip
    out = tmp_path / "out" / "j"
    keyed = [p for p in files(out) if holds_key(p, key)]
    assert [p.name for p in keyed] == ["busr-jetson"]
    assert stat.S_IMODE(keyed[0].stat().st_mode) == 0o700  # the owner runs it; nobody else reads it


def test_the_help_says_the_keyed_outputs_are_0600(capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit):
        busr_main(["firmware", "build", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "mode 0600" in text and "not kept" in text and "No key file is written into --out" in text
