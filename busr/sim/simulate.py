"""Closed-loop simulation: the float64 plant driven by the reference controller.

Every robot of the run steps through the batch backend (``busr.numeric.batch``) in one call per step,
in a ``busr.sim.world.World``.  A recording backend (``busr.numeric.record.Recorder``: the range analysis,
the op count) steps robot by robot on its scalar backend instead, as ``path="scalar"`` does;
both paths give the same bits (tests/test_batch_closed_loop.py)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from busr.control import frames
from busr.control.controller import RobotOutputs, initial_state, step
from busr.numeric.backends import F64, Backend, Fixed
from busr.numeric.batch import BatchFixed, make_batch
from busr.numeric.lanes import lane, reals, stack
from busr.scenario.faults import apply_to_robot, by_step
from busr.scenario.robot_params import robot_params
from busr.scenario.schema import AXES, Config
from busr.scenario.trajectory import leader_state
from busr.sim.links import Links
from busr.sim.plant import Plant, StateLimits
from busr.sim.sensors import make_inputs
from busr.sim.world import World, initial_plant_state, thruster_forces

PATHS = ("batch", "scalar")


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
    first_saturation: str | None = None  # the function of the first clipped op
    neighbours_used: np.ndarray | None = None  # (N, n) neighbours whose message eq. 23 used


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
_B64 = make_batch(_F64)


def reference_positions(cfg: Config, leader_pos: list[float]) -> np.ndarray:
    """(n, 3) float64 virtual-structure references (eq. 21-22) for the metrics."""
    c, s = math.cos(cfg.formation_yaw), math.sin(cfg.formation_yaw)
    vertices = np.array([frames.vertex_offset(cfg.radius, i, cfg.n) for i in range(cfg.n)])
    ref = frames.vs_reference(_B64, c, s, [vertices[:, 0], vertices[:, 1]], leader_pos)
    return np.stack([np.broadcast_to(v, (cfg.n,)) for v in ref], axis=1)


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
    path: str | None = None,
) -> SimResult:
    """Run the scenario closed loop with backend ``b``.

    ``actuator_path`` carries the commands to the plant (default: unchanged; the CAN bus
    stream puts the protocol's encode, bus and receiver in between).  ``path``: ``batch``
    (every robot in one batch call per step, the default) or ``scalar`` (robot by robot;
    always so for a recording backend).  A fixed-point ``b`` gets the run's saturation count
    (``b.saturations``, ``b.first_saturation``) as a scalar run would leave it."""
    controller = controller or cfg.controller
    actuators = actuators or cfg.actuators
    path = path or ("scalar" if b.recording is not None else "batch")
    if path not in PATHS:
        raise ValueError(f"path must be one of {PATHS}, got {path!r}")
    rec = _Record(cfg)
    out_path = actuator_path or DirectActuators(b)
    if path == "scalar":
        _scalar_loop(cfg, b, controller, actuators, rec, out_path, progress)
    else:
        _batch_loop(cfg, b, controller, actuators, rec, out_path, progress)
    return rec.result(cfg, b, controller, actuators)


class _Record:
    """What a run records at each control instant."""

    FIELDS = (("pos", 3), ("ref", 3), ("vel_desired", 3), ("tau", 3), ("achieved", 3), ("force", 3),
              ("thrust", 4), ("servo", 4))  # fmt: skip

    def __init__(self, cfg: Config) -> None:
        n_steps, n = cfg.steps, cfg.n
        self.arrays = {k: np.zeros((n_steps, n, d)) for k, d in self.FIELDS}
        self.yaw = np.zeros((n_steps, n))
        self.sat = np.zeros((n_steps, n), dtype=np.int64)
        self.fault = np.zeros((n_steps, n), dtype=np.int64)
        self.used = np.zeros((n_steps, n), dtype=np.int64)

    def plant(self, k: int, cfg: Config, x: np.ndarray, lp: list[float]) -> None:
        self.arrays["pos"][k] = x[:, 0:3]
        self.arrays["ref"][k] = reference_positions(cfg, lp)
        self.yaw[k] = x[:, 3]

    def result(self, cfg: Config, b: Backend, controller: str, actuators: str) -> SimResult:
        a = self.arrays
        return SimResult(
            cfg, b.name, controller, actuators, np.arange(cfg.steps) * cfg.step, a["pos"], self.yaw, a["ref"],
            a["vel_desired"], a["tau"], a["achieved"], a["force"], a["thrust"], a["servo"], self.sat,
            self.fault, getattr(b, "saturations", 0), getattr(b, "first_saturation", None), self.used,
        )  # fmt: skip


def _scalar_loop(
    cfg: Config, b: Backend, controller: str, actuators: str, rec: _Record, out_path: Actuators,
    progress: Callable[[int, int], None] | None,
) -> None:  # fmt: skip
    params = [robot_params(cfg, b, i, controller, actuators) for i in range(cfg.n)]
    links = Links([cfg])
    states = [initial_state(b) for _ in range(cfg.n)]
    limits = StateLimits(cfg.pos_limit, cfg.vel_limit)
    plant = Plant(cfg.plant_a1, cfg.plant_a2, cfg.plant_b, disturbance_function(cfg), limits)
    x = initial_plant_state(cfg)
    n_steps, n, h = cfg.steps, cfg.n, cfg.step
    tf = b.to_float
    by_step_k = by_step(cfg.faults)
    for k in range(n_steps):
        t = k * h
        lp, lv = leader_state(cfg.trajectory, t)
        rec.plant(k, cfg, x, lp)
        outputs = []
        faults = by_step_k.get(k, ())
        got = links.receive(k, x[:, 0:3])
        for i in range(n):
            heard = len(params[i].neighbour_weight)
            raw = (x[i, 0:3], x[i, 3], x[i, 4:7], lp, lv, got.payload[i, :heard])
            inp = make_inputs(
                b,
                *apply_to_robot(faults, i, *raw) if faults else raw,
                got.age[i, :heard],
                got.valid[i, :heard],
            )
            out, states[i] = step(b, params[i], states[i], inp)
            outputs.append(out)
            rec.used[k, i] = out.neighbours_used
            for name in ("vel_desired", "tau", "achieved", "thrust", "servo"):
                rec.arrays[name][k, i] = [tf(v) for v in getattr(out, name)]
            rec.sat[k, i] = out.saturation
            rec.fault[k, i] = out.fault
        links.sent_errors(k, np.array([[tf(v) for v in o.error] for o in outputs]))
        thrust, servo = out_path.apply(k, t, outputs)
        tau = thruster_forces(np.asarray(thrust, dtype=float), np.asarray(servo, dtype=float))
        rec.arrays["force"][k] = tau
        x = plant.step(x, np.concatenate([tau, np.zeros((n, 1))], axis=1), t, h)
        if progress is not None:
            progress(k + 1, n_steps)


def _batch_loop(
    cfg: Config, b: Backend, controller: str, actuators: str, rec: _Record, out_path: Actuators,
    progress: Callable[[int, int], None] | None,
) -> None:  # fmt: skip
    n, n_steps = cfg.n, cfg.steps
    bb = make_batch(b, n)
    params = stack(bb, [robot_params(cfg, b, i, controller, actuators) for i in range(n)])
    state = initial_state(bb)
    world = World([cfg], limits=True)
    direct = isinstance(out_path, DirectActuators)
    for k in range(n_steps):
        if isinstance(bb, BatchFixed):
            bb.tick = k
        m = world.measurements(k)
        lp = [float(v) for v in m.leader_pos[0]]
        rec.plant(k, cfg, world.x, lp)
        out, state = step(bb, params, state, world.batch_inputs(bb, m))
        for name in ("vel_desired", "tau", "achieved", "thrust", "servo"):
            rec.arrays[name][k] = np.stack([reals(bb, v, n) for v in getattr(out, name)], axis=1)
        rec.sat[k] = np.broadcast_to(out.saturation, (n,))
        rec.fault[k] = np.broadcast_to(out.fault, (n,))
        rec.used[k] = np.broadcast_to(out.neighbours_used, (n,))
        if world.links.wants_errors:
            world.broadcast(k, np.stack([reals(bb, v, n) for v in out.error], axis=1))
        if direct:
            thrust, servo = rec.arrays["thrust"][k], rec.arrays["servo"][k]
        else:
            thrust, servo = out_path.apply(k, k * cfg.step, [lane(out, i, bb) for i in range(n)])
        tau = thruster_forces(np.asarray(thrust, dtype=float), np.asarray(servo, dtype=float))
        rec.arrays["force"][k] = tau
        diverged = world.step(k, tau)
        if diverged:
            raise diverged[0]
        if progress is not None:
            progress(k + 1, n_steps)
    if isinstance(bb, BatchFixed) and isinstance(b, Fixed):
        b.saturations += bb.saturations
        if b.first_saturation is None:
            b.first_saturation = bb.first_saturation
