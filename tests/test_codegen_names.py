"""Generated C that reads as if written by hand: one naming rule, names from the reference, whole
docstrings as block comments, ``busr_config.c`` with enum names and decimal values (and its golden
copies)."""

from __future__ import annotations

import importlib
import inspect
import io
import re
import tokenize
from pathlib import Path

import pytest

import busr.control
from busr.numeric.backends import make_backend
from busr.scenario.files import scenario_path
from codegen.generator import generate

GOLDEN = Path(__file__).parent / "golden"
BUILDS = [("stm32f407", "f32"), ("stm32f407", "fixed"), ("jetson", "f64")]
DECL = re.compile(
    r"^\s*(?:const\s+)?(?:busr_real|int32_t|int|busr_\w+)\s+(\w+)\s*(?:\[[^\]]*\])*\s*(?:=|;)", re.M
)
FUNC = re.compile(
    r"(/\*(?:(?!\*/).)*\*/)\n(?:static\s+)?[\w\s\*]+?\b(busr_\w+)\(([^)]*)\)\n\{\n(.*?)\n\}\n", re.S
)
SUFFIX = re.compile(r"(_next(_\d+)?|_\d+|_out)$")


@pytest.fixture(scope="module")
def builds() -> dict[tuple[str, str], dict[str, str]]:
    path = scenario_path("straight")
    return {(t, n): generate(t, n, path, robots="1").all_files() for t, n in BUILDS}


def _reference_names(module: str) -> set[str]:
    """Every identifier of the reference module ``busr/control/<module>.py``."""
    text = (Path(busr.control.__file__).parent / f"{module}.py").read_text(encoding="utf-8")
    return {t.string for t in tokenize.generate_tokens(io.StringIO(text).readline) if t.type == tokenize.NAME}


def _functions(files: dict[str, str]):
    for name, text in sorted(files.items()):
        if name.endswith(".c") and name != "busr_config.c":
            for m in FUNC.finditer(text):
                yield name, m.group(1), m.group(2), m.group(3), m.group(4)


def _comment_text(text: str) -> str:
    """``text`` with the C comment marks (``/*``, `` * ``, ``*/``) taken off every line."""
    return " ".join(re.sub(r"^\s*/?\*+/?|\*/$", "", ln.rstrip()) for ln in text.splitlines())


def _base(name: str) -> str:
    while SUFFIX.search(name):
        name = SUFFIX.sub("", name)
    return name


@pytest.mark.parametrize("build", BUILDS, ids=[f"{t}-{n}" for t, n in BUILDS])
def test_every_name_is_declared_once_and_comes_from_the_reference(builds, build) -> None:
    seen = 0
    for file, _, fn, params, body in _functions(builds[build]):
        reference = _reference_names(file[len("busr_") : -2])
        declared = [m.group(1) for m in DECL.finditer(body)]
        params_names = re.findall(r"(\w+)\s*(?:\[[^\]]*\])*\s*(?:,|$)", params)
        twice = sorted({n for n in declared if declared.count(n) > 1} | (set(declared) & set(params_names)))
        assert not twice, f"{file}:{fn} declares {twice} more than once"
        for n in declared:
            seen += 1
            assert not re.fullmatch(r"t\d+|m|tmp|result|arg|out", n), f"{file}:{fn}: name {n} means nothing"
            assert _base(n) in reference, f"{file}:{fn}: {n} is no name of busr/control/{file[5:-2]}.py"
            assert not re.search(r"_\d+_next|_next_1$|_0$", n), f"{file}:{fn}: {n} mixes the suffix rules"
    assert seen > 100


@pytest.mark.parametrize("build", BUILDS, ids=[f"{t}-{n}" for t, n in BUILDS])
def test_every_block_comment_holds_its_whole_docstring(builds, build) -> None:
    checked = 0
    for file, comment, fn, _, _ in _functions(builds[build]):
        module = importlib.import_module(f"busr.control.{file[len('busr_') : -2]}")
        py = getattr(module, fn[len("busr_") :], None) or getattr(module, "_" + fn[len("busr_") :])
        doc = " ".join((inspect.getdoc(py) or "").replace("*/", "* /").split())
        text = _comment_text(comment)
        assert " ".join(text.split()) == doc, f"{file}:{fn}: the comment is not the whole docstring"
        checked += 1
    assert checked >= 20


@pytest.mark.parametrize("build", BUILDS, ids=[f"{t}-{n}" for t, n in BUILDS])
def test_config_shows_enum_names_and_decimal_values(builds, build) -> None:
    text = builds[build]["busr_config.c"]
    assert ".controller = BUSR_CONTROLLER_ADRC," in text
    assert ".message = BUSR_MESSAGE_POSITION," in text
    b = make_backend(build[1])
    literal = r"\(?(-?)(0x[0-9a-f.]+p[+-]\d+)f?\)?|\(?(-?)INT32_C\((\d+)\)\)?"
    found = list(re.finditer(rf"(?:{literal})( /\* (-?[0-9.e+-]+)(?: in q\d+)? \*/)?", text))
    assert len(found) > 40
    for m in found:
        assert m.group(5), f"literal {m.group(0)} has no decimal comment"
        raw = int(m.group(4)) * (-1 if m.group(3) else 1) if m.group(4) else None
        value = float.fromhex(m.group(2)) * (-1 if m.group(1) else 1) if m.group(2) else None
        want = b.const(float(m.group(6)))
        if raw is not None:
            assert int(want) == raw, m.group(0)
        else:
            assert b.to_float(want) == value, m.group(0)


@pytest.mark.parametrize("build", BUILDS, ids=[f"{t}-{n}" for t, n in BUILDS])
def test_config_matches_the_golden_copies(builds, build, update_golden) -> None:
    folder = GOLDEN / f"config-{build[0]}-{build[1]}"
    names = ("busr_config.c", "busr_config.h")
    if update_golden:
        folder.mkdir(parents=True, exist_ok=True)
        for name in names:
            (folder / name).write_bytes(builds[build][name].encode("utf-8"))
    for name in names:
        assert (folder / name).read_bytes() == builds[build][name].encode("utf-8"), (
            f"{folder.name}/{name} differs from the generator's output: review, then pytest --update-golden"
        )


@pytest.mark.parametrize("build", BUILDS, ids=[f"{t}-{n}" for t, n in BUILDS])
def test_the_step_comments_reach_the_c(builds, build) -> None:
    from busr.control import controller

    source = inspect.getsource(controller._checked_step).splitlines()
    notes, run = [], []
    for line in [*source, ""]:
        if line.strip().startswith("#"):
            run.append(line.strip().lstrip("#").strip())
        elif run:
            notes.append(" ".join(run))
            run = []
    assert len(notes) >= 7
    c = " ".join(_comment_text(builds[build]["busr_controller.c"]).split())
    for note in notes:
        assert note in c, f"busr_step lost the comment {note!r}"
