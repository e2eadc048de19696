"""Every subcommand driven with generated bad arguments and files (hypothesis).

Each case takes a command line that would work and breaks exactly one thing: an option's value
(out of range, not a number, NaN, an unknown name), an output path (a missing folder, a folder
where a file is wanted, a file where a folder is wanted, a name too long, ``-`` where stdout
is not possible), an input file (missing, a folder, random bytes, not UTF-8, not TOML, a config
with one bad field, a CAN log with garbage in it), an unknown option or a missing one.  Every
case must end with exit code 2 (1 for a run that diverges), exactly one line on stderr naming
what is wrong, and no traceback.  The commands run in this process (stdout and stderr
captured), so a case costs milliseconds: nothing reaches the work.  The number of generated
cases is printed at the end of the session.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import os
import re
import shutil
import tempfile
import time
import tomllib
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import can
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from busr.cli import ranges as ranges_cli
from busr.cli.dispatch import build_parser, main
from busr.errors import ConfigError
from busr.numeric.backends import make_backend
from busr.protocol.spec import SERVO, THRUST, Message
from busr.scenario.files import scenario_path, shipped_scenarios
from busr.scenario.schema import TABLE2_A1, TABLE2_A2, TABLE2_B
from codegen.targets import resolve
from pil.boards import BOARDS
from pil.toolchain import FIRMWARE_TARGETS

EXAMPLES = {"sim": 200, "bus monitor": 120, "codegen": 80, "bus stream": 80}  # per command; others:
OTHER_EXAMPLES = 50
CONFIG_EXAMPLES = 300  # test_bad_config_field
CASES: Counter[str] = Counter()


class _CaseCount:
    """Prints the number of generated cases in pytest's terminal summary."""

    def pytest_terminal_summary(self, terminalreporter) -> None:  # noqa: ANN001 - pytest's hook
        if CASES:
            per = ", ".join(f"{k} {v}" for k, v in sorted(CASES.items()))
            terminalreporter.write_line(
                f"CLI bad-input property test: {sum(CASES.values())} generated cases ({per})"
            )


@pytest.fixture(scope="module", autouse=True)
def _report_case_count(request: pytest.FixtureRequest) -> None:
    manager = request.config.pluginmanager
    if not manager.has_plugin("busr-cli-case-count"):
        manager.register(_CaseCount(), "busr-cli-case-count")


# ---------------------------------------------------------------------------------------- running


@dataclass
class Result:
    code: int
    out: str
    err: str


def run_cli(argv: list[str], entry: Callable[[list[str]], int] = main) -> Result:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = entry(argv)
        except SystemExit as e:  # argparse
            code = e.code if isinstance(e.code, int) else 2
    return Result(code, out.getvalue(), err.getvalue())


def assert_one_line_error(r: Result, expect: int, argv: list[str]) -> None:
    """Exit code ``expect``, no traceback, and one line on stderr: the error.  A run that started
    and then diverged (exit 1) may have logged the line that says what started (``busr bus
    stream``'s, which -q turns off) before its one error line."""
    lines = r.err.splitlines()
    assert "Traceback" not in r.err, (argv, r.err)
    assert r.code == expect, (argv, r.code, r.err[-2000:])
    if expect == 1:
        started = [line for line in lines[:-1] if line.startswith("busr: ") and ": error: " not in line]
        lines = lines[len(started) :] if len(started) == len(lines) - 1 else lines
    assert len(lines) == 1, (argv, lines)
    assert lines[0].startswith(("busr", "python -m busr.cli.ranges")) and "error" in lines[0], (argv, lines)


# ---------------------------------------------------------------------------------------- a workspace


@cache
def _logs() -> dict[str, bytes]:
    """A valid .blf and .asc of a few command frames."""
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for suffix in (".blf", ".asc"):
            p = Path(tmp) / f"good{suffix}"
            w = can.Logger(str(p))
            for k in range(6):
                m = can.Message(arbitration_id=0x101 + k % 2, data=bytes([k] * 8), is_extended_id=False)
                m.timestamp = 1.0 + 0.02 * k
                w.on_message_received(m)
            w.stop()
            out[suffix] = p.read_bytes()
    return out


@contextlib.contextmanager
def workspace() -> Iterator[Path]:
    """A fresh folder (the current one meanwhile) with a file, a folder and valid inputs."""
    old = Path.cwd()
    with tempfile.TemporaryDirectory(prefix="busr-bad-") as tmp:
        ws = Path(tmp)
        (ws / "afile").write_text("a file\n")
        (ws / "adir").mkdir()
        shutil.copy(scenario_path("straight"), ws / "good.toml")
        for suffix, data in _logs().items():
            (ws / f"good{suffix}").write_bytes(data)
        os.chdir(ws)
        try:
            yield ws
        finally:
            os.chdir(old)


# ---------------------------------------------------------------------------------------- values

TEXT = st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"), max_size=12)
NAME = st.text(
    st.characters(whitelist_categories=("L", "N"), whitelist_characters="_-. "), min_size=1, max_size=12
)
LONG_NAME = st.integers(256, 400).map(lambda n: "y" * n)


def _parses(cast: Callable[[str], object], s: str) -> object | None:
    try:
        return cast(s)
    except (ValueError, OverflowError):
        return None


def bad_int(lo: int, hi: int | None = None) -> st.SearchStrategy[str]:
    """Text that argparse or the command refuses for an int option in lo..hi."""
    numbers = [st.integers(max_value=lo - 1)] + ([st.integers(min_value=hi + 1)] if hi is not None else [])
    text = TEXT.filter(
        lambda s: (v := _parses(int, s)) is None or v < lo or (hi is not None and v > hi)  # type: ignore[operator]
    )
    return st.one_of(*(n.map(str) for n in numbers), text)


def bad_float(
    lo: float | None = None, hi: float | None = None, positive: bool = False
) -> st.SearchStrategy[str]:
    """Text for a float option that is refused: not a number, NaN, infinite, out of range."""

    def bad(s: str) -> bool:
        v = _parses(float, s)
        if v is None or not math.isfinite(v):  # type: ignore[arg-type]
            return True
        return (positive and v <= 0) or (lo is not None and v < lo) or (hi is not None and v > hi)  # type: ignore[operator]

    special = st.sampled_from(["nan", "inf", "-inf", "1e400", "NaN"])
    out = [special, TEXT.filter(bad)]
    if positive:
        out.append(st.floats(max_value=0.0, allow_nan=False).map(repr))
    if lo is not None:
        out.append(st.floats(max_value=lo, exclude_max=True, allow_nan=False, allow_infinity=False).map(repr))
    if hi is not None:
        out.append(st.floats(min_value=hi, exclude_min=True, allow_nan=False, allow_infinity=False).map(repr))
    return st.one_of(*out)


def bad_list(every: tuple[str, ...] | list[str]) -> st.SearchStrategy[str]:
    """A comma-separated selection with an unknown name in it, an empty entry, or no name at all."""
    names = [x.strip() for x in ",".join(every).split(",")]

    def bad(s: str) -> bool:
        picked = [x.strip() for x in s.split(",") if x.strip()]
        return not picked or any(x not in names for x in picked)

    return st.one_of(
        TEXT.filter(bad),
        st.sampled_from(every).map(lambda x: x + ",nosuch"),
        st.just(","),
        st.sampled_from(every).map(lambda x: x + ","),  # an empty entry
        st.sampled_from(every).map(lambda x: f"{x},,{x}"),
    )


def bad_numbers(bad: st.SearchStrategy[str]) -> st.SearchStrategy[str]:
    """A comma-separated list of numbers with one bad entry, an empty entry, or none at all."""
    empty = st.sampled_from(["0.5,", "0.5,,1", ",0.5", "0.5, ,1"])  # an empty entry
    return st.one_of(
        bad.filter(lambda s: "," not in s).map(lambda x: "0.5," + x), st.just(""), st.just(","), empty
    )


def bad_choice(choices: tuple[str, ...]) -> st.SearchStrategy[str]:
    return TEXT.filter(lambda s: s not in choices)


def _backend_ok(name: str) -> bool:
    try:
        make_backend(name)
    except ValueError:
        return False
    return True


def bad_numeric(target: str | None = None) -> st.SearchStrategy[str]:
    """A backend name that does not exist, or (with a target) one the target does not take."""

    def bad(s: str) -> bool:
        if target is None:
            return not _backend_ok(s)
        try:
            resolve(target, s)
        except ConfigError:
            return True
        return False

    formats = st.integers(-5, 60).map(lambda f: f"q{f}")
    names = st.sampled_from(["f16", "f128", "fixed32", "double", "", "all"])
    unsupported = [n for n in ("f64", "f32", "fixed", "q8") if bad(n)]  # by this target
    return st.one_of(TEXT, formats, names, *([st.sampled_from(unsupported)] if unsupported else [])).filter(
        bad
    )


def bad_selection(every: tuple[str, ...] | list[str], valid: Callable[[str], bool]) -> st.SearchStrategy[str]:
    """A ``busr sil`` selection (``a,b`` or ``all``) with an unknown item or nothing in it."""

    def bad(s: str) -> bool:
        if s == "all":
            return False
        items = [c.strip() for c in s.split(",")]
        return not all(items) or not all(valid(i) for i in items)

    mixed = st.lists(st.one_of(st.sampled_from(list(every)), TEXT), min_size=1, max_size=3).map(",".join)
    empty = st.sampled_from(list(every)).map(lambda x: x + ",")  # an empty entry
    return st.one_of(TEXT, mixed, st.just(","), st.just(" "), empty).filter(bad)


# ---------------------------------------------------------------------------------------- paths


@st.composite
def bad_output_file(draw: st.DrawFn, stdout: bool = False, suffix: str = ".json") -> str:
    name = draw(NAME.filter(lambda s: s.strip(" .") != "")) + suffix
    kinds = ["missing folder", "a folder", "under a file", "empty", "too long"] + (
        [] if stdout else ["stdout"]
    )
    kind = draw(st.sampled_from(kinds))
    event(f"output file: {kind}")
    return {
        "missing folder": lambda: str(Path("missing") / name),
        "a folder": lambda: "adir",
        "under a file": lambda: str(Path("afile") / name),
        "empty": lambda: "",
        "too long": lambda: draw(LONG_NAME) + suffix,
        "stdout": lambda: "-",
    }[kind]()


@st.composite
def bad_output_dir(draw: st.DrawFn, parents: bool = False) -> str:
    """``parents``: the command creates missing parents, so a missing parent is no mistake."""
    kinds = ["a file", "under a file", *([] if parents else ["missing parent"]), "too long", "empty"]
    kind = draw(st.sampled_from(kinds))
    event(f"output folder: {kind}")
    name = draw(NAME.filter(lambda s: s.strip(" .") != ""))
    return {
        "a file": "afile",
        "under a file": str(Path("afile") / name),
        "missing parent": str(Path("missing") / name),
        "too long": draw(LONG_NAME),
        "empty": "",
    }[kind]


@st.composite
def bad_input_dir(draw: st.DrawFn) -> str:
    kind = draw(st.sampled_from(["missing", "a file", "too long"]))
    event(f"input folder: {kind}")
    return {"missing": "nosuch-folder", "a file": "afile", "too long": draw(LONG_NAME)}[kind]


@st.composite
def bad_elf_file(draw: st.DrawFn) -> str:
    """A --elf argument no emulator should be started for."""
    kind = draw(st.sampled_from(["missing", "a folder", "too long", "random bytes", "text", "truncated ELF"]))
    event(f"elf file: {kind}")
    if kind in ("missing", "a folder", "too long"):
        return {"missing": "nosuch.elf", "a folder": "adir", "too long": draw(LONG_NAME) + ".elf"}[kind]
    data = {
        "random bytes": lambda: draw(st.binary(max_size=64)),
        "text": lambda: b"this is a README\n",
        "truncated ELF": lambda: b"\x7fELF\x01\x01\x01" + draw(st.binary(max_size=40)),
    }[kind]()
    Path("bad.elf").write_bytes(data)
    return "bad.elf"


# ---------------------------------------------------------------------------------------- configs


def _toml_key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k, ensure_ascii=False)


def toml_value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(v)


def dump_toml(data: dict) -> str:
    """Enough TOML for a scenario: scalars, [tables] and [[arrays of tables]], inline below."""
    lines: list[str] = []
    tables = {k: v for k, v in data.items() if isinstance(v, dict)}
    arrays = {
        k: v for k, v in data.items() if isinstance(v, list) and v and all(isinstance(x, dict) for x in v)
    }
    for k, v in data.items():
        if k not in tables and k not in arrays:
            lines.append(f"{_toml_key(k)} = {toml_value(v)}")
    for k, v in tables.items():
        lines.append(f"[{_toml_key(k)}]")
        lines += [f"{_toml_key(kk)} = {toml_value(vv)}" for kk, vv in v.items()]
    for k, items in arrays.items():
        for item in items:
            lines.append(f"[[{_toml_key(k)}]]")
            lines += [f"{_toml_key(kk)} = {toml_value(vv)}" for kk, vv in item.items()]
    return "\n".join(lines) + "\n"


@cache
def _straight() -> dict:
    return tomllib.loads(scenario_path("straight").read_text(encoding="utf-8"))


def test_the_toml_writer_round_trips_the_shipped_scenario() -> None:
    assert tomllib.loads(dump_toml(_straight())) == _straight()


NOT_A_NUMBER = st.one_of(st.booleans(), TEXT, st.just([1.0]), st.just({"a": 1}))
NON_FINITE = st.sampled_from([math.nan, math.inf, -math.inf])
NOT_POSITIVE = st.one_of(
    st.floats(max_value=0.0, allow_nan=False, allow_infinity=False), st.integers(max_value=0)
)
NEGATIVE = st.one_of(st.floats(max_value=-1e-300, allow_infinity=False), st.integers(max_value=-1))
HUGE = st.floats(1e3, 1e300)


def positive_bad() -> st.SearchStrategy[object]:
    return st.one_of(NOT_POSITIVE, NON_FINITE, NOT_A_NUMBER)


def nonneg_bad() -> st.SearchStrategy[object]:
    return st.one_of(NEGATIVE, NON_FINITE, NOT_A_NUMBER)


def any_number_bad() -> st.SearchStrategy[object]:
    return st.one_of(NON_FINITE, NOT_A_NUMBER)


def vector_bad(
    length: int, element: st.SearchStrategy[object], good: tuple[float, ...] | None = None
) -> st.SearchStrategy[object]:
    """A list of valid values (``good``, default 1.0 each) with one bad element, or a list of the
    wrong length."""
    base = list(good or (1.0,) * length)

    @st.composite
    def one_bad(draw: st.DrawFn) -> list:
        v = list(base)
        v[draw(st.integers(0, length - 1))] = draw(element)
        return v

    wrong_length = st.integers(0, 6).filter(lambda n: n != length).map(lambda n: [1.0] * n)
    return st.one_of(one_bad(), wrong_length)


# (path in the parsed straight.toml, values that make it invalid); robots.N picks a robot
FIELD_ERRORS: list[tuple[str, st.SearchStrategy[object]]] = [
    ("simulation.step", st.one_of(positive_bad(), st.floats(0.21, 1e300), st.floats(5e-324, 1.3e-8))),
    ("simulation.duration", st.one_of(positive_bad(), st.floats(1e-6, 5.0), st.floats(1e9, 1e300))),
    ("simulation.metrics_start", st.one_of(nonneg_bad(), st.floats(60.0, 1e300))),
    ("simulation.controller", st.one_of(bad_choice(("adrc", "pid")), st.integers())),
    ("simulation.actuators", st.one_of(bad_choice(("ideal", "limited")), st.integers())),
    ("formation.radius", st.one_of(positive_bad(), st.floats(995.0, 1e300))),
    ("formation.yaw", any_number_bad()),
    (
        "graph.adjacency",
        st.one_of(vector_bad(3, st.just([0, 0, 1])), st.just([[1, 0, 1], [1, 0, 0], [0, 1, 0]])),
    ),
    (
        "graph.adjacency",
        st.builds(
            lambda w, i, j: [
                [w if (r, c) == (i, j) else x for c, x in enumerate(row)]
                for r, row in enumerate([[0, 0, 1], [1, 0, 0], [0, 1, 0]])
            ],
            nonneg_bad(),
            st.integers(0, 2),
            st.integers(0, 2),
        ),
    ),
    ("graph.leader", st.one_of(vector_bad(3, nonneg_bad()), st.just([0.0, 0.0, 0.0]))),
    ("trajectory.type", st.one_of(bad_choice(("line", "helix", "rectangle")), st.integers())),
    ("trajectory.start", vector_bad(3, st.one_of(any_number_bad(), st.floats(1000.0, 1e300)))),
    ("trajectory.velocity", vector_bad(3, st.one_of(any_number_bad(), st.floats(17.0, 1e300)))),
    ("adrc.k1", st.one_of(positive_bad(), vector_bad(3, positive_bad()))),
    ("adrc.td_speed", positive_bad()),
    ("adrc.bandwidth", st.one_of(positive_bad(), vector_bad(3, positive_bad()))),
    ("adrc.b0", positive_bad()),
    ("adrc.beta", st.one_of(positive_bad(), vector_bad(3, positive_bad()))),
    ("pid.kp", positive_bad()),
    ("pid.ki", nonneg_bad()),
    ("pid.kd", nonneg_bad()),
    ("allocation.f_max", positive_bad()),
    ("allocation.chi_max_deg", st.one_of(positive_bad(), st.floats(90.0, 1e300))),
    (
        "allocation.f_x_base",
        st.one_of(NEGATIVE, NON_FINITE, TEXT.filter(lambda s: s != "auto"), st.booleans()),
    ),
    ("allocation.f_x_min", nonneg_bad()),
    (
        "allocation.servo_rate_deg_s",
        st.one_of(NOT_POSITIVE, NON_FINITE, st.booleans(), TEXT.filter(lambda s: s != "off")),
    ),
    ("limits.v_max", positive_bad()),
    ("limits.position", st.one_of(positive_bad(), st.floats(1e-9, 3.49))),
    ("limits.velocity", st.one_of(positive_bad(), st.floats(1e-9, 0.099), st.floats(375.0, 1e300))),
    ("limits.yaw", st.one_of(positive_bad(), st.floats(1e-9, 3.14))),
    (
        "plant.a1",
        vector_bad(
            4, st.one_of(any_number_bad(), st.floats(0.0, 1e300), st.floats(-1e300, -140.0)), TABLE2_A1
        ),
    ),
    (
        "plant.a2",
        vector_bad(
            4, st.one_of(any_number_bad(), st.floats(0.24, 1e300), st.floats(-1e300, -0.24)), TABLE2_A2
        ),
    ),
    ("plant.b", vector_bad(4, positive_bad(), TABLE2_B)),
    ("robots.N.position", vector_bad(3, st.one_of(any_number_bad(), st.floats(1000.001, 1e300)))),
    ("robots.N.velocity", vector_bad(3, st.one_of(any_number_bad(), st.floats(50.001, 1e300)))),
    ("robots.N.yaw", any_number_bad()),
    ("robots.N.disturbance.u", st.one_of(NOT_A_NUMBER, st.just([3.0]))),
    ("robots.N.disturbance.v", st.fixed_dictionaries({"amplitude": st.just(1.0), "period": positive_bad()})),
    (
        "robots.N.disturbance.w",
        st.fixed_dictionaries({"amplitude": any_number_bad(), "period": st.just(1.0)}),
    ),
    (
        "robots.N.disturbance.w",
        st.fixed_dictionaries({"amplitude": st.just(1.0), "period": st.floats(5e-324, 1e-307)}),
    ),
    ("name", st.one_of(st.integers(), st.booleans(), st.just([1]))),
    ("simulation", st.one_of(st.integers(), TEXT, st.just([1]))),
    ("robots", st.one_of(st.just([]), st.just({"position": [0.0, 0.0, 0.0]}), st.integers())),
]

REQUIRED = [
    "simulation",
    "simulation.step",
    "simulation.duration",
    "formation",
    "formation.radius",
    "graph",
    "graph.adjacency",
    "graph.leader",
    "trajectory",
    "trajectory.type",
    "trajectory.start",
    "trajectory.velocity",
    "adrc",
    "adrc.k1",
    "adrc.td_speed",
    "adrc.bandwidth",
    "adrc.b0",
    "adrc.beta",
    "robots",
    "robots.N.position",
]

KNOWN_KEYS = {
    "": {
        "name",
        "description",
        "simulation",
        "formation",
        "graph",
        "trajectory",
        "adrc",
        "pid",
        "allocation",
        "limits",
        "plant",
        "robots",
    },
    "simulation": {"duration", "step", "metrics_start", "controller", "actuators"},
    "formation": {"radius", "yaw"},
    "graph": {"adjacency", "leader"},
    "trajectory": {"type", "start", "velocity"},
    "adrc": {"k1", "td_speed", "bandwidth", "b0", "beta"},
    "pid": {"kp", "ki", "kd"},
    "allocation": {"f_max", "chi_max_deg", "f_x_base", "f_x_min", "servo_rate_deg_s"},
    "limits": {"v_max", "position", "velocity", "yaw"},
    "plant": {"a1", "a2", "b"},
    "robots.N": {"position", "yaw", "velocity", "disturbance"},
}


def _walk(data: dict, path: str, robot: int) -> tuple[dict, str]:
    keys = path.replace("robots.N", f"robots.{robot}").split(".")
    d: object = data
    for k in keys[:-1]:
        d = d[int(k)] if isinstance(d, list) else d.setdefault(k, {})  # type: ignore[index,union-attr]
    return d, keys[-1]  # type: ignore[return-value]


@st.composite
def bad_config(draw: st.DrawFn, run: bool = False, kinds: tuple[str, ...] | None = None) -> tuple[str, int]:
    """TOML text of the straight scenario with one thing wrong, and the exit code it must give.
    ``run``: also faults only a run can see (too many robot-steps: 2; a diverging plant: 1)."""
    data = copy.deepcopy(_straight())
    robot = draw(st.integers(0, 2))
    if kinds is None:
        kinds = ("field", "missing", "unknown key", "too few robots") + (
            ("budget", "diverges") if run else ()
        )
    kind = draw(st.sampled_from(kinds))
    event(f"config: {kind}")
    expect = 2
    if kind == "field":
        path, values = draw(st.sampled_from(FIELD_ERRORS))
        event(f"config field: {path}")
        d, k = _walk(data, path, robot)
        d[k] = draw(values)
    elif kind == "missing":
        d, k = _walk(data, draw(st.sampled_from(REQUIRED)), robot)
        d.pop(k, None)
    elif kind == "unknown key":
        section = draw(st.sampled_from(sorted(KNOWN_KEYS)))
        key = draw(TEXT.filter(lambda s, sec=section: s not in KNOWN_KEYS[sec]))
        target = data if section == "" else _walk(data, section + ".x", robot)[0]
        target[key] = 1.0
    elif kind == "too few robots":
        data["robots"] = data["robots"][: draw(st.integers(0, 1))]
    elif kind == "budget":
        data["simulation"]["step"] = draw(st.floats(1.5e-8, 1.7e-5))
    else:  # a constant current no thruster holds against: the plant leaves limits.velocity
        axis = draw(st.sampled_from(["u", "v", "w"]))
        force = draw(st.floats(1e5, 1e300)) * draw(st.sampled_from([1.0, -1.0]))
        data["robots"][robot]["disturbance"][axis] = {"amplitude": 0.0, "period": 1.0, "offset": force}
        expect = 1
    return dump_toml(data), expect


@st.composite
def bad_config_file(draw: st.DrawFn, run: bool = False) -> tuple[str, int]:
    """A --config argument that cannot work, and its exit code."""
    kind = draw(
        st.sampled_from(
            [
                "config",
                "config",
                "config",
                "missing",
                "a folder",
                "too long",
                "random bytes",
                "not UTF-8",
                "not TOML",
            ]
        )
    )
    event(f"config file: {kind}")
    if kind == "missing":
        return "nosuch.toml", 2
    if kind == "a folder":
        return "adir", 2
    if kind == "too long":
        return draw(LONG_NAME) + ".toml", 2
    name = "bad.toml"
    if kind == "config":
        text, expect = draw(bad_config(run))
        Path(name).write_text(text, encoding="utf-8")
        return name, expect
    if kind == "random bytes":
        data = draw(st.binary(max_size=200))
    elif kind == "not UTF-8":
        data = draw(st.binary(max_size=50)) + b"\xff\xfe" + draw(st.binary(max_size=50))
    else:
        data = ("[" + draw(TEXT) + "\nx = = 1\n").encode("utf-8")
    Path(name).write_bytes(data)
    return name, 2


# ---------------------------------------------------------------------------------------- logs


@st.composite
def bad_log(draw: st.DrawFn) -> str:
    """A --log file to read that is broken (or not readable here)."""
    blf, asc = _logs()[".blf"], _logs()[".asc"]
    kind = draw(
        st.sampled_from(
            [
                "missing",
                "a folder",
                "format",
                "random .blf",
                "LOGG + garbage",
                "truncated .blf",
                "garbage after .blf",
                "random .asc",
                "garbage line in .asc",
                "bad frame in .asc",
                "empty .asc",
                "asc frame python-can skips",
            ]
        )
    )
    event(f"log: {kind}")
    if kind == "missing":
        return "nosuch.blf"
    if kind == "a folder":
        return "adir"
    if kind == "format":
        name = "x" + draw(st.sampled_from([".mf4", ".xyz", ".gz", ".blf2", ""]))
        Path(name).write_bytes(b"")
        return name
    nonzero = st.binary(min_size=1, max_size=64).filter(lambda b: any(b) and not b.startswith(b"LOBJ"))
    garbage = st.binary(max_size=400).filter(_not_an_empty_blf_header)
    data = {
        "random .blf": lambda: draw(garbage),
        "LOGG + garbage": lambda: draw(
            garbage.map(lambda b: b"LOGG" + b[4:]).filter(_not_an_empty_blf_header)
        ),
        "truncated .blf": lambda: blf[: draw(st.integers(0, len(blf) - 1))],
        "garbage after .blf": lambda: blf + draw(nonzero),
        "random .asc": lambda: draw(
            st.binary(max_size=300).filter(lambda b: not re.match(rb"\s*(date|base)", b))
        ),
        "garbage line in .asc": lambda: _asc_with_line(asc, draw(st.integers(0, 8)), "zz " + draw(TEXT)),
        "bad frame in .asc": lambda: asc.replace(
            b" 101 ", b" " + draw(st.sampled_from([b"XYZ", b"1g"])) + b" ", 1
        ),
        "empty .asc": lambda: draw(st.sampled_from([b"", b"\n\n", b"// only a comment\n"])),
        "asc frame python-can skips": lambda: b"\n".join(
            line
            for line in asc.split(b"\n")
            if not line.lower().startswith((b"internal", b"begin")) and b"Start of" not in line
        ),
    }[kind]()
    name = "bad" + (".blf" if "blf" in kind or "LOGG" in kind else ".asc")
    Path(name).write_bytes(data)
    return name


def _not_an_empty_blf_header(data: bytes) -> bool:
    """Random bytes could, by a fluke, spell a valid BLF file header with no objects after it
    (header size = file size): an empty log, rightly read as 0 frames."""
    return len(data) < 144 or int.from_bytes(data[4:8], "little") != len(data)


def _asc_with_line(asc: bytes, at: int, line: str) -> bytes:
    lines = asc.split(b"\n")
    lines.insert(min(at, len(lines)), line.encode("utf-8"))
    return b"\n".join(lines)


# ---------------------------------------------------------------------------------------- commands


def _options_of(argv: list[str]) -> set[str]:
    """Every option string of the (sub)command ``argv`` starts with, and of the parsers above it."""
    parser = build_parser()
    found: set[str] = set()
    for word in [*argv, None]:
        sub = None
        for action in parser._actions:  # argparse keeps its actions here
            found |= set(action.option_strings)
            if action.choices and isinstance(action.choices, dict) and word in action.choices:
                sub = action.choices[word]
        if sub is None:
            break
        parser = sub
    return found


@st.composite
def unknown_option(draw: st.DrawFn, argv: list[str]) -> list[str]:
    known = _options_of(argv)
    opt = "--" + draw(
        st.text(
            st.characters(whitelist_categories=("Ll", "Nd"), whitelist_characters="-_"),
            min_size=1,
            max_size=10,
        )
    )
    if any(k.startswith(opt) for k in known):  # an abbreviation argparse would accept
        opt = "--zz" + opt
    return [*argv, opt, *draw(st.lists(TEXT.filter(lambda s: not s.startswith("-")), max_size=1))]


@dataclass(frozen=True)
class Command:
    """A command line that works, and how each of its options can be broken."""

    base: list[str]
    options: dict[str, Callable[[], st.SearchStrategy]]  # option -> bad values (str, or a (path, code) pair)
    required: tuple[str, ...] = ()
    weights: tuple[tuple[str, int], ...] = ()  # options broken more often than the others (default 1)
    positional: str | None = None  # the base's positional argument (broken as option "POSITIONAL")
    companions: tuple[tuple[str, tuple[str, ...]], ...] = ()  # option -> what must come with it


def _range(m: Message) -> tuple[float, float]:
    sig = m.values[0]
    return sig.physical(sig.raw_min), sig.physical(sig.raw_max)


def _targets_numerics(target: str) -> Callable[[], st.SearchStrategy]:
    return lambda: bad_numeric(target)


def _link_faults() -> dict[str, Callable[[], st.SearchStrategy]]:
    """The bus-or-serial options every ``busr bus`` command takes."""
    return {
        "--auth": lambda: bad_keys(),
        "--bitrate": lambda: bad_int(1),
        "--interface": lambda: TEXT.filter(lambda s: s not in can.VALID_INTERFACES),
        "--serial": lambda: bad_serial_port(),
        "--baud": lambda: bad_baud(),
    }


SCENARIO_NAME = lambda: TEXT.filter(lambda s: s not in shipped_scenarios() and not s.startswith("-"))  # noqa: E731
CAN = ["--interface", "virtual", "--channel", "busr-bad"]

SCHEDULER = re.compile(r"^(tcp|tls|inproc|ucx)://[^\s:]+(:\d+)?$")

COMMANDS: dict[str, Command] = {
    "sim": Command(
        ["sim", "straight"],
        {
            "POSITIONAL": SCENARIO_NAME,
            "--numeric": lambda: bad_numeric(),
            "--controller": lambda: bad_choice(("adrc", "pid")),
            "--actuators": lambda: bad_choice(("ideal", "limited")),
            "--json": lambda: bad_output_file(stdout=True),
            "--plot": lambda: st.one_of(
                bad_output_dir(), st.tuples(NAME, st.sampled_from([".png", ".pdf", ".svg"])).map("".join)
            ),
            "--window": lambda: bad_window(),
            "--config": lambda: bad_config_file(run=True),
        },
        weights=(("--config", 8), ("--window", 2)),
        positional="straight",
        companions=(("--window", ("--plot", "adir")),),
    ),
    "codegen": Command(
        ["codegen", "--target", "host", "--numeric", "f64", "--out", "gen"],
        {
            "--target": lambda: bad_choice(("host", "jetson", "jetson-aarch64", "stm32f407")),
            "--numeric": lambda: bad_numeric("host"),
            "--config": lambda: bad_config_file(),
            "--max-neighbours": lambda: bad_int(1, 1024),
            "--templates": lambda: st.one_of(bad_input_dir(), bad_templates("codegen")),
            "--out": lambda: bad_output_dir(),
        },
        required=("--target", "--numeric", "--out"),
        weights=(("--config", 2), ("--templates", 2)),
    ),
    "sil": Command(
        [
            "sil",
            "--scenario",
            "straight",
            "--numeric",
            "f64",
            "--controller",
            "adrc",
            "--actuators",
            "ideal",
            "--steps",
            "3",
        ],
        {
            "--scenario": lambda: bad_selection(shipped_scenarios(), lambda s: s in shipped_scenarios()),
            "--numeric": lambda: bad_selection(("f64", "f32", "fixed"), _backend_ok),
            "--controller": lambda: bad_selection(("adrc", "pid"), lambda s: s in ("adrc", "pid")),
            "--actuators": lambda: bad_selection(("ideal", "limited"), lambda s: s in ("ideal", "limited")),
            "--call": lambda: bad_choice(("batch", "single")),
            "--steps": lambda: bad_int(1),
            "--jobs": lambda: bad_int(1, 256),
            "--json": lambda: bad_output_file(stdout=True),
            "--junit": lambda: bad_output_file(suffix=".xml"),
            "--config": lambda: bad_config_file(),
        },
    ),
    "campaign": Command(
        ["campaign", "--runs", "1", "--max-steps", "2", "--no-coverage"],
        {
            "--runs": lambda: bad_int(1),
            "--chunk": lambda: bad_int(1),
            "--workers": lambda: bad_int(1, 256),
            "--max-steps": lambda: bad_int(1),
            "--seed": lambda: bad_int(0),
            "--json": lambda: bad_output_file(stdout=True),
            "--failures": lambda: bad_output_dir(),
            "--scheduler": lambda: TEXT.filter(lambda s: not SCHEDULER.match(s)),
        },
    ),
    "comms sweep": Command(
        ["comms", "sweep", "--scenarios", "straight", "--latencies", "0", "--losses", "0", "--methods",
         "error", "--t0", "59.9"],  # fmt: skip
        {
            "--scenarios": lambda: bad_list(shipped_scenarios()),
            "--methods": lambda: bad_list(("position", "error", "discounted")),
            "--latencies": lambda: bad_numbers(bad_float(lo=0.0)),
            "--losses": lambda: bad_numbers(st.one_of(bad_float(lo=0.0, hi=1.0), st.just("1"))),
            "--period": lambda: bad_float(positive=True),
            "--jitter": lambda: bad_float(lo=0.0),
            "--burst-length": lambda: bad_float(lo=1.0),
            "--max-age": lambda: bad_float(positive=True),
            "--seed": lambda: bad_int(0),
            "--numeric": lambda: bad_numeric(),
            "--t0": lambda: st.one_of(bad_float(lo=0.0), st.sampled_from(["59.99", "60", "1e6"])),
            "--json": lambda: bad_output_file(stdout=True),
            "--plot": lambda: bad_output_dir(),
        },
    ),
    "pil": Command(
        ["pil", "--target", "jetson", "--numeric", "f64", "--steps", "3"],
        {
            "--target": lambda: bad_choice(FIRMWARE_TARGETS),
            "--numeric": _targets_numerics("jetson"),
            "--elf": lambda: bad_elf_file(),
            "--scenario": lambda: TEXT.filter(lambda s: s not in shipped_scenarios()),
            "--controller": lambda: bad_choice(("adrc", "pid")),
            "--steps": lambda: bad_int(1),
            "--out": lambda: bad_output_dir(parents=True),
            "--json": lambda: bad_output_file(stdout=True),
            "--junit": lambda: bad_output_file(suffix=".xml"),
            "--config": lambda: bad_config_file(),
        },
        required=("--target", "--numeric"),
    ),
    "firmware build": Command(
        ["firmware", "build", "--target", "stm32f407", "--numeric", "f32", "--out", "fw"],
        {
            "--target": lambda: bad_choice(FIRMWARE_TARGETS),
            "--numeric": _targets_numerics("stm32f407"),
            "--config": lambda: bad_config_file(),
            "--board": lambda: bad_choice(tuple(BOARDS)),
            "--out": lambda: bad_output_dir(parents=True),
            "--json": lambda: bad_output_file(stdout=True),
            "--key": lambda: bad_keys(),
        },
        required=("--target", "--numeric", "--out"),
        companions=(("--key", ("--robot", "1")),),
    ),
    "firmware export": Command(
        [
            "firmware",
            "export",
            "--target",
            "stm32f407",
            "--numeric",
            "f32",
            "--config",
            "good.toml",
            "--robot",
            "1",
            "--out",
            "project",
        ],  # fmt: skip
        {
            "--target": lambda: bad_choice(FIRMWARE_TARGETS),
            "--numeric": _targets_numerics("stm32f407"),
            "--config": lambda: bad_config_file(),
            "--robot": lambda: bad_int(1, 3),
            "--board": lambda: bad_choice(tuple(BOARDS)),
            "--out": lambda: bad_output_dir(parents=True),
        },
        required=("--target", "--numeric", "--config", "--robot", "--out"),
    ),
    "firmware run": Command(
        ["firmware", "run", "--qemu", "--plain", "--robot", "1", "--duration", "1"],
        {
            "--numeric": _targets_numerics("stm32f407"),
            "--config": lambda: bad_config_file(),
            "--board": lambda: bad_choice(tuple(BOARDS)),
            "--robot": lambda: bad_int(1, 15),
            "--out": lambda: bad_output_dir(parents=True),
            "--elf": lambda: bad_elf_file(),
            "--duration": lambda: bad_float(positive=True),
        },
        required=("--qemu",),
    ),
    "bus stream": Command(
        ["bus", "stream", "straight", *CAN, "--receiver", "python", "--no-compare"],
        {
            "POSITIONAL": SCENARIO_NAME,
            "--numeric": lambda: bad_numeric(),
            "--receiver": lambda: bad_choice(("c", "python")),
            "--timeout-periods": lambda: bad_int(1),
            "--max-delta": lambda: bad_int(1, 15),
            "--speed": lambda: bad_float(positive=True),
            "--log": lambda: st.one_of(bad_output_file(suffix=".blf"), NAME.map(lambda s: s + ".xyz")),
            "--json": lambda: bad_output_file(stdout=True),
            "--config": lambda: bad_config_file(run=True),
            **_link_faults(),
        },
        weights=(("--config", 3), ("--log", 2)),
        positional="straight",
        companions=(("--speed", ("--realtime",)),),
    ),
    "bus send": Command(
        ["bus", "send", "--robot", "1", "--thrust", "1", "1", "1", "1", "--servo", "0", "0", "0", "0", *CAN],
        {
            "--robot": lambda: bad_int(1, 15),
            "--thrust": lambda: bad_vector(bad_float(*_range(THRUST))),
            "--servo": lambda: bad_vector(bad_float(*_range(SERVO))),
            "--counter": lambda: bad_int(0, 15),
            "--repeat": lambda: bad_int(1),
            **_link_faults(),
        },
        required=("--robot", "--thrust", "--servo"),
    ),
    "bus estop": Command(
        ["bus", "estop", "--robot", "1", *CAN],
        {"--robot": lambda: bad_int(0, 15), "--counter": lambda: bad_int(0, 15), **_link_faults()},
        required=("--robot",),
        companions=(("--auth", ("--reset",)),),  # a STOP goes out whatever the keys: only a RESET is signed
    ),
    "keys new": Command(
        ["keys", "new", "--robot", "1", "2", "--out", "robots.keys"],
        {"--robot": lambda: bad_vector_of_ids(), "--out": lambda: bad_output_file(suffix=".keys")},
        required=("--robot", "--out"),
    ),
    "bus monitor": Command(
        ["bus", "monitor", *CAN, "--duration", "0.01"],
        {
            "--log": lambda: bad_log(),
            "--count": lambda: bad_int(1),
            "--duration": lambda: bad_float(positive=True),
            **_link_faults(),
        },
        weights=(("--log", 8),),
    ),
    "bus node": Command(
        ["bus", "node", "--pty", "--duration", "0.01"],
        {
            "--robot": lambda: bad_int(1, 15),
            "--duration": lambda: bad_float(positive=True),
            "--baud": lambda: bad_int(1),
            "--receiver": lambda: bad_choice(("c", "python")),
            "--timeout-periods": lambda: bad_int(1, 1000),
            "--serial": lambda: TEXT,  # with --pty: they exclude each other
        },
        required=("--pty",),
    ),
    "protocol dbc": Command(
        ["protocol", "dbc", "--out", "p.dbc"],
        {"--out": lambda: bad_output_file(suffix=".dbc"), "--robots": lambda: bad_int(1, 15)},
        required=("--out",),
    ),
    "protocol c": Command(
        ["protocol", "c", "--out", "pc"],
        {
            "--out": lambda: bad_output_dir(),
            "--templates": lambda: st.one_of(bad_input_dir(), bad_templates("protocol")),
        },
        required=("--out",),
    ),
    "completion": Command(
        ["completion", "bash"],
        {"POSITIONAL": lambda: bad_choice(("bash", "zsh", "fish", "tcsh", "powershell"))},
        positional="bash",
    ),
}


@st.composite
def bad_window(draw: st.DrawFn) -> list[str]:
    """``--window T0 T1`` that cannot be drawn for the straight run (60 s, a sample every 0.02 s)."""
    kind = draw(st.sampled_from(["not finite", "order", "negative", "after the run", "no samples", "text"]))
    event(f"window: {kind}")
    if kind == "not finite":
        pair = [draw(st.sampled_from(["nan", "inf", "-inf"])), draw(st.sampled_from(["1", "nan", "inf"]))]
        return pair if draw(st.booleans()) else pair[::-1]
    if kind == "order":
        t0 = draw(st.floats(0.0, 50.0))
        return [repr(t0), repr(draw(st.floats(0.0, t0)))]
    if kind == "negative":
        return [repr(draw(st.floats(-1e300, -1e-9))), "10"]
    if kind == "after the run":
        t0 = draw(st.floats(60.0, 1e300))
        return [repr(t0), repr(t0 * 2.0 + 1.0)]
    if kind == "no samples":  # between two samples
        k = draw(st.integers(0, 2990))
        return [repr(k * 0.02 + 0.001), repr(k * 0.02 + 0.011)]
    return [draw(TEXT.filter(lambda s: _parses(float, s) is None)), "1"]


@st.composite
def bad_keys(draw: st.DrawFn) -> str:
    """An --auth key source that cannot be used: no file, a folder, readable by others, not a key
    file, no keys, a key that is not 32 hex digits, an unset environment variable, nothing."""
    kind = draw(st.sampled_from(["missing", "a folder", "mode 0644", "not UTF-8", "not TOML", "no keys",
                                 "bad hex", "unset env", "empty"]))  # fmt: skip
    event(f"keys: {kind}")
    if kind in ("missing", "a folder", "unset env", "empty"):
        return {
            "missing": "nosuch.keys",
            "a folder": "adir",
            "unset env": "env:BUSR_NO_SUCH_KEYS",
            "empty": "",
        }[kind]
    data = {
        "mode 0644": b'1 = "00112233445566778899aabbccddeeff"\n',
        "not UTF-8": b"\xff\xfe" + draw(st.binary(max_size=30)),
        "not TOML": ("1 = = " + draw(TEXT)).encode(),
        "no keys": b"",
        "bad hex": (
            "1 = " + json.dumps(draw(TEXT.filter(lambda s: not re.fullmatch("[0-9a-fA-F]{32}", s))))
        ).encode(),
    }[kind]
    p = Path("bad.keys")
    p.write_bytes(data)
    p.chmod(0o644 if kind == "mode 0644" else 0o600)
    return str(p)


def bad_vector_of_ids() -> st.SearchStrategy[list[str]]:
    """``--robot N ...`` with one id outside 1..15 (or not a number), or none at all."""
    one_bad = st.tuples(st.lists(st.integers(1, 15).map(str), max_size=2), bad_int(1, 15)).map(
        lambda t: [*t[0], t[1]]
    )
    return st.one_of(one_bad, st.just([]))


@st.composite
def bad_serial_port(draw: st.DrawFn) -> str:
    """A --serial port that cannot be opened (never a network URL: nothing may leave the machine)."""
    return draw(
        st.sampled_from(["/dev/nosuch-busr", "afile", "adir", "", "spy://", "rfc2217://"]) | LONG_NAME
    )


def bad_baud() -> st.SearchStrategy[str]:
    """--baud without --serial (any value but the default), or not a number."""
    from busr.protocol.spec import SERIAL_BAUD

    return st.one_of(
        st.integers().filter(lambda b: b != SERIAL_BAUD).map(str),
        TEXT.filter(lambda s: _parses(int, s) is None),
    )


@st.composite
def bad_vector(draw: st.DrawFn, element: st.SearchStrategy[str]) -> list[str]:
    """Four values with one bad, or the wrong count."""
    if draw(st.booleans()):
        v = ["1e-3"] * 4
        v[draw(st.integers(0, 3))] = draw(element)
        return v
    return ["0"] * draw(st.sampled_from([0, 1, 2, 3]))


@st.composite
def bad_templates(draw: st.DrawFn, kind: str) -> str:
    """A template folder that overrides every shipped template with one that does not render."""
    shipped = Path(__file__).parent.parent / "codegen" / "templates"
    names = sorted(p.name for p in (shipped if kind == "codegen" else shipped / "protocol").glob("*.j2"))
    body = draw(st.sampled_from(["syntax", "undefined", "not UTF-8"]))
    event(f"template: {body}")
    data = {
        "syntax": lambda: ("{% if %}" + draw(TEXT)).encode("utf-8"),
        "undefined": lambda: (
            "{{ nosuch_" + draw(st.from_regex(r"[a-z]{1,8}", fullmatch=True)) + " }}"
        ).encode(),
        "not UTF-8": lambda: b"\xff\xfe{{ x }}",
    }[body]()
    folder = Path("tpl")
    folder.mkdir(exist_ok=True)
    for name in names:
        (folder / name).write_bytes(data)
    return str(folder)


@st.composite
def bad_command_line(draw: st.DrawFn, name: str) -> tuple[list[str], int]:
    """A command line of ``name`` with one thing broken, and the exit code it must give."""
    cmd = COMMANDS[name]
    choices = ["option"] * 6 + ["unknown option"] + (["missing option"] if cmd.required else [])
    kind = draw(st.sampled_from(choices))
    if kind == "unknown option":
        event("unknown option")
        return draw(unknown_option(cmd.base)), 2
    if kind == "missing option":
        opt = draw(st.sampled_from(cmd.required))
        event(f"missing {opt}")
        return _without(cmd.base, opt), 2
    weight = dict(cmd.weights)
    opt = draw(st.sampled_from([o for o in sorted(cmd.options) for _ in range(weight.get(o, 1))]))
    event(f"bad {opt}")
    value = draw(cmd.options[opt]())
    expect = 2
    if isinstance(value, tuple):
        value, expect = value
    values = value if isinstance(value, list) else [value]
    if opt == "POSITIONAL":
        at = cmd.base.index(cmd.positional)  # type: ignore[arg-type]
        return [*cmd.base[:at], *values, *cmd.base[at + 1 :]], expect
    argv = _without(cmd.base, opt)
    if opt == "--config" and cmd.positional:
        argv = [a for a in argv if a != cmd.positional]
    if opt == "--serial" and name != "bus node":  # a serial port instead of the CAN bus
        argv = _without(_without(argv, "--interface"), "--channel")
    argv += list(dict(cmd.companions).get(opt, ()))
    return [*argv, f"{opt}={values[0]}"] if len(values) == 1 else [*argv, opt, *values], expect


def _without(argv: list[str], opt: str) -> list[str]:
    """``argv`` without option ``opt`` and its values."""
    out, skip = [], False
    for a in argv:
        if a == opt:
            skip = True
            continue
        if skip and not a.startswith("--"):
            continue
        skip = False
        out.append(a)
    return out


def _command_test(name: str) -> Callable[..., None]:
    """The property test of one command: ``test_bad_<command>``."""

    @settings(
        max_examples=EXAMPLES.get(name, OTHER_EXAMPLES),
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
        database=None,
    )
    @given(data=st.data())
    def test(data: st.DataObject) -> None:
        with workspace():
            argv, expect = data.draw(bad_command_line(name))
            r = run_cli(argv)
        CASES[name] += 1
        assert_one_line_error(r, expect, argv)

    test.__name__ = test.__qualname__ = "test_bad_" + name.replace(" ", "_")
    test.__doc__ = (
        f"``busr {name}`` with one thing broken: exit 2 (1 if the run diverges), one line, no traceback."
    )
    return test


for _name in COMMANDS:
    globals()["test_bad_" + _name.replace(" ", "_")] = _command_test(_name)


@settings(
    max_examples=CONFIG_EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
    database=None,
)
@given(data=st.data())
def test_bad_config_field(data: st.DataObject) -> None:
    """``busr sim --config`` with one field of the scenario wrong (the schema's widest surface)."""
    with workspace():
        text, expect = data.draw(bad_config(run=True, kinds=("field",) * 6 + ("missing", "unknown key")))
        Path("bad.toml").write_text(text, encoding="utf-8")
        argv = ["sim", "--config", "bad.toml"]
        r = run_cli(argv)
    CASES["sim --config (fields)"] += 1
    assert_one_line_error(r, expect, [*argv, text])


@settings(max_examples=OTHER_EXAMPLES, deadline=None, database=None)
@given(data=st.data())
def test_bad_top_level_and_ranges_arguments(data: st.DataObject) -> None:
    """Unknown commands, no command, and ``python -m busr.cli.ranges`` with anything at all."""
    commands = {"sim", "codegen", "sil", "pil", "firmware", "bus", "protocol"} | set(_subcommands())
    kind = data.draw(st.sampled_from(["no command", "unknown command", "ranges"]))
    event(kind)
    if kind == "ranges":
        word = data.draw(
            st.one_of(TEXT.filter(lambda s: not s.startswith("-") and s != ""), TEXT.map(lambda s: "--x" + s))
        )
        argv, entry = [word], ranges_cli.main
    else:
        argv = (
            []
            if kind == "no command"
            else [data.draw(TEXT.filter(lambda s: s not in commands and s[:1] != "-"))]
        )
        entry = main
    with workspace():
        r = run_cli(argv, entry)
    CASES["top level and ranges"] += 1
    assert_one_line_error(r, 2, argv)


def _subcommands() -> list[str]:
    return [a for a in build_parser()._actions if a.choices and isinstance(a.choices, dict)][0].choices  # type: ignore[return-value]


# ---------------------------------------------------------------------------------------- found cases

KEY = "00112233445566778899aabbccddeeff"
HUGE_BAUD = "12345678901234"
SEND = ["bus", "send", "--robot", "1", "--thrust", "1", "1", "1", "1", "--servo", "0", "0", "0", "0"]
PIL = ["pil", "--target", "jetson", "--numeric", "f64", "--elf"]
SWEEP = ["comms", "sweep", "--scenarios", "straight", "--losses", "0", "--methods", "error", "--t0", "59.9"]


def _file(name: str, data: bytes, mode: int = 0o600) -> str:
    Path(name).write_bytes(data)
    Path(name).chmod(mode)
    return name


def _twice() -> str:
    """A key file naming robot 1 twice (``1`` and ``01``)."""
    return _file("d.keys", f'[keys]\n1 = "{KEY}"\n01 = "{KEY}"\n'.encode())


def _sparse_elf() -> str:
    """A 3 GiB sparse file that starts like an ELF header (no disk space taken)."""
    with open("sparse.elf", "wb") as f:
        f.write(b"\x7fELF\x01\x01\x01")
        f.truncate(3 << 30)
    return "sparse.elf"


def _elf_beyond() -> str:
    """A 56-byte 32-bit ELF header whose program headers start at 2 GiB."""
    head = b"\x7fELF\x01\x01\x01" + bytes(21) + (2**31).to_bytes(4, "little") + bytes(24)
    return _file("h.elf", head)


def _fifo_elf() -> str:
    os.mkfifo("pipe.elf")
    return "pipe.elf"


# Bad inputs found by hand or by earlier runs of the generated cases, checked on every run:
# (id, the command line (a callable makes its files in the workspace first), text the error names)
FOUND_CASES: list[tuple[str, Callable[[], list[str]], str]] = [
    ("keys-a-list", lambda: [*SEND, *CAN, "--auth", _file("l.keys", f'keys = ["{KEY}"]\n'.encode())],
     "must be a table"),
    ("keys-robot-twice", lambda: ["bus", "estop", "--robot", "1", "--reset", *CAN, "--auth",
     _twice()], "robot 1 is given twice"),
    ("keys-env-robot-twice", lambda: [*SEND, *CAN, "--auth", "env:BUSR_TWICE_KEYS"],
     "robot 1 is given twice"),
    ("firmware-key-robot-twice", lambda: ["firmware", "build", "--target", "stm32f407", "--numeric", "f32",
     "--out", "fw", "--robot", "1", "--key", _twice()],
     "robot 1 is given twice"),
    ("campaign-scheduler-nothing-listens", lambda: ["campaign", "--runs", "1", "--max-steps", "2",
     "--no-coverage", "--scheduler", "tcp://127.0.0.1:1"], "cannot reach tcp://127.0.0.1:1"),
    ("campaign-scheduler-port", lambda: ["campaign", "--runs", "1", "--no-coverage", "--scheduler",
     "tcp://127.0.0.1:99999"], "outside 1..65535"),
    ("sweep-period-1e-9", lambda: [*SWEEP, "--latencies", "0", "--period", "1e-9"],
     "faster than the control step"),
    ("sweep-latencies-trailing-comma", lambda: [*SWEEP, "--latencies=0.5,"], "an empty entry"),
    ("sweep-latencies-empty-middle", lambda: [*SWEEP, "--latencies", "0.5,,1"], "an empty entry"),
    ("sweep-losses-empty", lambda: [*SWEEP, "--latencies", "0", "--losses=0,"], "an empty entry"),
    ("sweep-methods-empty", lambda: [*SWEEP, "--latencies", "0", "--methods", "error,,position"],
     "an empty entry"),
    ("sweep-scenarios-empty", lambda: [*SWEEP, "--latencies", "0", "--scenarios", ",straight"],
     "an empty entry"),
    ("sweep-swarm1000", lambda: [*SWEEP[:2], "--scenarios", "swarm1000", "--latencies", "0", "--losses", "0"],
     "limited to 16 robots"),
    ("sil-scenario-empty", lambda: ["sil", "--scenario", "straight,", "--steps", "2"], "an empty entry"),
    ("sil-numeric-empty", lambda: ["sil", "--numeric", "f64,,f32", "--steps", "2"], "an empty entry"),
    ("margin-swarm1000", lambda: ["comms", "margin", "swarm1000"], "swarm1000 has 1000 robots"),
    ("pil-elf-dev-zero", lambda: [*PIL, "/dev/zero"], "not a regular file"),
    ("pil-elf-pipe", lambda: [*PIL, _fifo_elf()], "not a regular file"),
    ("pil-elf-sparse-3GiB", lambda: [*PIL, _sparse_elf()], "3072 MiB, more than any firmware image"),
    ("pil-elf-headers-beyond-the-file", lambda: [*PIL, _elf_beyond()], "truncated or damaged"),
    *[(f"baud-{' '.join(cmd[:2])}", (lambda cmd=cmd: [*cmd, "--baud", HUGE_BAUD]), "baud: must be in 1..")
      for cmd in (["bus", "node", "--pty", "--duration", "0.01"],
                  [*SEND, "--serial", "/dev/nosuch-busr"],
                  ["bus", "estop", "--robot", "1", "--serial", "/dev/nosuch-busr"],
                  ["bus", "monitor", "--serial", "/dev/nosuch-busr", "--duration", "0.01"],
                  ["bus", "stream", "straight", "--serial", "/dev/nosuch-busr", "--no-compare"])],
    ("bitrate-huge", lambda: ["bus", "monitor", *CAN, "--bitrate", HUGE_BAUD, "--duration", "0.01"],
     "bitrate: must be in 1.."),
]  # fmt: skip


@pytest.mark.parametrize(("argv", "named"), [c[1:] for c in FOUND_CASES], ids=[c[0] for c in FOUND_CASES])
def test_found_bad_input(argv: Callable[[], list[str]], named: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """Each case once found: one line naming the fault, exit 2, and at once (no work started)."""
    monkeypatch.setenv("BUSR_TWICE_KEYS", f"1={KEY},01={KEY}")
    with workspace():
        line = argv()
        t0 = time.perf_counter()
        r = run_cli(line)
    CASES["found cases"] += 1
    assert_one_line_error(r, 2, line)
    assert named in r.err, (line, r.err)
    assert time.perf_counter() - t0 < 30.0, line  # refused, not run (the scheduler: one 5 s connect)


def _delay_scenario(key: str) -> str:
    """straight_delay, 6 s, with ``[comms] key = 1e300`` (a message never arrives)."""
    text = scenario_path("straight_delay").read_text(encoding="utf-8")
    text = text.replace("duration = 60.0", "duration = 6.0", 1)
    if key == "latency":
        text = re.sub(r"(?m)^latency = 1\.0", "latency = 1e300", text, count=1)
    else:
        text = text.replace("[comms]\n", f"[comms]\n{key} = 1e300\n", 1)
    Path("far.toml").write_text(text, encoding="utf-8")
    return "far.toml"


# Inputs that once crashed and have an answer: (id, command line, text the answer holds)
FOUND_ANSWERS: list[tuple[str, Callable[[], list[str]], str]] = [
    ("sweep-latency-1e300", lambda: [*SWEEP, "--methods", "position", "--latencies", "1e300"], "1e+300"),
    *[(f"comms-{key}-1e300", (lambda key=key: ["sim", "--config", _delay_scenario(key)]),
       "robot 1 0.00 of 1, robot 2 0.00 of 1, robot 3 0.00 of 1") for key in ("latency", "jitter", "phase")],
]  # fmt: skip


@pytest.mark.parametrize(("argv", "holds"), [c[1:] for c in FOUND_ANSWERS], ids=[c[0] for c in FOUND_ANSWERS])
def test_found_input_with_an_answer(argv: Callable[[], list[str]], holds: str) -> None:
    """A latency, jitter or phase beyond the run is a link that never delivers: exit 0, no error."""
    with workspace():
        line = argv()
        r = run_cli(line)
    CASES["found answers"] += 1
    assert r.code == 0 and "Traceback" not in r.err and "error" not in r.err, (line, r.err[-2000:])
    assert holds in r.out, (line, r.out)
