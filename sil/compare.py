"""The bit-exact comparator: outputs and state of C and Python as raw bit patterns."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from busr.control.controller import RobotOutputs, RobotState, named_fields
from busr.numeric.backends import Backend
from sil import layout as structs
from sil.layout import Scalar, real_dtype, scalars, uint_dtype

INT_MASK = 0xFFFFFFFF


@dataclass(frozen=True)
class Mismatch:
    """The first value that differed, with both bit patterns and values."""

    scenario: str
    numeric: str
    controller: str
    actuators: str
    robot: int
    step: int
    field: str  # e.g. "outputs.thrust[2]"
    c_bits: str
    python_bits: str
    c_value: float | int
    python_value: float | int

    def describe(self) -> str:
        return (
            f"{self.scenario} {self.numeric} {self.controller} {self.actuators}: robot {self.robot}, "
            f"step {self.step}, {self.field}: C {self.c_bits} ({self.c_value!r}) != "
            f"Python {self.python_bits} ({self.python_value!r})"
        )

    def to_dict(self) -> dict:
        return asdict(self)


class StructComparator:
    """Flattens one struct of C (numpy bit view) and Python (dataclass) into rows of raw bits."""

    def __init__(self, b: Backend, s: structs.Struct, label: str, max_neighbours: int) -> None:
        self.b = b
        self.label = label
        self.flat: list[Scalar] = scalars(s, max_neighbours)
        self.names = [f.name for f in self.flat]
        self.real_idx = np.array([k for k, f in enumerate(self.flat) if f.real], dtype=np.intp)
        self.int_idx = np.array([k for k, f in enumerate(self.flat) if not f.real], dtype=np.intp)
        self.real_t = real_dtype(b)
        self.uint_t = uint_dtype(b)
        self.fields = [f.name for f in s.fields]
        self.width = 2 * np.dtype(self.uint_t).itemsize

    def check_names(self, obj: RobotOutputs | RobotState) -> None:
        """The C struct and the Python dataclass name the same scalars in the same order."""
        py = [name for name, _ in named_fields(obj)]
        if py != self.names:
            raise RuntimeError(f"{self.label}: C fields {self.names} != Python fields {py}")

    def c_rows(self, bits: np.ndarray) -> np.ndarray:
        """(n, values) uint64 raw bits of the C structs (a bits view)."""
        return bit_rows(bits, self.fields)

    def python_row(self, obj: RobotOutputs | RobotState) -> np.ndarray:
        """uint64 raw bits of one Python struct, in C field order."""
        values = [v for _, v in named_fields(obj)]
        row = np.empty(len(values), dtype=np.uint64)
        reals = np.array([values[k] for k in self.real_idx], dtype=self.real_t).view(self.uint_t)
        row[self.real_idx] = reals
        row[self.int_idx] = [int(values[k]) & INT_MASK for k in self.int_idx]
        return row

    def value(self, k: int, raw: int) -> float | int:
        """The value a raw bit pattern of scalar k stands for."""
        if not self.flat[k].real:
            return raw - (1 << 32) if raw & 0x80000000 else raw
        return self.b.to_float(self.b.from_bits(raw))

    def bits_text(self, k: int, raw: int) -> str:
        width = self.width if self.flat[k].real else 8
        return f"0x{raw:0{width}x}"

    def reals(self, rows: np.ndarray, cols: Sequence[int]) -> np.ndarray:
        """(n, len(cols)) float64: the exact values of real scalars ``cols`` of raw-bit rows."""
        typed = rows[:, cols].astype(self.uint_t).view(self.real_t)
        tf = self.b.to_float
        return np.array([[tf(v) for v in row] for row in typed.tolist()], dtype=np.float64)


def bit_rows(bits: np.ndarray, fields: Sequence[str]) -> np.ndarray:
    """(n, values) uint64 raw bits of n structs (a numpy bits view), fields ``fields`` in order."""
    n = bits.shape[0]
    cols = [bits[name].reshape(n, -1).astype(np.uint64) for name in fields]
    return np.concatenate(cols, axis=1)


def first_mismatch(
    scenario: str,
    controller: str,
    actuators: str,
    step: int,
    compared: Sequence[tuple[StructComparator, np.ndarray, np.ndarray]],
    robot_major: bool = False,
) -> Mismatch | None:
    """The first differing value of one step, or None.

    ``compared``: (comparator, device rows, Python rows) per struct, rows (n, values) of raw
    bits.  The first is searched struct by struct (every robot's outputs before any state), or
    with ``robot_major`` robot by robot (its outputs, then its state)."""
    diffs = [cm != pm for _, cm, pm in compared]
    hits = [(robot, s) for s, d in enumerate(diffs) for robot in np.flatnonzero(d.any(axis=1))]
    if not hits:
        return None
    robot, s = min(hits) if robot_major else min(hits, key=lambda h: (h[1], h[0]))
    robot = int(robot)
    cmp, cm, pm = compared[s]
    idx = int(np.flatnonzero(diffs[s][robot])[0])
    cb, pb = int(cm[robot, idx]), int(pm[robot, idx])
    return Mismatch(
        scenario, cmp.b.name, controller, actuators, robot, step, f"{cmp.label}.{cmp.names[idx]}",
        cmp.bits_text(idx, cb), cmp.bits_text(idx, pb), cmp.value(idx, cb), cmp.value(idx, pb),
    )  # fmt: skip
