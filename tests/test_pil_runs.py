"""PIL: the firmware on emulated targets (QEMU netduinoplus2 Cortex-M4F, qemu-arm Cortex-A15)
against the Python reference, bit for bit, closed loop.

CI runs the first STEPS steps of straight on the STM32 builds (the whole scenario takes about
20 s per build there, and `busr pil` runs it whole) and the whole scenario on the Jetson build."""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np
import pytest
from pil_support import firmware

from busr.scenario_files import load_scenario, scenario_path
from pil.link import LinkError, encode_frame
from pil.runner import run_pil, target_link

STEPS = 500  # 10 s of the scenario: the transient with the largest values and the settling

# The one place the contracting flag appears: GCC fuses a*b+c into vfma on both ARM targets
# (x86-64 without -mfma has no FMA, so host SIL cannot see this).  The generated sources pin
# fp-contract=off themselves, so the flag changes nothing; with that pragma removed, PIL must
# report the change.
FMA_CONTRACTION = "-ffp-contract=fast"
CONTRACT_PRAGMA = '#pragma GCC optimize ("fp-contract=off")\n'


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("pil")


@pytest.mark.parametrize(
    "target, numeric, steps",
    [
        ("stm32f407", "f32", STEPS),
        ("stm32f407", "fixed", STEPS),
        ("jetson", "f64", None),
        ("jetson", "f32", STEPS),
    ],
)
def test_straight_is_bit_exact_on_the_emulated_target(
    root: Path, target: str, numeric: str, steps: int | None
) -> None:
    cfg = load_scenario("straight")
    fw = firmware(target, numeric, root)
    r = run_pil(cfg, target, fw.numeric, build=fw, max_steps=steps)
    assert r.mismatches == 0, r.first_mismatch.describe()
    assert r.steps == (steps or cfg.steps)
    assert r.values_compared == r.steps * cfg.n * (19 + 17)
    assert r.call == f"pil-{target}"


@pytest.mark.parametrize("target, numeric", [("stm32f407", "f32"), ("jetson", "f64")])
def test_forced_fma_contraction_changes_nothing(root: Path, target: str, numeric: str) -> None:
    fw = firmware(target, numeric, root, extra=(FMA_CONTRACTION,))
    r = run_pil(load_scenario("straight"), target, numeric, build=fw, max_steps=100)
    assert r.mismatches == 0 and r.values_compared == 100 * 3 * (19 + 17)


@pytest.mark.parametrize("target, numeric", [("stm32f407", "f32"), ("jetson", "f64")])
def test_fma_contraction_without_the_pragma_is_caught_by_pil(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, target: str, numeric: str
) -> None:
    import pil.build

    generate = pil.build.generate

    def without_pragma(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        code = generate(*args, **kwargs)
        assert all(CONTRACT_PRAGMA in t for n, t in code.files.items() if n.endswith(".c"))
        code.files = {n: t.replace(CONTRACT_PRAGMA, "") for n, t in code.files.items()}
        return code

    monkeypatch.setattr(pil.build, "generate", without_pragma)
    fw = pil.build.build_firmware(
        target, numeric, tmp_path, scenario_path("straight"), extra_cflags=(FMA_CONTRACTION,)
    )
    r = run_pil(load_scenario("straight"), target, numeric, build=fw, max_steps=20, keep_going=True)
    m = r.first_mismatch
    assert r.mismatches > 0 and m is not None, "FMA contraction went unnoticed"
    assert m.step == 0 and m.c_bits != m.python_bits
    assert r.steps == 20  # --keep-going counts through to the end


def test_stm32_boots_with_the_fpu_on_and_frames_survive_any_payload(root: Path) -> None:
    fw = firmware("stm32f407", "f32", root)
    with target_link(fw, Path(fw.out) / "link-test.log") as link:
        assert link.hello[13:] == b"stm32f407"
        a, b = np.float32(2.0), np.float32(3.0)
        reply = link.request(b"F" + struct.pack("<ff", a, b))
        q, fma_free, cpacr = struct.unpack("<ffI", reply[1:13])
        assert cpacr & (0xF << 20) == 0xF << 20  # CP10/CP11 full access, set before main
        assert q == np.sqrt(a) / b and fma_free == a * b + a
        rng = np.random.default_rng(1)
        for n in (0, 1, 253, 254, 255, 600):
            payload = bytes(rng.integers(0, 3, n, dtype=np.uint8))  # many zero bytes
            assert link.request(b"E" + payload) == b"e" + payload
        link.stream.send(b"\x00" + encode_frame(b"E123")[:-3] + b"\x77\x00")  # corrupted CRC
        with pytest.raises(LinkError, match="bad frame"):
            link.reply(b"E")
        with pytest.raises(LinkError, match="length"):
            link.request(b"P\x00" + bytes(7))
        with pytest.raises(LinkError, match="robot"):
            link.request(b"S" + struct.pack("<IB", 0, 1) + struct.pack("<BH", 5, 4) + bytes(4))
        assert link.request(b"E" + os.urandom(16).replace(b"\x00", b"\x01"))[:1] == b"e"
