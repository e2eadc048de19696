"""The float64 world of one or many runs side by side: lane l is robot i of run r.

Per step k a ``World`` gives every lane's measurements (``measurements``), turns them into
typed controller inputs for a batch backend (``batch_inputs``, the vectorised
``busr.sim.sensors.make_inputs``), and moves every plant one RK4 step under the thrusters' forces
(``step``).  Every float64 operation is the one the scalar code does, in the same order and
element by element, so one run in a world gives the same bits as ``busr.sim.plant.Plant`` with
``busr.sim.sensors``; runs that differ in their step, plant or limits each keep their own.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from busr.control.allocation import SURGE_SIGN, SWAY_SIGN
from busr.control.controller import RobotInputs
from busr.errors import DivergenceError
from busr.numeric.batch import Batch
from busr.numeric.bits_memo import BitsMemo
from busr.scenario.faults import apply_to_arrays, by_step
from busr.scenario.schema import AXES, Config
from busr.scenario.trajectory import leader_state
from busr.sim.links import Links
from busr.sim.plant import Plant, StateLimits, check_state

SQRT2 = math.sqrt(2.0)


def thruster_forces(thrust: np.ndarray, servo: np.ndarray) -> np.ndarray:
    """(n, 3) body forces of (n, 4) thrusts and servo angles (any real dtype, taken exactly as
    float64): ``busr.sim.plant.thruster_force`` robot by robot (numpy's float64 cos and sin are
    libm's, checked by the tests)."""
    thrust_t = np.ascontiguousarray(thrust.T, dtype=np.float64)
    servo_t = np.ascontiguousarray(servo.T, dtype=np.float64)
    cos, sin = np.cos(servo_t), np.sin(servo_t)
    out = np.zeros((3, thrust.shape[0]))  # rows fu, fv, fw, summed from 0.0 as the scalar code
    fu, fv, fw = out
    for i in range(4):
        fx = thrust_t[i] * cos[i]
        fu += SURGE_SIGN[i] * fx
        fv += SWAY_SIGN[i] * fx
        fw += thrust_t[i] * sin[i]
    fu /= SQRT2
    fv /= SQRT2
    return out.T  # (n, 3), each force a contiguous row underneath


def wrap_angles(a: np.ndarray) -> np.ndarray:
    """``busr.sim.sensors.wrap_angle`` elementwise (fmod is exact; non-finite values pass)."""
    with np.errstate(invalid="ignore"):
        w = np.fmod(np.fmod(a + math.pi, 2.0 * math.pi) + 2.0 * math.pi, 2.0 * math.pi) - math.pi
    return np.where(np.isfinite(a), w, a)


@dataclass
class Measurements:
    """One step's float64 measurements and messages of every lane (what a robot's sensors and
    radio give it).  Some are views of the world's state or broadcasts of one leader's, so
    read-only: fault injection edits copies before they are typed."""

    pos: np.ndarray  # (L, 3)
    yaw: np.ndarray  # (L,)
    vel: np.ndarray  # (L, 3)
    leader_pos: np.ndarray  # (L, 3)
    leader_vel: np.ndarray  # (L, 3)
    neighbour_pos: np.ndarray  # (L, K, 3) last message received, zero in unused slots
    neighbour_age: np.ndarray  # (L, K) its age (s)
    neighbour_valid: np.ndarray  # (L, K) 1: received, 0: none yet (or an unused slot)


class _Disturbances:
    """Every lane's current forces (sum of sinusoids per axis), terms added in config order."""

    def __init__(self, cfgs: Sequence[Config], lanes: int) -> None:
        self.lanes = lanes
        rows: list[tuple[int, int, int, float, float, float, float]] = []
        lane = 0
        for cfg in cfgs:
            for r in cfg.robots:
                for a, axis in enumerate(AXES):
                    for rank, s in enumerate(r.disturbance.get(axis, ())):
                        rows.append((rank, lane, a, s.amplitude, s.period, s.phase, s.offset))
                lane += 1
        self.ranks = []
        for rank in sorted({row[0] for row in rows}):
            sel = [row for row in rows if row[0] == rank]
            cols = list(zip(*sel, strict=True))
            self.ranks.append(
                (np.array(cols[1]), np.array(cols[2]), *(np.array(c, dtype=float) for c in cols[3:]))
            )

    def __call__(self, t: float | np.ndarray) -> np.ndarray | None:
        """(L, 4) forces at t, or None where no lane has a current (nothing to add)."""
        if not self.ranks:
            return None
        out = np.zeros((self.lanes, 4))
        for lane, axis, amp, period, phase, offset in self.ranks:
            tl = t[lane] if isinstance(t, np.ndarray) else t
            out[lane, axis] += amp * np.sin(2.0 * math.pi * tl / period + phase) + offset
        return out


def _per_lane(values: Sequence[Sequence[float]], counts: Sequence[int]) -> np.ndarray:
    """(4,) when every run has the same coefficients, else (L, 4)."""
    if all(tuple(v) == tuple(values[0]) for v in values):
        return np.asarray(values[0], dtype=float)
    return np.repeat(np.asarray(values, dtype=float), counts, axis=0)


class World:
    """The plants of runs ``cfgs``, stepped together.  ``limits``: a step beyond a run's
    ``limits.position`` / ``limits.velocity`` is a divergence (as in ``busr sim``); otherwise
    only a non-finite state is (as in SIL)."""

    def __init__(self, cfgs: Sequence[Config], limits: bool = True) -> None:
        self.cfgs = list(cfgs)
        counts = [c.n for c in self.cfgs]
        self.start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self.lanes = int(self.start[-1])
        self.run_of = np.repeat(np.arange(len(self.cfgs)), counts)
        self.limits = limits
        self.xt = np.ascontiguousarray(np.concatenate([initial_plant_state(c) for c in self.cfgs]).T)
        self.links = Links(self.cfgs)
        self.k_slots = self.links.k_slots
        steps = {c.step for c in self.cfgs}
        self.h: float | np.ndarray = (
            steps.pop() if len(steps) == 1 else np.repeat([c.step for c in self.cfgs], counts)
        )
        self.plant = Plant(
            _per_lane([c.plant_a1 for c in self.cfgs], counts),
            _per_lane([c.plant_a2 for c in self.cfgs], counts),
            _per_lane([c.plant_b for c in self.cfgs], counts),
            _Disturbances(self.cfgs, self.lanes),
        )
        self.pos_limit = np.repeat([c.pos_limit for c in self.cfgs], counts)[:, None]
        self.vel_limit = np.repeat([c.vel_limit for c in self.cfgs], counts)[:, None]
        self._faults = [by_step(c.faults) for c in self.cfgs]
        self._wrap = BitsMemo(wrap_angles)

    @property
    def x(self) -> np.ndarray:
        """(L, 8) state of every lane: a view of ``xt``, the (8, L) state the plant steps (every
        state variable one contiguous row)."""
        return self.xt.T

    def time(self, k: int) -> float | np.ndarray:
        """t_k of every run (a float when they share the step)."""
        return k * self.h

    def leader(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(R, 3) leader positions and velocities of every run at its t_k."""
        pv = [leader_state(c.trajectory, k * c.step) for c in self.cfgs]
        return np.array([p for p, _ in pv]), np.array([v for _, v in pv])

    def measurements(self, k: int) -> Measurements:
        lp, lv = self.leader(k)
        x = self.x
        got = self.links.receive(k, x[:, 0:3])
        nb = got.payload
        if len(self.cfgs) == 1:  # one leader for every lane: read-only broadcast views
            lp_l, lv_l = np.broadcast_to(lp[0], (self.lanes, 3)), np.broadcast_to(lv[0], (self.lanes, 3))
        else:
            lp_l, lv_l = lp[self.run_of], lv[self.run_of]
        m = Measurements(x[:, 0:3], x[:, 3], x[:, 4:7], lp_l, lv_l, nb, got.age, got.valid)
        faulty = [(r, f[k]) for r, f in enumerate(self._faults) if k in f]
        if faulty:
            arrays = {
                "pos": m.pos.copy(),
                "yaw": m.yaw.copy(),
                "vel": m.vel.copy(),
                "leader_pos": m.leader_pos.copy(),
                "leader_vel": m.leader_vel.copy(),
                "neighbour_pos": nb,
                "neighbour_age": got.age,
                "neighbour_valid": got.valid,
            }
            for r, faults in faulty:
                apply_to_arrays(faults, int(self.start[r]), arrays)
            m = Measurements(**arrays)
        return m

    def batch_inputs(self, b: Batch, m: Measurements) -> RobotInputs:
        """Typed inputs of every lane (``busr.sim.sensors.make_inputs``, vectorised): every
        measurement a row of one (values, lanes) array typed in one conversion, so each input is
        a contiguous row."""
        uniform = len(self.cfgs) == 1 and not self.cfgs[0].faults  # one leader: scalars of the batch
        k = self.k_slots
        rows = [m.pos.T, self._wrap(m.yaw)[None], m.vel.T]
        if not uniform:
            rows += [m.leader_pos.T, m.leader_vel.T]
        rows += [m.neighbour_pos.reshape(self.lanes, 3 * k).T, m.neighbour_age.T]
        typed = b.from_input(np.concatenate(rows))
        if uniform:
            f = b.from_input
            leader_pos = [f(float(m.leader_pos[0, i])) for i in range(3)]
            leader_vel = [f(float(m.leader_vel[0, i])) for i in range(3)]
            nb = 7
        else:
            leader_pos, leader_vel = list(typed[7:10]), list(typed[10:13])
            nb = 13
        return RobotInputs(
            pos=list(typed[0:3]),
            yaw=typed[3],
            vel=list(typed[4:7]),
            leader_pos=leader_pos,
            leader_vel=leader_vel,
            neighbour_pos=[list(typed[nb + 3 * j : nb + 3 * j + 3]) for j in range(k)],
            neighbour_age=list(typed[nb + 3 * k : nb + 4 * k]),
            neighbour_valid=[m.neighbour_valid[:, j] for j in range(k)],
        )

    def broadcast(self, k: int, error: np.ndarray) -> None:
        """The controllers' errors (L, 3) at step k: the error method's messages (``busr.sim.links``)."""
        self.links.sent_errors(k, error)

    def step(self, k: int, tau: np.ndarray) -> dict[int, DivergenceError]:
        """One RK4 step of every plant under body forces ``tau`` (L, 3); returns the runs that
        diverged (run index -> the error a single run would raise)."""
        forces_t = np.zeros((4, self.lanes))
        forces_t[0:3] = tau.T
        nxt_t = self.plant.rk4(self.xt, forces_t, self.time(k), self.h)
        self.xt = nxt_t
        bad = ~np.logical_and.reduce(np.isfinite(nxt_t), axis=0)
        if self.limits:
            with np.errstate(invalid="ignore"):
                bad |= np.logical_or.reduce(np.abs(nxt_t[0:3]) > self.pos_limit.T, axis=0)
                bad |= np.logical_or.reduce(np.abs(nxt_t[4:7]) > self.vel_limit.T, axis=0)
        if not bad.any():
            return {}
        out = {}
        for r in np.unique(self.run_of[bad]):
            c = self.cfgs[r]
            s, e = self.start[r], self.start[r + 1]
            limits = StateLimits(c.pos_limit, c.vel_limit) if self.limits else None
            try:
                check_state(nxt_t[:, s:e].T, k + 1, k * c.step + c.step, limits)
            except DivergenceError as err:
                out[int(r)] = err
        return out

    def keep_runs(self, keep: Sequence[int]) -> np.ndarray:
        """Drop every run not in ``keep`` (run indices, ascending); returns the kept lanes."""
        lanes = (
            np.concatenate([np.arange(self.start[r], self.start[r + 1]) for r in keep])
            if keep
            else np.zeros(0, dtype=np.int64)
        )
        cfgs = [self.cfgs[r] for r in keep]
        counts = [c.n for c in cfgs]
        self.cfgs = cfgs
        self.start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self.lanes = int(self.start[-1])
        self.run_of = np.repeat(np.arange(len(cfgs)), counts)
        self.xt = np.ascontiguousarray(self.xt[:, lanes])
        self.links.keep(lanes, keep)
        if isinstance(self.h, np.ndarray):
            self.h = self.h[lanes]
        p = self.plant
        self.plant = Plant(
            p.a1[lanes] if p.a1.ndim == 2 else p.a1,
            p.a2[lanes] if p.a2.ndim == 2 else p.a2,
            p.b[lanes] if p.b.ndim == 2 else p.b,
            _Disturbances(cfgs, self.lanes),
        )
        self.pos_limit = self.pos_limit[lanes]
        self.vel_limit = self.vel_limit[lanes]
        self._faults = [self._faults[r] for r in keep]
        return lanes


def initial_plant_state(cfg: Config) -> np.ndarray:
    """The plant states (n, 8) at t = 0: position, yaw, velocity, yaw rate 0, per robot."""
    x = np.zeros((cfg.n, 8))
    for i, r in enumerate(cfg.robots):
        x[i, 0:3] = r.position
        x[i, 3] = r.yaw
        x[i, 4:7] = r.velocity
    return x
