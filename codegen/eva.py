"""Running Frama-C's EVA on generated C and reading its alarms.

``eva_command`` is the command line (also written out as a shell script so a user can rerun
it by hand); ``parse_log`` turns EVA's log into alarms: every ``[eva:alarm]`` in a generated
file is a possible run-time error, every one in the harness an assertion of the invariant (or
of finite outputs) that EVA could not prove.  A log whose ``main`` does not terminate proves
nothing and counts as a failure too.
"""

from __future__ import annotations

import re
import shlex
import shutil
from dataclasses import dataclass

from busr.errors import ConfigError

APT_PACKAGE = "frama-c-base"

MACHDEP = {
    "host": "x86_64",
    "jetson-aarch64": "x86_64",
    "jetson": "x86_32",
    "stm32f407": "x86_32",
}
"""Frama-C 25 has no ARM machdep: x86_32 has the ILP32 sizes of the Cortex-M4 and Cortex-A15
ABIs (int, long, pointers 32 bits, long long 64), x86_64 the LP64 sizes of AArch64 Linux."""

PRECISION = 4
"""``-eva-precision``: a stock level (0..11)."""

_ALARM = re.compile(r"^\[eva:alarm\] (?P<file>[^:\s]+):(?P<line>\d+): Warning:\s*(?P<msg>.*)$")
_STACK = re.compile(r"^\s*stack: \S+ :: (?P<site>[^ ]+) <-")


@dataclass(frozen=True)
class Alarm:
    file: str  # the file's name (no folder)
    line: int
    message: str
    via: str  # the call site of the op's function (file:line), or ""

    @property
    def in_harness(self) -> bool:
        return self.file.startswith("harness")


def frama_c() -> str:
    """The frama-c executable, or a ConfigError naming the package to install."""
    path = shutil.which("frama-c")
    if path is None:
        raise ConfigError(f"frama-c not found: install it with apt-get install {APT_PACKAGE}")
    return path


def eva_command(
    machdep: str, sources: list[str], harness: str, special_floats: bool, main: str = "main"
) -> list[str]:
    """The EVA command line, run in the output folder (sources relative to it).  With
    ``special_floats`` infinities and NaN are values (``-warn-special-float none``: the harness
    feeds them in) instead of alarms."""
    cmd = [
        "frama-c",
        "-machdep",
        machdep,
        "-cpp-extra-args=-I.",
        *sources,
        harness,
        "-eva",
        "-eva-precision",
        str(PRECISION),
        "-eva-print-callstacks",
    ]
    if main != "main":
        cmd += ["-main", main]
    if special_floats:
        cmd += ["-warn-special-float", "none"]
    return cmd


def script(commands: list[tuple[str, list[str]]]) -> str:
    """A POSIX shell script that reruns each command, its log beside it."""
    lines = [
        "#!/bin/sh",
        "# Rerun the analyses of busr prove by hand: sh prove.sh",
        'cd "$(dirname "$0")"',
        "set -e",
    ]
    for log, cmd in commands:
        lines.append(f"{shlex.join(cmd)} > {shlex.quote(log)} 2>&1")
    return "\n".join(lines) + "\n"


def parse_log(text: str, main: str = "main") -> tuple[list[Alarm], bool]:
    """The alarms of an EVA log, and whether its entry point terminated (the analysis reached its
    end: a path cut short by a sure alarm, or an analysis that stopped, proves nothing)."""
    alarms: list[Alarm] = []
    lines = text.splitlines()
    for i, line in enumerate(lines):
        m = _ALARM.match(line)
        if m is None:
            continue
        msg = m.group("msg").strip()
        via = ""
        for follow in lines[i + 1 : i + 6]:
            if follow.startswith("["):
                break
            s = _STACK.match(follow)
            if s is not None:
                via = s.group("site").rsplit("/", 1)[-1]
                break
            if not msg:
                msg = follow.strip()
        alarms.append(Alarm(m.group("file").rsplit("/", 1)[-1], int(m.group("line")), msg, via))
    end = text.find(f"Values at end of function {main}:")
    terminated = end >= 0 and "NON TERMINATING" not in text[end : end + 200]
    return alarms, terminated
