"""``busr sil --junit`` and ``busr pil --junit``: JUnit XML that CI servers read (checked with
junitparser): one test case per run, the first mismatch as the failure message."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from junitparser import Error, Failure, JUnitXml
from pil_support import need_toolchain

import pil.cli
import sil.matrix
import sil.runner
from busr.cli.dispatch import main
from pil.link import LinkError
from sil.build import build_numeric


def _cases(path: Path) -> list:
    xml = JUnitXml.fromfile(str(path))
    return [case for suite in xml for case in suite]


@pytest.mark.usefixtures("host_compiler")
def test_sil_writes_one_passing_case_per_run(tmp_path: Path) -> None:
    out, js = tmp_path / "sil.xml", tmp_path / "sil.json"
    args = ["sil", "--scenario", "straight", "--numeric", "f32", "--steps", "40", "--junit", str(out)]
    assert main([*args, "--json", str(js)]) == 0
    per_run = json.loads(js.read_text())["runs"][0]["values_compared"]
    cases = _cases(out)
    assert sorted(c.name for c in cases) == [
        "straight f32 adrc ideal (batch)",
        "straight f32 adrc limited (batch)",
        "straight f32 pid ideal (batch)",
        "straight f32 pid limited (batch)",
    ]
    assert all(c.is_passed and c.classname == "busr.sil.straight" for c in cases)
    suite = next(iter(JUnitXml.fromfile(str(out))))
    assert (suite.tests, suite.failures, suite.errors) == (4, 0, 0)
    assert cases[0].system_out.strip() == f"3 robots, 40 steps, {per_run} values compared, 0 differed"


@pytest.mark.usefixtures("host_compiler")
def test_sil_cases_share_their_fleets_time(tmp_path: Path) -> None:
    """A fleet steps its runs together: each case gets its share of the fleet's time (the runs end
    together here, so equal shares), and the cases add up to no more than the run's wall time."""
    out, js = tmp_path / "sil.xml", tmp_path / "sil.json"
    args = ["sil", "--scenario", "straight", "--numeric", "f32", "--steps", "60", "--jobs", "1"]
    assert main([*args, "--junit", str(out), "--json", str(js)]) == 0
    wall = json.loads(js.read_text())["wall_seconds"]
    times = [c.time for c in _cases(out)]
    suite = next(iter(JUnitXml.fromfile(str(out))))
    assert len(times) == 4 and all(t > 0 for t in times)
    assert sum(times) <= wall and abs(suite.time - sum(times)) < 0.01
    assert max(times) - min(times) <= 0.002 + 0.01 * max(times)  # 3 robots each, 60 steps each


@pytest.mark.usefixtures("host_compiler")
def test_sil_mismatch_is_the_failure_message(monkeypatch, tmp_path: Path) -> None:
    bad = build_numeric("f32", perturb={"inv_sqrt2": -1})
    monkeypatch.setattr(sil.runner, "build_numeric", lambda numeric, **_: bad)
    monkeypatch.setattr(sil.matrix, "build_numeric", lambda numeric, **_: bad)
    out = tmp_path / "sil.xml"
    args = ["sil", "--scenario", "rectangle", "--numeric", "f32", "--controller", "pid"]
    assert main([*args, "--actuators", "limited", "--jobs", "1", "--junit", str(out)]) == 1
    (case,) = _cases(out)
    assert not case.is_passed
    (failure,) = case.result
    assert isinstance(failure, Failure)
    assert failure.message.startswith("rectangle f32 pid limited: robot 0, step 0, outputs.achieved[")
    assert " != Python 0x" in failure.message


def test_pil_writes_its_run_as_a_case(tmp_path: Path) -> None:
    need_toolchain("stm32f407")
    out = tmp_path / "pil.xml"
    args = ["pil", "--target", "stm32f407", "--numeric", "f32", "--steps", "20", "--junit", str(out)]
    assert main(args) == 0
    (case,) = _cases(out)
    assert case.is_passed and case.name == "straight f32 adrc ideal (pil-stm32f407)"
    assert case.classname == "busr.pil.stm32f407.straight"


def test_pil_environment_problem_is_an_error_case(monkeypatch, tmp_path: Path) -> None:
    need_toolchain("stm32f407")

    def no_answer(*args, **kwargs):
        raise LinkError("the target did not answer within 60 s")

    monkeypatch.setattr(pil.cli, "run_pil", no_answer)
    out = tmp_path / "pil.xml"
    assert main(["pil", "--target", "stm32f407", "--numeric", "f32", "--junit", str(out)]) == 3
    (case,) = _cases(out)
    (error,) = case.result
    assert isinstance(error, Error) and "did not answer" in error.message
