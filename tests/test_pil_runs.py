"""PIL: the firmware on emulated targets (QEMU netduinoplus2 Cortex-M4F, qemu-arm Cortex-A15,
qemu-aarch64 for the 64-bit Jetsons) against the Python reference, bit for bit, closed loop.

CI runs the first STEPS steps of straight on the STM32 builds (the whole scenario takes about
20 s per build there, and `busr pil` runs it whole) and the whole scenario on the f64 Jetson
builds."""

from __future__ import annotations

import json
import os
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest
from pil_support import firmware, need_toolchain

from busr.scenario.files import load_scenario, scenario_path
from codegen.config_file import read_config_file
from codegen.targets import TARGETS, resolve
from pil.build import build_firmware
from pil.link import LinkError, encode_frame
from pil.runner import run_pil, target_link

STEPS = 500  # 10 s of the scenario: the transient with the largest values and the settling

# GCC fuses a*b+c into vfma / fmadd on every ARM target when allowed (x86-64 without -mfma has
# no FMA, so host SIL could not see it); the generated sources forbid it themselves, so forcing
# it on the command line must change nothing.
FMA_CONTRACTION = "-ffp-contract=fast"
FUSED = ("\tvfma", "\tvfms", "\tvfnm", "\tfmadd", "\tfmsub", "\tfnmadd", "\tfnmsub", "\tfmla", "\tfmls")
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
        ("jetson-aarch64", "f64", None),
        ("jetson-aarch64", "f32", STEPS),
    ],
)
def test_straight_is_bit_exact_on_the_emulated_target(
    root: Path, target: str, numeric: str, steps: int | None
) -> None:
    cfg = load_scenario("straight")
    fw = firmware(target, numeric, root)
    r = run_pil(cfg, *resolve(target, fw.numeric), fw, max_steps=steps)
    assert r.mismatches == 0, r.first_mismatch.describe()
    assert r.steps == (steps or cfg.steps)
    assert r.values_compared == r.steps * cfg.n * (23 + 17)
    assert r.call == f"pil-{target}"


@pytest.mark.parametrize(
    "target, numeric", [("stm32f407", "f32"), ("jetson", "f64"), ("jetson-aarch64", "f64")]
)
def test_forced_fma_contraction_changes_nothing(root: Path, target: str, numeric: str) -> None:
    fw = firmware(target, numeric, root, extra=(FMA_CONTRACTION,))
    objdump = TARGETS[target].compiler.replace("gcc", "objdump")
    controller = json.loads((Path(fw.out) / "gen" / "manifest.json").read_text())["files"]
    for name in sorted(n for n in controller if n.endswith(".c")):  # the generated controller
        o = Path(fw.out) / "obj" / f"{Path(name).stem}.o"
        dis = subprocess.run([objdump, "-d", str(o)], capture_output=True, text=True, check=True).stdout
        assert not [ln for ln in dis.splitlines() if any(op in ln for op in FUSED)], o.name
    r = run_pil(load_scenario("straight"), *resolve(target, numeric), fw, max_steps=STEPS)
    assert r.mismatches == 0, r.first_mismatch.describe()


@pytest.mark.parametrize("target, numeric", [("stm32f407", "f32"), ("jetson", "f64")])
def test_fma_contraction_without_the_pragma_is_caught_by_pil(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, target: str, numeric: str
) -> None:
    import pil.build
    import pil.project

    generate = pil.project.generate_for

    def without_pragma(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        code = generate(*args, **kwargs)
        computing = [t for n, t in code.files.items() if n.endswith(".c") and n != "busr_config.c"]
        assert computing and all(CONTRACT_PRAGMA in t for t in computing)
        code.files = {n: t.replace(CONTRACT_PRAGMA, "") for n, t in code.files.items()}
        return code

    monkeypatch.setattr(pil.project, "generate_for", without_pragma)
    fw = pil.build.build_firmware(
        *resolve(target, numeric), tmp_path, read_config_file(scenario_path("straight")),
        extra_cflags=(FMA_CONTRACTION,),
    )  # fmt: skip
    r = run_pil(load_scenario("straight"), *resolve(target, numeric), fw, max_steps=20, keep_going=True)
    m = r.first_mismatch
    assert r.mismatches > 0 and m is not None, "FMA contraction went unnoticed"
    assert m.step == 0 and m.c_bits != m.python_bits


@pytest.mark.parametrize("target, numeric", [("stm32f407", "f32"), ("jetson-aarch64", "f64")])
def test_pil_catches_a_one_ulp_change(tmp_path: Path, target: str, numeric: str) -> None:
    """A constant one ulp off in the firmware (codegen's perturb hook; inv_sqrt2 of eq. 11 only
    enters the achieved force of limited mode): PIL names the field at step 0."""
    need_toolchain(target)
    straight = read_config_file(scenario_path("straight"))
    fw = build_firmware(*resolve(target, numeric), tmp_path, straight, perturb={"inv_sqrt2": 1})
    cfg = load_scenario("straight")
    r = run_pil(cfg, *resolve(target, numeric), fw, actuators="limited", max_steps=20, keep_going=True)
    m = r.first_mismatch
    assert r.mismatches > 0 and m is not None, "a one-ulp change went unnoticed"
    assert (m.step, m.robot, m.field) == (0, 0, "outputs.achieved[0]") and m.c_bits != m.python_bits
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
