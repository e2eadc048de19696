"""The scenario schema: the typed form of a scenario TOML file (docs/config.md) and the paper's
plant constants (Table 2)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from busr.scenario import comms as comms_model
from busr.scenario.faults import InputFault

# Table 2, per axis surge, sway, heave, yaw: du/dt = a1 u + a2 u^2 + b (tau + Omega)  (eq. 9/19)
TABLE2_A1 = (-11.4387, -11.4506, -11.5714, -0.583)
TABLE2_A2 = (0.0196, 0.0199, 0.0204, 0.001557)
TABLE2_B = (2.3742, 2.3742, 2.4272, 4.7619)

ACTUATOR_MODES = ("ideal", "limited")
AXES = ("u", "v", "w")


@dataclass(frozen=True)
class Sinusoid:
    """amplitude * sin(2 pi t / period + phase) + offset (N)."""

    amplitude: float
    period: float
    phase: float = 0.0
    offset: float = 0.0

    def at(self, t: float | np.ndarray) -> float | np.ndarray:
        return self.amplitude * np.sin(2.0 * math.pi * t / self.period + self.phase) + self.offset


@dataclass(frozen=True)
class RobotConfig:
    position: tuple[float, float, float]
    yaw: float = 0.0
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    disturbance: dict[str, tuple[Sinusoid, ...]] = field(default_factory=dict)  # axis -> terms


@dataclass(frozen=True)
class Trajectory:
    type: str  # "line", "helix" or "rectangle"
    values: dict[str, Any]


@dataclass(frozen=True)
class Config:
    name: str
    description: str
    duration: float
    step: float
    metrics_start: float
    controller: str
    actuators: str
    radius: float
    formation_yaw: float
    hears: tuple[tuple[tuple[int, float], ...], ...]  # per robot i: (j, a_ij > 0), j ascending
    leader: tuple[float, ...]
    trajectory: Trajectory
    adrc: dict[str, tuple[float, float, float]]
    pid: dict[str, tuple[float, float, float]]
    f_max: float
    chi_max: float
    f_x_base: float | None  # None: auto
    f_x_min: float  # auto base: floor of each thruster's horizontal force
    servo_rate: float | None  # limited actuators: servo slew limit (rad/s), None: off
    v_max: float
    pos_limit: float
    vel_limit: float
    yaw_limit: float
    plant_a1: tuple[float, ...]
    plant_a2: tuple[float, ...]
    plant_b: tuple[float, ...]
    robots: tuple[RobotConfig, ...]
    source: str = ""
    faults: tuple[InputFault, ...] = ()  # injected input faults ([[faults]], busr.scenario.faults)
    comms: comms_model.Comms | None = None  # the link model ([comms]); None: ideal links

    @property
    def n(self) -> int:
        return len(self.robots)

    @property
    def steps(self) -> int:
        return int(round(self.duration / self.step))

    def neighbours(self, i: int) -> list[int]:
        """Robots j that robot i hears (a_ij > 0), ascending."""
        return [j for j, _ in self.hears[i]]

    def weight(self, i: int, j: int) -> float:
        """a_ij: the weight with which robot i hears robot j (0 if it does not)."""
        return next((w for k, w in self.hears[i] if k == j), 0.0)

    @property
    def adjacency(self) -> np.ndarray:
        """The n x n weights a_ij."""
        a = np.zeros((self.n, self.n))
        for i, row in enumerate(self.hears):
            for j, w in row:
                a[i, j] = w
        return a

    @property
    def max_neighbours(self) -> int:
        return max(1, max(len(row) for row in self.hears))


