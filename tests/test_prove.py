"""``busr prove``: EVA finds no run-time error in the generated controller C, and finds the one a
broken numeric op puts there (a proof that cannot fail proves nothing)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from busr.numeric.backends import make_backend
from busr.scenario.parse import load_config
from busr.scenario.robot_params import robot_params
from codegen.eva import parse_log
from codegen.generator import TEMPLATE_DIR
from codegen.harness import controller_harness

ROOT = Path(__file__).resolve().parent.parent
STRAIGHT = ROOT / "busr" / "scenarios" / "straight.toml"


def busr(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "busr", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT), **(env or {})},
    )


def prove(out: Path, *extra: str, target: str = "stm32f407", numeric: str = "fixed", robot: str = "1"):
    return busr(
        "prove",
        "--target",
        target,
        "--numeric",
        numeric,
        "--config",
        str(STRAIGHT),
        "--robot",
        robot,
        "--out",
        str(out),
        "--json",
        str(out.with_suffix(".json")),
        *extra,
    )


@pytest.fixture
def frama_c(require_tool: Callable[[str, str], str]) -> str:
    return require_tool("frama-c", "frama-c-base")


def test_fixed_point_every_robot_proven(frama_c: str, tmp_path: Path) -> None:
    """The shipped STM32F407 fixed-point build: 0 alarms from any state, any input, every robot."""
    done = prove(tmp_path / "p", robot="all")
    assert done.returncode == 0, done.stdout + done.stderr
    data = json.loads((tmp_path / "p.json").read_text())
    assert data["alarms"] == 0 and data["invariant"] is True
    assert [r["robot"] for r in data["robots"]] == [1, 2, 3]
    assert set(data["files"]) >= {"busr_controller.c", "busr_numeric.h", "busr_trig.c"}
    assert all(n == 0 for n in data["files"].values())
    assert data["seconds"] > 0
    # the user's rerun: the script, the harnesses and the logs beside the results
    for name in ("prove.sh", "harness_robot1.c", "eva_robot3.log", "results.json"):
        assert (tmp_path / "p" / name).is_file()
    assert "frama-c -machdep x86_32" in (tmp_path / "p" / "prove.sh").read_text()


def _broken_templates(tmp_path: Path, template: str, old: str, new: str) -> Path:
    folder = tmp_path / "templates"
    folder.mkdir()
    text = (TEMPLATE_DIR / template).read_text()
    assert old in text
    (folder / template).write_text(text.replace(old, new, 1))
    return folder


SERVO_FIELD = "{{ f.ctype }} {{ f.name }}{{ f.dims | dims(max_neighbours if numbers else none) }};"

BREAKAGES = {
    # template, its text, the broken text, the file and line text the alarm must name, its kind
    "add that no longer saturates": (
        "busr_numeric.h.j2",
        "static inline busr_real busr_add(busr_real a, busr_real b) { return busr_sat((int64_t)a + b); }",
        "static inline busr_real busr_add(busr_real a, busr_real b) { return a + b; }",
        ("busr_numeric.h", "busr_real busr_add(busr_real a, busr_real b)"),
        "signed overflow",
    ),
    "divide without its guard": (
        "busr_numeric.h.j2",
        "    if (b > 0) {\n        return busr_sat((int64_t)a * BUSR_FIXED_ONE / b);\n    }\n",
        "    return busr_sat((int64_t)a * BUSR_FIXED_ONE / b);\n",
        ("busr_numeric.h", "return busr_sat((int64_t)a * BUSR_FIXED_ONE / b);"),
        "division by zero",
    ),
    "state array one slot short": (
        "_macros.j2",
        SERVO_FIELD,
        SERVO_FIELD.replace(
            "{{ f.dims | dims(max_neighbours if numbers else none) }}",
            '{% if s.name == "busr_state" and f.name == "servo" %}[3]'
            "{% else %}{{ f.dims | dims(max_neighbours if numbers else none) }}{% endif %}",
        ),
        ("busr_controller.c", "s->servo[3] = "),
        "out of bounds",
    ),
}


@pytest.mark.parametrize("breakage", sorted(BREAKAGES))
def test_a_broken_op_fails_the_proof_naming_its_line(frama_c: str, tmp_path: Path, breakage: str) -> None:
    template, old, new, (file, line_text), kind = BREAKAGES[breakage]
    templates = _broken_templates(tmp_path, template, old, new)
    done = prove(tmp_path / "p", "--templates", str(templates))
    assert done.returncode == 1, done.stdout + done.stderr
    lines = (tmp_path / "p" / file).read_text().splitlines()
    named = [f"{file}:{i}" for i, t in enumerate(lines, 1) if line_text in t]
    assert any(n in done.stdout for n in named), (named, done.stdout)
    assert kind in done.stdout
    data = json.loads((tmp_path / "p.json").read_text())
    assert data["alarms"] >= 1 and data["invariant"] is False
    assert data["files"][file] >= 1


def test_without_frama_c_says_what_to_install(tmp_path: Path) -> None:
    bare = tmp_path / "bin"
    bare.mkdir()
    (bare / "python3").symlink_to(sys.executable)
    done = busr(
        "prove",
        "--target",
        "stm32f407",
        "--numeric",
        "fixed",
        "--out",
        str(tmp_path / "p"),
        env={"PATH": str(bare)},
    )
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert lines[-1] == "busr: error: frama-c not found: install it with apt-get install frama-c-base"
    assert not (tmp_path / "p").exists()


def test_harness_covers_every_input_field() -> None:
    """Every busr_inputs field has an input class, and case 0 takes each checked field over its
    whole accepted range (the classes together cover every input)."""
    b = make_backend("f32")
    cfg = load_config(STRAIGHT)
    p = robot_params(cfg, b, 0, "adrc", "limited")
    text = controller_harness(b, p, "busr_config_robot1", cfg.max_neighbours)
    case0 = text[text.index("static void case_0(void)") : text.index("static void case_1(void)")]
    assert "in.pos[2] = Frama_C_float_interval(-0x1.f4p+9f, 0x1.f4p+9f);" in case0
    assert "in.neighbour_valid[0] = Frama_C_interval(0, 1);" in case0
    assert "NaN or above pos_limit" in text and "in.yaw = nan_or_above(0x1.000002p+2f);" in text


def test_parse_log_counts_alarms_and_needs_the_end() -> None:
    log = (
        "[eva:alarm] fixed/busr_numeric.h:88: Warning: \n"
        "  signed overflow. assert a + b <= 2147483647;\n"
        "  stack: busr_add_3 :: fixed/busr_trig.c:40 <-\n"
        "         busr_sincos :: fixed/busr_controller.c:1\n"
        "[eva:alarm] harness_robot1.c:48: Warning: assertion 'invariant' got status unknown.\n"
        "[eva:final-states] Values at end of function main:\n  __retres ∈ {0}\n"
    )
    alarms, ended = parse_log(log)
    assert ended
    assert [(a.file, a.line, a.via) for a in alarms] == [
        ("busr_numeric.h", 88, "busr_trig.c:40"),
        ("harness_robot1.c", 48, ""),
    ]
    assert alarms[0].message.startswith("signed overflow")
    _, ended = parse_log(log.replace("__retres ∈ {0}", "NON TERMINATING FUNCTION"))
    assert not ended


def test_protocol_every_frame_proven(frama_c: str, tmp_path: Path) -> None:
    """The protocol C: the receiver from any state in its invariant for any frame (plain and
    authenticated), every codec function, the deframer for any byte sequence, CMAC: 0 alarms."""
    out = tmp_path / "p"
    done = busr("prove", "--protocol", "--out", str(out), "--json", str(tmp_path / "p.json"))
    assert done.returncode == 0, done.stdout + done.stderr
    data = json.loads((tmp_path / "p.json").read_text())
    assert data["alarms"] == 0 and data["invariant"] is True
    assert set(data["files"]) == {
        "busr_cmac.c",
        "busr_protocol.c",
        "busr_rx.c",
        "busr_serial.c",
        "busr_protocol.h",
    }
    harness = (out / "harness_protocol.c").read_text()
    assert "receiver(NULL);" in harness and "receiver(&key);" in harness
    assert "rx_invariant: st->slot_nthr[i] <= BUSR_RX_CANDIDATES" in harness


@pytest.mark.parametrize(
    ("target", "numeric"), [("stm32f407", "f32"), ("jetson", "f64"), ("jetson-aarch64", "f32")]
)
def test_float_build_proven(frama_c: str, tmp_path: Path, target: str, numeric: str) -> None:
    """Each shipped float build, robot 1: 0 alarms, every output finite and the state invariant
    (every real field finite, |x| <= 10^6) proven for accepted inputs (the hypot, atan2 and polar
    ratios bounded by 1, the TD and LESO states saturated at the bound) and for refused ones."""
    out = tmp_path / "p"
    done = prove(out, target=target, numeric=numeric)
    assert done.returncode == 0, done.stdout + done.stderr
    data = json.loads((tmp_path / "p.json").read_text())
    assert data["alarms"] == 0 and data["invariant"] is True
    assert data["robots"][0]["alarm_list"] == []
    assert all(n == 0 for n in data["files"].values())
    for log in ("eva_robot1_accepted.log", "eva_robot1_refused.log"):
        text = (out / log).read_text()
        assert "0 alarms generated" in text and " 0 unknown" in text and " 0 invalid" in text, log
