"""Instructions per control step per robot on the Cortex-M4F (STM32F407 firmware under QEMU),
for f32 and fixed point, beside the arithmetic operations the algorithm needs, flash, RAM, stack.

QEMU models no cycles, but with ``-singlestep`` every translation block is one instruction and
``-d exec,nochain`` logs each one executed, so the count is exact.  Logging is switched on
through the QEMU monitor after boot and the parameter upload, for a short PIL run of the
straight scenario; per robot-step, the instructions counted are those executed inside
``busr_step`` and everything it calls (between the firmware's ``pil_mark_begin`` and
``pil_mark_end``, outside the caller ``pil_glue_step``).  The operation count comes from the
Python reference run through a counting backend on the same scenario steps: every backend op
(add, sub, mul, div, neg, abs, sqrt, mul_int, round_to_int, min, max, comparisons) is one.

    python benchmarks/target_cost.py [--steps N] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import re
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from busr.numeric import backends as numeric  # noqa: E402
from busr.numeric.record import Recorder, Sink  # noqa: E402
from busr.scenario.files import load_scenario, scenario_path  # noqa: E402
from busr.sim.simulate import simulate  # noqa: E402
from codegen.config_file import read_config_file  # noqa: E402
from codegen.targets import resolve  # noqa: E402
from pil.build import build_firmware  # noqa: E402
from pil.runner import run_pil  # noqa: E402
from pil.toolchain import ToolchainMissingError  # noqa: E402

OPS = ("add", "sub", "mul", "div", "neg", "abs", "sqrt", "mul_int", "round_to_int", "min", "max")
COMPARES = ("lt", "le", "gt", "ge", "eq")
COUNTED = frozenset((*OPS, *COMPARES))
_PC = re.compile(rb"\[[0-9a-f]+/([0-9a-f]+)/")


class CountSink(Sink):
    """Consumer of the recording (``busr.numeric.record``): how many backend ops of each kind ran."""

    def __init__(self) -> None:
        self.counts: Counter = Counter()

    def op(self, name: str, args: tuple, result: object) -> None:
        if name == "is_finite_within":  # |a| <= limit: an abs and a compare
            self.counts["abs"] += 1
            self.counts["le"] += 1
        elif name == "clamp":  # min(max(a, lo), hi)
            self.counts["max"] += 1
            self.counts["min"] += 1
        elif name in COUNTED:
            self.counts[name] += 1


def counting_backend(b: numeric.Backend) -> tuple[numeric.Backend, Counter]:
    """A backend that computes exactly as ``b`` and counts every op it is asked for."""
    sink = CountSink()
    return Recorder(b, sink), sink.counts


def op_count(numeric_name: str, steps: int) -> tuple[float, dict[str, int]]:
    """Backend ops per robot-step of the reference over the first ``steps`` steps of straight."""
    cfg = load_scenario("straight")
    cfg = replace(cfg, duration=steps * cfg.step)
    b, counts = counting_backend(numeric.make_backend(numeric_name))
    simulate(cfg, b)
    return sum(counts.values()) / (steps * cfg.n), dict(counts)


def symbols(elf: Path) -> dict[str, tuple[int, int]]:
    """name -> (address, size) of the functions in ``elf`` (Thumb bit cleared)."""
    out = subprocess.run(
        ["arm-none-eabi-nm", "-S", str(elf)], capture_output=True, text=True, check=True
    ).stdout
    syms = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[2] in "tT":
            syms[parts[3]] = (int(parts[0], 16) & ~1, int(parts[1], 16))
    return syms


def count_steps(log: Path, elf: Path) -> list[int]:
    """Instructions inside busr_step per call, from an exec log."""
    syms = symbols(elf)
    begin, end = syms["pil_mark_begin"][0], syms["pil_mark_end"][0]
    caller_lo, size = syms["pil_glue_step"]
    caller_hi = caller_lo + size
    counts, inside, n = [], False, 0
    with log.open("rb") as f:
        for line in f:
            m = _PC.search(line)
            if not m:
                continue
            pc = int(m.group(1), 16)
            if pc == begin:
                inside, n = True, 0
            elif pc == end:
                if inside:
                    counts.append(n)
                inside = False
            elif inside and not caller_lo <= pc < caller_hi:
                n += 1
    return counts


@contextmanager
def monitor_logging(sock_path: Path) -> Iterator[None]:
    """Switch QEMU's exec log on for the duration of the block (via its monitor)."""
    s = socket.socket(socket.AF_UNIX)
    s.connect(str(sock_path))
    s.settimeout(10)

    def command(text: bytes) -> None:
        s.sendall(text + b"\n")
        buf = b""
        while b"(qemu)" not in buf.rsplit(b"\r\n", 1)[-1]:  # the prompt after the command
            buf += s.recv(4096)

    buf = b""
    while b"(qemu)" not in buf:
        buf += s.recv(4096)
    command(b"log exec,nochain")
    try:
        yield
    finally:
        command(b"log none")
        s.close()


def measure(numeric_name: str, steps: int, tmp: Path) -> dict:
    config = read_config_file(scenario_path("straight"))
    cfg = config.cfg
    target, b = resolve("stm32f407", numeric_name)
    fw = build_firmware(target, b, tmp / numeric_name, config)
    log = tmp / f"exec-{numeric_name}.log"
    sock = tmp / f"monitor-{numeric_name}.sock"
    args = ("-singlestep", "-D", str(log), "-monitor", f"unix:{sock},server=on,wait=off")
    t0 = time.perf_counter()
    r = run_pil(
        cfg, target, b, fw, max_steps=steps, emulator_args=args,
        around_steps=lambda: monitor_logging(sock),
    )  # fmt: skip
    counts = count_steps(log, fw.image("pil"))
    log.unlink()
    ops, by_op = op_count(numeric_name, steps)
    im = fw.images["pil"]
    return {
        "numeric": fw.numeric,
        "robot_steps": len(counts),
        "pil_mismatches": r.mismatches,
        "instructions_per_step": {
            "mean": statistics.fmean(counts),
            "min": min(counts),
            "max": max(counts),
        },
        "ops_per_step": ops,
        "ops_by_kind": by_op,
        "instructions_per_op": statistics.fmean(counts) / ops,
        "flash_bytes": im.flash,
        "ram_bytes": im.ram,
        "stack_bytes": im.stack,
        "stack_with_interrupts_bytes": im.stack_with_irqs,
        "seconds": round(time.perf_counter() - t0, 1),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=10, help="control steps to log (x 3 robots)")
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args()
    rows = []
    try:
        with tempfile.TemporaryDirectory(prefix="busr-cost-") as tmp:
            for name in ("f32", "fixed"):
                rows.append(measure(name, args.steps, Path(tmp)))
    except ToolchainMissingError as e:
        print(f"target_cost: {e}", file=sys.stderr)
        return 3
    print("Cortex-M4F (STM32F407 firmware on QEMU netduinoplus2), straight scenario, per robot-step:")
    head = ("numeric", "instructions (min..max)", "ops", "instr/op", "flash", "RAM", "stack", "robot-steps")
    line = "  {:<7} {:>25} {:>6} {:>8} {:>8} {:>7} {:>6} {:>11}"
    print(line.format(*head))
    for r in rows:
        i = r["instructions_per_step"]
        print(
            line.format(
                r["numeric"],
                f"{i['mean']:.0f} ({i['min']}..{i['max']})",
                f"{r['ops_per_step']:.0f}",
                f"{r['instructions_per_op']:.2f}",
                r["flash_bytes"],
                r["ram_bytes"],
                r["stack_bytes"],
                r["robot_steps"],
            )
        )
    f32, fx = rows
    ratio = fx["instructions_per_step"]["mean"] / f32["instructions_per_step"]["mean"]
    print(f"fixed point / f32 instructions: {ratio:.2f}")
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": rows, "fixed_over_f32": ratio}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
