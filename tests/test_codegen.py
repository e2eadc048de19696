"""The generator: deterministic, golden copies, warning-free builds, exact literals, the CLI."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from busr.cli.dispatch import main
from busr.numeric.backends import make_backend
from busr.numeric.constants import constants
from busr.scenario.files import scenario_path, shipped_scenarios
from codegen.generator import MANIFEST, generate
from codegen.targets import COMMON_FLAGS, PAIRS, TARGETS, WARNING_FLAGS

GOLDEN = Path(__file__).parent / "golden"
PAIR_IDS = [f"{t}-{n}" for t, n in PAIRS]
CORTEX_M4F = ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard")


@pytest.fixture(scope="module")
def generated() -> dict[tuple[str, str], dict[str, str]]:
    return {pair: generate(*pair).all_files() for pair in PAIRS}


@pytest.mark.parametrize("pair", PAIRS, ids=PAIR_IDS)
def test_generated_sources_match_the_golden_copies(pair, generated, update_golden) -> None:
    files = generated[pair]
    folder = GOLDEN / f"{pair[0]}-{pair[1]}"
    if update_golden:
        folder.mkdir(parents=True, exist_ok=True)
        for stale in set(p.name for p in folder.iterdir()) - set(files):
            (folder / stale).unlink()
        for name, text in files.items():
            (folder / name).write_bytes(text.encode("utf-8"))
    assert folder.is_dir(), f"no golden copy for {pair}: run pytest --update-golden"
    assert sorted(p.name for p in folder.iterdir()) == sorted(files)
    for name, text in files.items():
        assert (folder / name).read_bytes() == text.encode("utf-8"), (
            f"{folder.name}/{name} differs from the generator's output: review, then pytest --update-golden"
        )


def test_generation_is_deterministic_across_processes(tmp_path: Path, generated) -> None:
    """A fresh interpreter with another hash seed writes byte-identical files."""
    env = {**os.environ, "PYTHONHASHSEED": "12345"}
    for target, numeric in (("host", "fixed"), ("stm32f407", "f32")):
        out = tmp_path / f"{target}-{numeric}"
        cmd = [
            sys.executable,
            "-m",
            "busr.cli",
            "codegen",
            "--target",
            target,
            "--numeric",
            numeric,
            "--out",
            str(out),
        ]
        subprocess.run(cmd, check=True, env=env, capture_output=True)
        files = generated[(target, numeric)]
        assert sorted(p.name for p in out.iterdir()) == sorted(files)
        for name, text in files.items():
            assert (out / name).read_text(encoding="utf-8") == text


def _compile_all(compiler: str, flags: tuple[str, ...], files: dict[str, str], folder: Path) -> None:
    folder.mkdir(parents=True)
    for name, text in files.items():
        (folder / name).write_text(text, encoding="utf-8")
    for name in sorted(n for n in files if n.endswith(".c")):
        cmd = [compiler, *flags, "-c", str(folder / name), "-o", str(folder / (name + ".o"))]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        assert proc.returncode == 0 and not proc.stderr, f"{' '.join(cmd)}\n{proc.stderr}"


@pytest.mark.parametrize("pair", PAIRS, ids=PAIR_IDS)
def test_compiles_warning_free_with_host_gcc(pair, generated, tmp_path, require_tool) -> None:
    gcc = require_tool("gcc", "gcc")
    _compile_all(gcc, (*COMMON_FLAGS, *WARNING_FLAGS), generated[pair], tmp_path / "src")


@pytest.mark.parametrize("pair", PAIRS, ids=PAIR_IDS)
def test_compiles_warning_free_for_cortex_m4f(pair, generated, tmp_path, require_tool) -> None:
    gcc = require_tool("arm-none-eabi-gcc", "gcc-arm-none-eabi libnewlib-arm-none-eabi")
    _compile_all(gcc, (*CORTEX_M4F, *COMMON_FLAGS, *WARNING_FLAGS), generated[pair], tmp_path / "src")


@pytest.mark.parametrize("pair", [p for p in PAIRS if p[0] != "host"], ids=lambda p: f"{p[0]}-{p[1]}")
def test_compiles_warning_free_with_the_target_compiler(pair, generated, tmp_path, require_tool) -> None:
    t = TARGETS[pair[0]]
    gcc = require_tool(t.compiler, " ".join(t.apt_packages))
    _compile_all(gcc, t.flags, generated[pair], tmp_path / "src")


def _code_without_comments(text: str) -> str:
    """C text without comments and string literals."""
    return re.sub(r'"(?:[^"\\\n]|\\.)*"', '""', re.sub(r"/\*.*?\*/", " ", text, flags=re.S))


FORBIDDEN = re.compile(
    r"\b(malloc|calloc|realloc|free|sinf?|cosf?|tanf?|atan2f?|atanf?|expf?|logf?|powf?|hypotf?|printf)\s*\("
)
FLOAT_LITERAL = re.compile(
    r"(?<![\w.])(\d+\.\d*|\.\d+|\d+[eE][-+]?\d+|0[xX][0-9a-fA-F.]+[pP][-+]?\d+)([fFlL]?)"
)


@pytest.mark.parametrize("pair", PAIRS, ids=PAIR_IDS)
def test_no_allocation_no_libm_transcendentals_no_decimal_floats(pair, generated) -> None:
    b = make_backend(pair[1])
    for name, text in generated[pair].items():
        if not (name.endswith(".c") or name.endswith(".h")):
            continue
        code = _code_without_comments(text)
        assert not FORBIDDEN.search(code), f"{name}: {FORBIDDEN.search(code).group(0)}"
        for m in FLOAT_LITERAL.finditer(code):
            literal, suffix = m.groups()
            assert literal.lower().startswith("0x"), f"{name}: decimal float literal {m.group(0)}"
            assert suffix == ("f" if b.name == "f32" else ""), f"{name}: {m.group(0)} in a {b.name} build"
        if b.kind == "fixed":
            assert not FLOAT_LITERAL.search(code), f"{name}: float literal in fixed point"
            assert "double" not in code and "float " not in code, f"{name}: floating type in fixed point"
        # no state outside the structs: file-scope objects would be hidden global state
        for line in code.splitlines():
            assert not re.match(
                r"^(static\s+)?(busr_real|int32_t|double|float|int)\s+\w+\s*(=|;|\[)", line
            ), line


@pytest.mark.parametrize("numeric", ["f64", "f32", "fixed", "q24"])
def test_constant_literals_are_exact(numeric: str) -> None:
    b = make_backend(numeric)
    text = generate("host", numeric).files["busr_constants.h"]
    found = dict(re.findall(r"#define (BUSR_K_\w+) (.+?)  /\*", text))
    for name, v in constants(b).items():
        values = v if isinstance(v, tuple) else (v,)
        macros = (
            [f"BUSR_K_{name.upper()}_{i}" for i in range(len(v))]
            if isinstance(v, tuple)
            else [f"BUSR_K_{name.upper()}"]
        )
        for macro, value in zip(macros, values, strict=True):
            literal = found[macro]
            if b.kind == "fixed":
                raw = {"INT32_MAX": 2**31 - 1, "INT32_MIN": -(2**31)}.get(literal)
                if raw is None:
                    m = re.fullmatch(r"\((-)INT32_C\((\d+)\)\)|INT32_C\((\d+)\)", literal)
                    assert m, literal
                    raw = -int(m.group(2)) if m.group(1) else int(m.group(3))
                assert raw == value, macro
            else:
                parsed = float.fromhex(literal.strip("()").rstrip("f"))
                assert b.bits(b.const(parsed)) == b.bits(value) and parsed == b.to_float(value), macro


def test_perturbing_a_constant_changes_exactly_that_literal() -> None:
    def defines(code) -> set[str]:
        return {x for x in code.files["busr_constants.h"].splitlines() if x.startswith("#define")}

    plain = defines(generate("host", "f32"))
    moved = generate("host", "f32", perturb={"inv_sqrt2": 1})
    assert defines(moved) - plain == {
        "#define BUSR_K_INV_SQRT2 0x1.6a09e8p-1f  /* inv_sqrt2 = 0.7071068286895752 */"
    }
    assert len(plain - defines(moved)) == 1
    assert "TEST BUILD" in moved.files["busr_constants.h"]
    assert moved.manifest["inputs"]["perturbed"] == {"inv_sqrt2": 1}
    with pytest.raises(ValueError, match="no constant"):
        generate("host", "f32", perturb={"nope": 1})


def test_cli_writes_sources_and_a_manifest_of_hashes(tmp_path: Path, capsys) -> None:
    out = tmp_path / "gen"
    assert main(["codegen", "--target", "stm32f407", "--numeric", "fixed", "--out", str(out)]) == 0
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["inputs"]["target"] == "stm32f407"
    assert manifest["inputs"]["numeric"] == "q19"
    assert manifest["inputs"]["max_neighbours"] == 8
    assert "-ffp-contract=off" in manifest["compiler"]["flags"]
    import hashlib

    for name, info in manifest["files"].items():
        assert hashlib.sha256((out / name).read_bytes()).hexdigest() == info["sha256"]
    assert "busr.cdef" not in manifest["files"]  # cffi declarations only for the host target
    assert main(["codegen", "--target", "stm32f407", "--numeric", "fixed", "--out", str(out), "--check"]) == 0
    (out / "busr_pid.c").write_text("/* edited */\n")
    assert main(["codegen", "--target", "stm32f407", "--numeric", "fixed", "--out", str(out), "--check"]) == 1
    assert "busr_pid.c" in capsys.readouterr().out


@pytest.mark.parametrize("scenario", shipped_scenarios())
def test_config_sets_the_neighbour_slots(tmp_path: Path, scenario: str) -> None:
    code = generate("host", "f64", scenario_path(scenario))
    assert "#define BUSR_MAX_NEIGHBOURS 1\n" in code.files["busr_types.h"]
    assert code.manifest["inputs"]["config"]["name"] == scenario
    assert (
        generate("host", "f64", scenario_path(scenario), max_neighbours=4).manifest["inputs"][
            "max_neighbours"
        ]
        == 4
    )


@pytest.mark.parametrize(
    "args, field",
    [
        (["--target", "jetson", "--numeric", "fixed"], "numeric:"),
        (["--target", "stm32f407", "--numeric", "f64"], "numeric:"),
        (["--target", "host", "--numeric", "q3"], "numeric:"),
        (["--target", "host", "--numeric", "f64", "--config", "/nonexistent.toml"], "config:"),
        (["--target", "host", "--numeric", "f64", "--max-neighbours", "0"], "max_neighbours:"),
    ],
)
def test_bad_pairs_are_config_errors(tmp_path: Path, capsys, args: list[str], field: str) -> None:
    assert main(["codegen", *args, "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err.startswith(f"busr: error: {field}")


def test_templates_can_be_overridden_and_it_is_stated(tmp_path: Path, capsys) -> None:
    (tmp_path / "busr_batch.c.j2").write_text("/* my own batch loop: {{ num.name }} */\n")
    out = tmp_path / "gen"
    args = [
        "codegen",
        "--target",
        "host",
        "--numeric",
        "f32",
        "--templates",
        str(tmp_path),
        "--out",
        str(out),
    ]
    assert main(args) == 0
    assert (out / "busr_batch.c").read_text() == "/* my own batch loop: f32 */\n"
    assert "busr_batch.c.j2" in capsys.readouterr().err
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["inputs"]["templates"]["busr_batch.c.j2"]["origin"] == "override"
    assert manifest["inputs"]["templates"]["busr_block.c.j2"]["origin"] == "builtin"
