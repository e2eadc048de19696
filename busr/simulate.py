"""Closed-loop simulation: the float64 plant driven by the reference controller."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from busr import frames
from busr.controller import RobotOutputs, initial_state, step
from busr.numeric import F64, Backend
from busr.params import AXES, Config, robot_params
from busr.plant import Plant, StateLimits, thruster_force
from busr.sensors import make_inputs
from busr.trajectory import leader_state


@dataclass
class SimResult:
    """Everything recorded at each control instant t_k (arrays indexed [step, robot, ...])."""

    config: Config
    numeric: str
    controller: str
    actuators: str
    t: np.ndarray  # (N,)
    pos: np.ndarray  # (N, n, 3) inertial position at t_k
    yaw: np.ndarray  # (N, n)
    ref: np.ndarray  # (N, n, 3) virtual-structure reference (float64, for metrics)
    vel_desired: np.ndarray  # (N, n, 3)
    tau: np.ndarray  # (N, n, 3) force demand
    achieved: np.ndarray  # (N, n, 3) controller's B_X F
    force: np.ndarray  # (N, n, 3) force the plant received from the thrusters
    thrust: np.ndarray  # (N, n, 4)
    servo: np.ndarray  # (N, n, 4)
    saturation: np.ndarray  # (N, n) int flags
    fault: np.ndarray  # (N, n) int flags
    fixed_saturations: int  # fixed-point ops that clipped (0 for floats)


def disturbance_function(cfg: Config) -> Callable[[float], np.ndarray]:
    """t -> (n, 4) current forces Omega_f (surge, sway, heave, yaw) of every robot."""
    terms = [[r.disturbance.get(axis, ()) for axis in AXES] for r in cfg.robots]

    def omega(t: float) -> np.ndarray:
        out = np.zeros((cfg.n, 4))
        for i, axes in enumerate(terms):
            for a, axis_terms in enumerate(axes):
                for s in axis_terms:
                    out[i, a] += s.amplitude * math.sin(2.0 * math.pi * t / s.period + s.phase) + s.offset
        return out

    return omega


_F64 = F64()


def reference_positions(cfg: Config, leader_pos: list[float]) -> np.ndarray:
    """(n, 3) float64 virtual-structure references (eq. 21-22) for the metrics."""
    c, s = math.cos(cfg.formation_yaw), math.sin(cfg.formation_yaw)
    return np.array(
        [
            frames.vs_reference(_F64, c, s, frames.vertex_offset(cfg.radius, i, cfg.n), leader_pos)
            for i in range(cfg.n)
        ]
    )


def initial_plant_state(cfg: Config) -> np.ndarray:
    x = np.zeros((cfg.n, 8))
    for i, r in enumerate(cfg.robots):
        x[i, 0:3] = r.position
        x[i, 3] = r.yaw
        x[i, 4:7] = r.velocity
    return x


class Actuators(Protocol):
    """What turns the controllers' outputs into the thrust and servo angles the plant gets."""

    def apply(self, k: int, t: float, outputs: list[RobotOutputs]) -> tuple[np.ndarray, np.ndarray]:
        """(n, 4) thrusts (N) and (n, 4) servo angles (rad) acting over [t_k, t_k+1]."""
        ...


class DirectActuators:
    """The allocated commands reach the thrusters unchanged."""

    def __init__(self, b: Backend) -> None:
        self.b = b

    def apply(self, k: int, t: float, outputs: list[RobotOutputs]) -> tuple[np.ndarray, np.ndarray]:
        tf = self.b.to_float
        thrust = np.array([[tf(v) for v in o.thrust] for o in outputs])
        servo = np.array([[tf(v) for v in o.servo] for o in outputs])
        return thrust, servo


def simulate(
    cfg: Config,
    b: Backend,
    controller: str | None = None,
    actuators: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    actuator_path: Actuators | None = None,
) -> SimResult:
    """Run the scenario closed loop with backend ``b``.

    ``actuator_path`` carries the commands to the plant (default: unchanged; the CAN bus
    stream puts the protocol's encode, bus and receiver in between)."""
    controller = controller or cfg.controller
    actuators = actuators or cfg.actuators
    params = [robot_params(cfg, b, i, controller, actuators) for i in range(cfg.n)]
    neighbours = [cfg.neighbours(i) for i in range(cfg.n)]
    states = [initial_state(b) for _ in range(cfg.n)]
    limits = StateLimits(cfg.pos_limit, cfg.vel_limit)
    plant = Plant(cfg.plant_a1, cfg.plant_a2, cfg.plant_b, disturbance_function(cfg), limits)
    x = initial_plant_state(cfg)
    n_steps, n, h = cfg.steps, cfg.n, cfg.step
    rec = {
        k: np.zeros((n_steps, n, d))
        for k, d in (
            ("pos", 3),
            ("ref", 3),
            ("vel_desired", 3),
            ("tau", 3),
            ("achieved", 3),
            ("force", 3),
            ("thrust", 4),
            ("servo", 4),
        )
    }
    yaw = np.zeros((n_steps, n))
    sat = np.zeros((n_steps, n), dtype=np.int64)
    fault = np.zeros((n_steps, n), dtype=np.int64)
    tf = b.to_float
    path = actuator_path or DirectActuators(b)
    for k in range(n_steps):
        t = k * h
        lp, lv = leader_state(cfg.trajectory, t)
        rec["pos"][k] = x[:, 0:3]
        rec["ref"][k] = reference_positions(cfg, lp)
        yaw[k] = x[:, 3]
        outputs = []
        for i in range(n):
            inp = make_inputs(b, x[i, 0:3], x[i, 3], x[i, 4:7], lp, lv, [x[j, 0:3] for j in neighbours[i]])
            out, states[i] = step(b, params[i], states[i], inp)
            outputs.append(out)
            _record(rec, k, i, out, tf)
            sat[k, i] = out.saturation
            fault[k, i] = out.fault
        thrust, servo = path.apply(k, t, outputs)
        tau_plant = np.zeros((n, 4))
        for i in range(n):
            tau_plant[i, 0:3] = thruster_force(thrust[i], servo[i])
        rec["force"][k] = tau_plant[:, 0:3]
        x = plant.step(x, tau_plant, t, h)
        if progress is not None:
            progress(k + 1, n_steps)
    return SimResult(
        cfg,
        b.name,
        controller,
        actuators,
        np.arange(n_steps) * h,
        rec["pos"],
        yaw,
        rec["ref"],
        rec["vel_desired"],
        rec["tau"],
        rec["achieved"],
        rec["force"],
        rec["thrust"],
        rec["servo"],
        sat,
        fault,
        getattr(b, "saturations", 0),
    )


def _record(rec: dict[str, np.ndarray], k: int, i: int, out: RobotOutputs, tf: Callable) -> None:
    for name in ("vel_desired", "tau", "achieved", "thrust", "servo"):  # as the controller output them
        rec[name][k, i] = [tf(v) for v in getattr(out, name)]
