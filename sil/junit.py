"""JUnit XML reports of equivalence runs (``busr sil --junit``, ``busr pil --junit``), so that
GitLab, Jenkins and GitHub show every run as a test case: one case per run, the first mismatch
as the failure message, a run that could not start as an error."""

from __future__ import annotations

import platform
import xml.etree.ElementTree as ET
from datetime import UTC, datetime
from pathlib import Path

from sil.result import RunResult


def case_name(r: RunResult) -> str:
    return f"{r.scenario} {r.numeric} {r.controller} {r.actuators} ({r.call})"


def _case(suite: ET.Element, classname: str, r: RunResult) -> None:
    case = ET.SubElement(
        suite, "testcase", classname=f"{classname}.{r.scenario}", name=case_name(r), time=f"{r.seconds:.3f}"
    )
    counts = (
        f"{r.robots} robots, {r.steps} steps, {r.values_compared} values compared, {r.mismatches} differed"
    )
    if r.mismatches:
        message = r.first_mismatch.describe() if r.first_mismatch else f"{r.mismatches} values differed"
        failure = ET.SubElement(case, "failure", message=message, type="BitMismatch")
        failure.text = f"first mismatch: {message}\n{counts}\n"
    ET.SubElement(case, "system-out").text = counts + "\n"


def write_junit(
    path: str | Path,
    suite_name: str,
    classname: str,
    results: list[RunResult],
    errors: list[tuple[str, str]] = (),
) -> Path:
    """Write one <testsuite> with a <testcase> per run (and per ``(name, message)`` error)."""
    failures = sum(1 for r in results if r.mismatches)
    total_time = sum(r.seconds for r in results)
    suites = ET.Element("testsuites", name=suite_name)
    suite = ET.SubElement(
        suites,
        "testsuite",
        name=suite_name,
        tests=str(len(results) + len(errors)),
        failures=str(failures),
        errors=str(len(errors)),
        skipped="0",
        time=f"{total_time:.3f}",
        timestamp=datetime.now(UTC).replace(microsecond=0).isoformat(),
        hostname=platform.node() or "localhost",
    )
    for r in results:
        _case(suite, classname, r)
    for name, message in errors:
        case = ET.SubElement(suite, "testcase", classname=classname, name=name, time="0")
        ET.SubElement(case, "error", message=message, type="EnvironmentError").text = message + "\n"
    suites.set("tests", suite.get("tests", "0"))
    suites.set("failures", str(failures))
    suites.set("errors", str(len(errors)))
    suites.set("time", f"{total_time:.3f}")
    p = Path(path)
    ET.indent(suites)
    ET.ElementTree(suites).write(p, encoding="utf-8", xml_declaration=True)
    return p
