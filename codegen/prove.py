"""``busr prove``'s work: generate the C, write the harnesses, run EVA, collect the alarms.

Everything goes into one output folder, so a user can rerun the analysis by hand: the generated
sources (as ``busr codegen`` writes them), one ``harness_robotN.c`` per robot, ``prove.sh`` with
the exact EVA command lines, each run's log ``eva_robotN.log`` and ``results.json``.
"""

from __future__ import annotations

import os
import subprocess
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from busr.scenario.parse import load_config
from busr.scenario.robot_params import robot_params
from codegen import protocol_gen
from codegen.config_c import parse_robots
from codegen.eva import MACHDEP, Alarm, eva_command, frama_c, parse_log, script
from codegen.generator import GeneratedCode
from codegen.harness import STATE_BOUND, controller_harness
from codegen.protocol_harness import protocol_harness
from codegen.targets import resolve


@dataclass
class RobotProof:
    robot: int  # 1-based
    alarms: list[Alarm]
    terminated: bool
    seconds: float
    label: str = ""

    def __post_init__(self) -> None:
        self.label = self.label or f"robot {self.robot}"

    @property
    def rte_alarms(self) -> list[Alarm]:
        """Possible run-time errors in the generated C (and any alarm in the harness that is not
        one of its assertions)."""
        return [a for a in self.alarms if not (a.in_harness and "assertion" in a.message)]

    @property
    def invariant(self) -> bool:
        """The step left the state inside the invariant (and the outputs finite) on every path,
        with no run-time error on the way."""
        return self.terminated and not self.alarms


@dataclass
class Proof:
    target: str
    numeric: str
    machdep: str
    config: str
    files: list[str]
    robots: list[RobotProof] = field(default_factory=list)
    overridden: list[str] = field(default_factory=list)  # templates from --templates

    @property
    def alarms(self) -> int:
        return sum(len(r.rte_alarms) for r in self.robots)

    @property
    def invariant(self) -> bool:
        return bool(self.robots) and all(r.invariant for r in self.robots)

    def file_alarms(self) -> dict[str, int]:
        """Generated file -> its run-time error alarms over every robot (every file listed)."""
        counts = Counter(a.file for r in self.robots for a in r.rte_alarms)
        out = {f: counts.pop(f, 0) for f in self.files}
        out.update(counts)  # alarms in a harness
        return out

    def to_json(self) -> dict[str, Any]:
        return {
            "target": self.target,
            "numeric": self.numeric,
            "machdep": self.machdep,
            "config": self.config,
            "alarms": self.alarms,
            "files": self.file_alarms(),
            "invariant": self.invariant,
            "seconds": round(sum(r.seconds for r in self.robots), 2),
            "state_bound": STATE_BOUND.get(self.numeric),
            "robots": [
                {
                    "robot": r.robot,
                    "part": r.label,
                    "alarms": len(r.rte_alarms),
                    "invariant": r.invariant,
                    "terminated": r.terminated,
                    "seconds": round(r.seconds, 2),
                    "alarm_list": [
                        {"file": a.file, "line": a.line, "message": a.message, "via": a.via} for a in r.alarms
                    ],
                }
                for r in self.robots
            ],
        }


def prove_controller(
    code: GeneratedCode,
    config: str,
    robots: str,
    controller: str | None,
    actuators: str | None,
    out: Path,
) -> Proof:
    """Write ``code`` and one harness per robot to ``out``, run EVA per robot, read the logs."""
    exe = frama_c()
    tgt, b = resolve(code.target, code.numeric)
    cfg = load_config(Path(config))
    chosen = parse_robots(robots, cfg.n)
    ctrl = controller or cfg.controller
    act = actuators or ("limited" if tgt.name != "host" else cfg.actuators)
    code.write(out)
    sources = [s for s in code.sources if s != "busr_batch.c"]
    machdep = MACHDEP[tgt.name]
    mn = code.manifest["inputs"]["max_neighbours"]
    runs: list[tuple[int, str, str, list[str]]] = []  # robot, entry, log, command
    for i in chosen:
        params = robot_params(cfg, b, i, ctrl, act)
        harness = f"harness_robot{i + 1}.c"
        (out / harness).write_text(controller_harness(b, params, f"busr_config_robot{i + 1}", mn))
        if b.kind == "fixed":
            runs.append(
                (i + 1, "main", f"eva_robot{i + 1}.log", eva_command(machdep, sources, harness, False))
            )
        else:  # accepted inputs: every non-finite float an alarm; refused ones: NaN and inf are inputs
            runs.append(
                (
                    i + 1,
                    "case_0",
                    f"eva_robot{i + 1}_accepted.log",
                    eva_command(machdep, sources, harness, False, "case_0"),
                )
            )
            runs.append(
                (i + 1, "main", f"eva_robot{i + 1}_refused.log", eva_command(machdep, sources, harness, True))
            )
    (out / "prove.sh").write_text(script([(log, cmd) for _, _, log, cmd in runs]))
    proof = Proof(tgt.name, b.name, machdep, Path(config).name, [*sources, *code.headers])
    proof.robots = _run(exe, out, runs)
    return proof


def prove_protocol(out: Path, template_dir: str | None = None) -> Proof:
    """The protocol C (receiver, codec, serial deframer, AES-128/CMAC) with its harness in ``out``."""
    exe = frama_c()
    rendered = protocol_gen.render(Path(template_dir) if template_dir else None)
    out.mkdir(parents=True, exist_ok=True)
    for name, text in rendered.files.items():
        (out / name).write_text(text)
    harness = "harness_protocol.c"
    (out / harness).write_text(protocol_harness(rendered.files["busr_protocol.h"]))
    sources = sorted(n for n in rendered.files if n.endswith(".c"))
    machdep = MACHDEP["stm32f407"]
    runs = [
        (1, "main", "eva_protocol.log", eva_command(machdep, sources, harness, False)),
        (1, "encoders", "eva_encoders.log", eva_command(machdep, sources, harness, True, "encoders")),
    ]
    (out / "prove.sh").write_text(script([(log, cmd) for _, _, log, cmd in runs]))
    proof = Proof("protocol", "-", machdep, "-", [*sources, "busr_protocol.h"])
    proof.robots = _run(exe, out, runs)
    proof.robots[0].label = "receiver (plain, authenticated), codec, deframer, CMAC"
    proof.overridden = rendered.overridden
    return proof


def _run(exe: str, out: Path, runs: list[tuple[int, str, str, list[str]]]) -> list[RobotProof]:
    """Run each (unit, entry, log, command) in ``out``; the units' alarms, verdicts and times."""
    by_unit: dict[int, RobotProof] = {}
    for robot, entry, log, cmd in runs:
        t0 = time.perf_counter()
        done = subprocess.run(
            [exe, *cmd[1:]],
            cwd=out,
            env={**os.environ, "PWD": str(out.resolve())},
            capture_output=True,
            text=True,
        )
        seconds = time.perf_counter() - t0
        text = done.stdout + done.stderr
        (out / log).write_text(text)
        alarms, terminated = parse_log(text, entry)
        if done.returncode != 0:
            alarms.append(Alarm(log, 0, f"frama-c exited with code {done.returncode}", ""))
        r = by_unit.setdefault(robot, RobotProof(robot, [], True, 0.0))
        r.alarms += alarms
        r.terminated = r.terminated and terminated
        r.seconds += seconds
    return list(by_unit.values())
