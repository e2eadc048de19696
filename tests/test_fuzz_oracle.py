"""The fuzz target with an oracle (tests/fuzz/fuzz_auth_oracle.c) on the generated authenticated
receiver, and the mutation test that shows it sees a broken receiver.

The target holds the key, signs its own steps, RESETs and SYNCs, and aborts on a forged
acceptance, a replay, a step applied later than the receiver's timing rule allows, and thrust
while the e-stop is latched.  Deterministic budgets (``-seed=1 -runs=N`` from the same seed
corpus, one process): the receiver as generated survives ``SURVIVE_RUNS`` executions under
AddressSanitizer and UndefinedBehaviorSanitizer; each mutant of the receiver must abort within
``CATCH_RUNS``: a MAC bypass for any MAC whose first byte is 0x5A (every MAC, or only the
AUTH_CMD's), a MAC compared over 5 of its 6 bytes, the freshness check letting the last value
through again, the freshness check not bounded in time (a step held back 4 periods and replayed
applies), the output ignoring the e-stop latch.  The execution counts are printed.

Needs clang with libFuzzer (Debian: ``apt-get install clang libclang-rt-14-dev``); under CI=true a
missing tool fails.
"""

from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

import pytest

from codegen.protocol_gen import write

FUZZ = Path(__file__).parent / "fuzz" / "fuzz_auth_oracle.c"
APT = "clang libclang-rt-14-dev"
SURVIVE_RUNS = 20_000
CATCH_RUNS = 400_000  # the slowest mutant (the AUTH_CMD bypass) is caught in 66,535 with seed 1
MAX_LEN = 512

# mutant -> (file, the line as generated, the line of the mutant)
MUTANTS = {
    "mac-first-byte-0x5A": (
        "busr_rx.c",
        "return busr_mac_equal(want, mac, BUSR_MAC_BYTES);",
        "return busr_mac_equal(want, mac, BUSR_MAC_BYTES) || mac[0] == 0x5Au;",
    ),
    "auth-cmd-mac-first-byte-0x5A": (  # the same bypass on the pair's AUTH_CMD only
        "busr_rx.c",
        "if (pair_mac_ok(st, cfg, can_id, fv[0], s, i, j, data)) {",
        "if (pair_mac_ok(st, cfg, can_id, fv[0], s, i, j, data) || data[2] == 0x5Au) {",
    ),
    "mac-over-5-bytes": (
        "busr_rx.c",
        "return busr_mac_equal(want, mac, BUSR_MAC_BYTES);",
        "return busr_mac_equal(want, mac, BUSR_MAC_BYTES - 1u);",
    ),
    "freshness-last-value-again": (
        "busr_rx.c",
        "if ((d == 0u) || (d >= 0x80000000u)) {",
        "if (d >= 0x80000000u) {",
    ),
    "freshness-unbounded-in-time": (  # the delay attack: a held-back step replayed later applies
        "busr_rx.c",
        "if (late > window) {",
        "if (late > window + 64u) {",
    ),
    "output-ignores-the-latch": (
        "busr_rx.c",
        "return ((st->wd_state == BUSR_WD_ACTIVE) && !st->estop) ? 1 : 0;",
        "return (st->wd_state == BUSR_WD_ACTIVE) ? 1 : 0;",
    ),
}


def _step(deliver: int = 7, seed: int = 0x1234) -> bytes:
    """Op STEP: the host signs a step; ``deliver`` bits: thrust, servo, AUTH_CMD sent now."""
    return bytes([deliver << 3, seed & 0xFF, seed >> 8])


def seeds(corpus: Path) -> None:
    """An honest session (steps, STOP, signed RESET, SYNC, steps in the new session) and an
    attacked one (held-back AUTH_CMD, forged THRUST_CMD and AUTH_CMD, a changed MAC, replays, a changed byte,
    time passing, a whole old step replayed), and a step held back 4 periods and replayed whole."""
    corpus.mkdir(parents=True, exist_ok=True)
    honest = bytes([0x30]) + b"".join(_step(7, 100 + k) for k in range(8))
    honest += bytes([5 | 3 << 3, 6 | 1 << 3]) + b"".join(_step(7, 200 + k) for k in range(4))
    honest += bytes([7 | 1 << 3]) + b"".join(_step(7, 300 + k) for k in range(4))
    attack = bytes([0x30]) + b"".join(_step(7, 10 + k) for k in range(3)) + _step(3, 20)
    attack += bytes([3, 0x23, 1, 0x01])  # MUTATE the held-back AUTH_CMD's first MAC byte
    attack += bytes([2, 0, 0, 0x04, 1, 2, 3, 4, 5, 6])  # FORGE a THRUST_CMD
    attack += bytes([2, 2, 0, 0x04, 0x11, 0x22, 0x33, 0x44, 0x55, 0x66])  # FORGE an AUTH_CMD
    attack += bytes([1, 0x23, 3, 0x22, 3, 0x80, 4, 0x00, 0x10])  # REPLAY, MUTATE, TIME
    attack += _step(7, 30) + bytes([1, 0x00, 1, 0x10, 1, 0x20])  # an old step replayed whole
    delayed = bytes([0x30]) + b"".join(_step(7, 40 + k) for k in range(3)) + _step(0, 50)  # held back
    delayed += bytes([4, 0xE2, 0x04, 1, 0x03, 1, 0x13, 1, 0x23])  # 4 periods later, replayed whole
    (corpus / "honest").write_bytes(honest)
    (corpus / "attack").write_bytes(attack)
    (corpus / "delayed").write_bytes(delayed)


@pytest.fixture(scope="module")
def clang(require_tool) -> str:
    return require_tool("clang", APT)


def build(clang: str, gen: Path, exe: Path, sanitizers: str) -> Path:
    cmd = [clang, "-std=c99", "-g", "-O1", "-Wall", "-Wextra", "-Werror", f"-fsanitize={sanitizers}",
           "-fno-sanitize-recover=all", "-I", str(gen), *map(str, sorted(gen.glob("*.c"))), str(FUZZ),
           "-o", str(exe)]  # fmt: skip
    r = subprocess.run(cmd, capture_output=True, text=True)
    no_runtime = "fuzzer" in r.stderr and ("cannot find" in r.stderr or "unsupported" in r.stderr)
    if r.returncode != 0 and no_runtime:
        msg = f"libFuzzer runtime not found ({r.stderr.strip().splitlines()[-1]}): apt-get install {APT}"
        if os.environ.get("CI") == "true":
            pytest.fail(msg)
        pytest.skip(msg)
    assert r.returncode == 0, f"building {exe.name} failed:\n{r.stderr}"
    return exe


def fuzz(exe: Path, tmp: Path, runs: int) -> tuple[int, int, str]:
    """Exit code, executions done, log of ``runs`` deterministic executions from the seeds."""
    corpus, work = tmp / f"seeds-{exe.name}", tmp / f"corpus-{exe.name}"
    seeds(corpus)
    work.mkdir()
    log = tmp / f"{exe.name}.log"
    with log.open("w") as out:  # a file: a full pipe would stall it
        p = subprocess.run(
            [str(exe), "-seed=1", f"-runs={runs}", f"-max_len={MAX_LEN}", "-timeout=30", "-rss_limit_mb=2048",
             "-use_value_profile=1", "-print_final_stats=1", f"-artifact_prefix={tmp}/{exe.name}-",
             str(work), str(corpus)],
            stdout=out, stderr=subprocess.STDOUT, cwd=tmp, timeout=1800,
        )  # fmt: skip
    text = log.read_text(errors="replace")
    done = re.search(r"stat::number_of_executed_units: (\d+)", text)
    assert done, text[-3000:]
    return p.returncode, int(done[1]), text


def test_the_generated_receiver_survives_the_oracle(clang, tmp_path, capsys) -> None:
    gen = tmp_path / "gen"
    write(gen)
    exe = build(clang, gen, tmp_path / "oracle", "fuzzer,address,undefined")
    code, runs, log = fuzz(exe, tmp_path, SURVIVE_RUNS)
    assert code == 0 and runs == SURVIVE_RUNS, log[-3000:]
    assert "ERROR: " not in log and "runtime error" not in log, log[-3000:]
    with capsys.disabled():
        print(f"\nfuzz_auth_oracle (ASan + UBSan): {runs:,} executions, 0 findings")


@pytest.mark.parametrize("mutant", list(MUTANTS))
def test_the_oracle_catches_a_mutant_receiver(clang, tmp_path, capsys, mutant: str) -> None:
    gen = tmp_path / "gen"
    write(gen)
    name, line, broken = MUTANTS[mutant]
    text = (gen / name).read_text()
    assert text.count(line) == 1, f"{mutant}: the generated {name} no longer holds {line!r}"
    (gen / name).write_text(text.replace(line, broken))
    exe = build(clang, gen, tmp_path / "oracle-mutant", "fuzzer")
    code, runs, log = fuzz(exe, tmp_path, CATCH_RUNS)
    assert code != 0 and "deadly signal" in log and runs < CATCH_RUNS, (
        f"{mutant} survived {runs:,} executions\n{log[-2000:]}"
    )
    oracle = re.search(r"in (?:deliver|check_output|LLVMFuzzerTestOneInput) .*fuzz_auth_oracle\.c:(\d+)", log)
    with capsys.disabled():
        where = f" (oracle line {oracle[1]})" if oracle else ""
        print(f"\nmutant {mutant}: caught after {runs:,} executions{where}")
