"""The C is generated from the reference: templates hold no equation, a change to a Python
block reaches the C without touching a template, every fixed-point format builds, and the
servo rate limiter (docs/architecture.md's worked example) runs through SIL."""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from busr.numeric.backends import make_backend
from busr.scenario.files import scenario_path
from busr.scenario.parse import parse_config
from busr.sim.simulate import simulate
from codegen.generator import NUMERIC_OPS, TEMPLATE_DIR, generate
from codegen.targets import TARGETS

ROOT = Path(__file__).resolve().parent.parent
OP_NAMES = sorted({re.search(r"(busr_\w+)\(", p).group(1) for p in NUMERIC_OPS})  # type: ignore[union-attr]


def test_only_the_numeric_header_template_spells_backend_ops() -> None:
    offenders = []
    for path in sorted(TEMPLATE_DIR.rglob("*.j2")):
        if path.name == "busr_numeric.h.j2":
            continue
        text = path.read_text(encoding="utf-8")
        offenders += [f"{path.name}: {op}(" for op in OP_NAMES if f"{op}(" in text]
    assert offenders == []


def test_generated_controller_has_one_function_per_block() -> None:
    code = generate("host", "f32")
    c = "".join(text for name, text in code.files.items() if name.endswith(".c"))
    for fn in (
        "busr_sincos",
        "busr_polar",
        "busr_vs_reference",
        "busr_to_rg",
        "busr_desired_velocity",
        "busr_leso",
        "busr_tracking_differentiator",
        "busr_state_error_feedback",
        "busr_pid_axis",
        "busr_thruster_offsets",
        "busr_minimal_base",
        "busr_force_of",
        "busr_allocate",
        "busr_apply_limits",
        "busr_rate_limit",
        "busr_inputs_valid",
        "busr_safe_outputs",
        "busr_step",
        "busr_initial_state",
    ):
        assert re.search(rf"^\w[\w ]* \*?{fn}\(", c, re.M), fn
    # the neighbour slots stay a loop; value-dependent choices are printed as C
    assert "for (int32_t j = 0; j < n; ++j)" in code.files["busr_consensus.c"]
    assert "if (busr_gt(t, BUSR_K_TAN_PI_8))" in code.files["busr_trig.c"]
    assert "Eq. 26, second-order LESO" in code.files["busr_adrc.c"]


def _run(args: list[str], cwd: Path, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600, check=False
    )


@pytest.mark.usefixtures("host_compiler")
def test_a_changed_block_changes_the_c_and_sil_stays_exact(tmp_path: Path) -> None:
    """Reassociate a sum in the LESO of a copy of the project: the generated C follows, SIL
    still finds 0 mismatches, and no template was touched."""
    copy = tmp_path / "project"
    for d in ("busr", "codegen", "sil"):
        shutil.copytree(ROOT / d, copy / d, ignore=shutil.ignore_patterns("__pycache__"))
    adrc = copy / "busr" / "control" / "adrc.py"
    src = adrc.read_text(encoding="utf-8")
    old = "b.add(b.add(z2, b.mul(l1, e)), b.mul(b0, tau))"
    assert old in src
    adrc.write_text(src.replace(old, "b.add(z2, b.add(b.mul(l1, e), b.mul(b0, tau)))"), encoding="utf-8")
    env = {**os.environ, "PYTHONPATH": str(copy), "BUSR_CACHE": str(tmp_path / "cache")}
    codegen = ["-m", "busr.cli", "codegen", "--target", "host", "--numeric", "f32", "--out", "gen"]
    gen = _run(codegen, copy, env)
    assert gen.returncode == 0, gen.stderr
    original = generate("host", "f32").files["busr_adrc.c"]
    changed = (copy / "gen" / "busr_adrc.c").read_text(encoding="utf-8")
    assert changed != original
    assert "busr_add(z2, busr_add(busr_mul(l1, e), busr_mul(b0, tau)))" in changed
    templates = {p.name: p.read_bytes() for p in (copy / "codegen" / "templates").rglob("*.j2")}
    assert templates == {p.name: p.read_bytes() for p in TEMPLATE_DIR.rglob("*.j2")}
    report = tmp_path / "sil.json"
    sil = _run(
        [
            "-m", "busr.cli", "sil", "--scenario", "straight", "--numeric", "f32", "--controller", "adrc",
            "--actuators", "limited", "--steps", "300", "--json", str(report),
        ],
        copy,
        env,
    )  # fmt: skip
    assert sil.returncode == 0, sil.stdout + sil.stderr
    data = json.loads(report.read_text())
    assert data["mismatches"] == 0 and data["values_compared"] > 0


@pytest.mark.parametrize("numeric", ["q4", "q5", "q6", "q12", "q28"])
def test_every_fixed_format_compiles_warning_free(numeric: str, tmp_path: Path, host_compiler: str) -> None:
    code = generate("host", numeric)
    code.write(tmp_path)
    for name in code.sources:
        r = subprocess.run(
            [host_compiler, *TARGETS["host"].flags, "-fsyntax-only", str(tmp_path / name)],
            capture_output=True,
            text=True,
            check=False,
        )
        assert r.returncode == 0, f"{numeric} {name}:\n{r.stderr}"


def _rate_limited_config(rate: float | None) -> str:
    text = scenario_path("straight").read_text(encoding="utf-8")
    if rate is not None:
        assert "[allocation]" not in text
        text += f"\n[allocation]\nservo_rate_deg_s = {rate}\n"
    return text


def _largest_servo_step_deg(rate: float | None) -> float:
    cfg = parse_config(tomllib.loads(_rate_limited_config(rate)), "straight")
    r = simulate(cfg, make_backend("f64"), "adrc", "limited")
    return math.degrees(float(np.max(np.abs(np.diff(r.servo, axis=0)))))


def test_the_servo_rate_limit_bounds_every_step() -> None:
    free = _largest_servo_step_deg(None)
    limited = _largest_servo_step_deg(600.0)  # a real servo: about 60 degrees in 0.1 s
    assert free > 20.0
    assert limited <= 600.0 * 0.02 * (1 + 1e-9)


@pytest.mark.usefixtures("host_compiler")
def test_the_servo_rate_limit_is_bit_exact_in_sil(tmp_path: Path) -> None:
    cfg = tmp_path / "rate.toml"
    cfg.write_text(_rate_limited_config(600.0), encoding="utf-8")
    from busr.cli.dispatch import main

    report = tmp_path / "sil.json"
    argv = ["sil", "--config", str(cfg), "--numeric", "all", "--controller", "adrc", "--actuators", "limited"]
    assert main([*argv, "--steps", "400", "--json", str(report)]) == 0
    assert json.loads(report.read_text())["mismatches"] == 0
