"""Injected input faults: a measurement or message replaced at one step (``[[faults]]``).

A fault replaces one float64 input of one robot at one step before it is typed
(``busr.sim.sensors``), so the reference and the C see the same corrupted value: NaN, an infinity,
or a number beyond ``limits`` (a glitching sensor, a corrupted message).  Inputs are named as
in ``busr_inputs``: ``pos[a]``, ``yaw``, ``vel[a]``, ``leader_pos[a]``, ``leader_vel[a]``,
``neighbour_pos[j][a]`` (a = 0, 1, 2 for x, y, z; j the slot of the j-th robot heard).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from busr.errors import ConfigError

INPUTS = ("pos", "yaw", "vel", "leader_pos", "leader_vel", "neighbour_pos")
_NAME = re.compile(
    r"^(pos|vel|leader_pos|leader_vel)\[([0-2])\]$|^(yaw)$|^(neighbour_pos)\[(\d+)\]\[([0-2])\]$"
)


@dataclass(frozen=True)
class InputFault:
    step: int
    robot: int  # 0-based
    input: str  # one of INPUTS
    index: tuple[int, ...]  # () for yaw, (a,) or (slot, a)
    value: float

    @property
    def name(self) -> str:
        return self.input + "".join(f"[{i}]" for i in self.index)

    def to_toml(self) -> dict[str, Any]:
        return {"step": self.step, "robot": self.robot + 1, "input": self.name, "value": self.value}


def parse_faults(raw: Any, n: int, n_heard: Sequence[int]) -> tuple[InputFault, ...]:
    """``[[faults]]`` tables: step (>= 0), robot (1..n), input (a name above), value (any float,
    ``nan``, ``inf`` and ``-inf`` included)."""
    if not isinstance(raw, list):
        raise ConfigError("faults: expected an array of tables ([[faults]])")
    out = []
    for k, t in enumerate(raw):
        where = f"faults[{k}]"
        if not isinstance(t, dict):
            raise ConfigError(f"{where}: expected a table with step, robot, input and value")
        unknown = sorted(set(t) - {"step", "robot", "input", "value"})
        if unknown:
            raise ConfigError(f"{where}.{unknown[0]}: unknown key")
        for key in ("step", "robot", "input", "value"):
            if key not in t:
                raise ConfigError(f"{where}.{key}: missing")
        step, robot, name, value = t["step"], t["robot"], t["input"], t["value"]
        if isinstance(step, bool) or not isinstance(step, int) or step < 0:
            raise ConfigError(f"{where}.step: expected an integer >= 0, got {step!r}")
        if isinstance(robot, bool) or not isinstance(robot, int) or not 1 <= robot <= n:
            raise ConfigError(f"{where}.robot: robots are numbered 1..{n}, got {robot!r}")
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where}.value: expected a number (nan, inf and -inf too), got {value!r}")
        m = _NAME.match(name) if isinstance(name, str) else None
        if m is None:
            raise ConfigError(
                f"{where}.input: expected pos[a], yaw, vel[a], leader_pos[a], leader_vel[a] or "
                f"neighbour_pos[j][a] (a = 0..2), got {name!r}"
            )
        if m.group(1):
            fault = InputFault(step, robot - 1, m.group(1), (int(m.group(2)),), float(value))
        elif m.group(3):
            fault = InputFault(step, robot - 1, "yaw", (), float(value))
        else:
            slot = int(m.group(5))
            if slot >= n_heard[robot - 1]:
                raise ConfigError(
                    f"{where}.input: robot {robot} hears {n_heard[robot - 1]} robots, no slot {slot}"
                )
            fault = InputFault(step, robot - 1, "neighbour_pos", (slot, int(m.group(6))), float(value))
        out.append(fault)
    return tuple(out)


def by_step(faults: Sequence[InputFault]) -> dict[int, list[InputFault]]:
    out: dict[int, list[InputFault]] = {}
    for f in faults:
        out.setdefault(f.step, []).append(f)
    return out


def apply_to_arrays(faults: Sequence[InputFault], lane0: int, arrays: dict[str, np.ndarray]) -> None:
    """Write faults into measurement arrays (``busr.sim.world.Measurements`` fields) of a run whose
    robot 0 is lane ``lane0``."""
    for f in faults:
        arrays[f.input][(lane0 + f.robot, *f.index)] = f.value


def apply_to_robot(
    faults: Sequence[InputFault],
    robot: int,
    pos: Any,
    yaw: float,
    vel: Any,
    leader_pos: Any,
    leader_vel: Any,
    neighbour_pos: Any,
) -> tuple[list[float], float, list[float], list[float], list[float], list[list[float]]]:
    """One robot's float64 inputs (``make_inputs``' arguments) with its faults of this step."""
    vals = {
        "pos": [float(x) for x in pos],
        "vel": [float(x) for x in vel],
        "leader_pos": [float(x) for x in leader_pos],
        "leader_vel": [float(x) for x in leader_vel],
        "neighbour_pos": [[float(x) for x in q] for q in neighbour_pos],
    }
    yaw = float(yaw)
    for f in faults:
        if f.robot != robot:
            continue
        if f.input == "yaw":
            yaw = f.value
        elif f.input == "neighbour_pos":
            vals["neighbour_pos"][f.index[0]][f.index[1]] = f.value
        else:
            vals[f.input][f.index[0]] = f.value
    return vals["pos"], yaw, vals["vel"], vals["leader_pos"], vals["leader_vel"], vals["neighbour_pos"]
