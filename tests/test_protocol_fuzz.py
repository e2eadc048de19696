"""Fuzzing the generated C decoders (CAN receiver, plain and authenticated, with the AES-CMAC;
serial deframer) with libFuzzer under AddressSanitizer and UndefinedBehaviorSanitizer, for a
bounded time, with zero findings.

Needs clang with libFuzzer (Debian: ``apt-get install clang libclang-rt-14-dev``).  Under CI=true a
missing tool fails the test; elsewhere it skips.  BUSR_FUZZ_SECONDS sets the time per target
(default 20); both targets run in parallel.  The execution counts are printed.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from busr.protocol import codec, spec
from busr.protocol.serial import frame_packet
from codegen.protocol_gen import write

FUZZ_DIR = Path(__file__).parent / "fuzz"
TARGETS = {"fuzz_can_rx": 1024, "fuzz_serial": 256}  # target: -max_len (bytes)
SECONDS = int(os.environ.get("BUSR_FUZZ_SECONDS", "20"))
APT = "clang libclang-rt-14-dev"


def _missing(why: str) -> None:
    msg = f"fuzzing needs clang with libFuzzer ({why}); apt-get install {APT}"
    if os.environ.get("CI") == "true":
        pytest.fail(msg)
    pytest.skip(msg)


def _build(tmp: Path) -> dict[str, Path]:
    clang = shutil.which(os.environ.get("FUZZ_CC", "clang"))
    if clang is None:
        _missing("clang not found")
    gen = tmp / "gen"
    write(gen)
    out = {}
    for t in TARGETS:
        exe = tmp / t
        cmd = [
            clang,
            "-std=c99",
            "-g",
            "-O1",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-fsanitize=fuzzer,address,undefined",
            "-fno-sanitize-recover=all",
            "-I",
            str(gen),
            *map(str, sorted(gen.glob("*.c"))),
            str(FUZZ_DIR / f"{t}.c"),
            "-o",
            str(exe),
        ]
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode != 0:
            if "fuzzer" in r.stderr and ("cannot find" in r.stderr or "unsupported" in r.stderr):
                _missing(f"libFuzzer runtime not found: {r.stderr.strip().splitlines()[-1]}")
            raise AssertionError(f"building {t} failed:\n{r.stderr}")
        out[t] = exe
    return out


def _seeds(t: str, corpus: Path) -> None:
    """Valid traffic as seeds, so the fuzzer starts deep in the state machine."""
    corpus.mkdir(parents=True)
    robot = 1
    frames = []
    for k in range(6):
        th = codec.encode(
            spec.THRUST, {s.name: 0.5 * (i + 1) for i, s in enumerate(spec.THRUST.values)}, robot, k
        )
        sv = codec.encode(
            spec.SERVO, {s.name: 0.1 * (i - 1) for i, s in enumerate(spec.SERVO.values)}, robot, k
        )
        frames += [(0, th.data), (1, sv.data)]
    # STOP with counter 0, then a RESET with counter 1 (the next one: it releases the latch)
    frames += [(2, codec.encode(spec.ESTOP, {"action": a}, robot, c).data) for a, c in ((1, 0), (2, 1))]
    if t == "fuzz_can_rx":
        body = bytes([0x2D]) + b"".join(bytes([0xE2, 0x04, sel | 0x30, 8]) + d for sel, d in frames)
    else:
        body = b"".join(
            frame_packet(spec.BY_ROLE[r].can_id(robot), d)
            for (sel, d), r in zip(frames, ["thrust", "servo"] * 6 + ["estop"] * 2, strict=True)
        )
    (corpus / "valid").write_bytes(body)
    if t == "fuzz_can_rx":  # authenticated (header bit 7, robot 1): steps with signed AUTH_CMDs,
        recs = []  # a STOP, a signed RESET, a signed SYNC (the target signs on sel bit 3)
        for k in range(1, 7):
            th = codec.encode(spec.THRUST, {s.name: 0.5 for s in spec.THRUST.values}, robot, k).data
            sv = codec.encode(spec.SERVO, {s.name: 0.1 for s in spec.SERVO.values}, robot, k).data
            recs += [(0x08, th), (0x09, sv), (0x48, bytes(8))]
        recs += [(0x02, codec.encode(spec.ESTOP, {"action": 1}, robot, 0).data)]
        recs += [(0x0A, codec.encode(spec.ESTOP, {"action": 2}, robot, 7).data), (0xC8, bytes(8))]
        auth = bytes([0xB4]) + b"".join(bytes([0xE0, 0x04, sel | 0x30, 8]) + d for sel, d in recs)
        (corpus / "valid_auth").write_bytes(auth)


def test_fuzz_the_c_decoders_under_asan_and_ubsan(tmp_path, capsys):
    exes = _build(tmp_path)
    procs, logs = {}, {}
    for t, exe in exes.items():
        corpus = tmp_path / f"corpus_{t}"
        _seeds(t, corpus)
        procs[t] = subprocess.Popen(
            [
                str(exe),
                f"-max_total_time={SECONDS}",
                f"-max_len={TARGETS[t]}",
                "-timeout=10",
                "-rss_limit_mb=2048",
                f"-artifact_prefix={tmp_path}/{t}-",
                str(corpus),
            ],
            stdout=logs.setdefault(
                t, (tmp_path / f"{t}.log").open("w")
            ),  # a file: a full pipe would stall it
            stderr=subprocess.STDOUT,
            cwd=tmp_path,
        )
    report = []
    for t, p in procs.items():
        p.wait(timeout=SECONDS + 120)
        logs[t].close()
        log = (tmp_path / f"{t}.log").read_text(errors="replace")
        done = re.search(r"Done (\d+) runs in (\d+) second", log)
        findings = [f.name for f in tmp_path.glob(f"{t}-*")]
        assert p.returncode == 0 and not findings and done, (
            f"{t}: exit {p.returncode}, {findings}\n{log[-3000:]}"
        )
        assert "ERROR: " not in log and "runtime error" not in log, log[-3000:]
        report.append(f"{t}: {int(done[1]):,} executions in {done[2]} s, 0 findings")
    with capsys.disabled():
        print("\n" + "\n".join(report))
