"""The closed-loop SIL run: the float64 plant driven by the C controller, the Python reference
in lockstep on the same typed inputs, every output and state field compared as raw bits.

Per step k: the leader reference and every robot's measurements are converted once by
``busr.sensors.make_inputs``; the reference steps each robot; the same typed values go into
the C input structs; the C steps all robots (one batch call, or one call per robot); outputs
and next states of both are compared bit for bit; the C thrusts and servo angles drive
``busr.plant``.  Nothing here computes a controller equation.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from busr.controller import initial_state, step
from busr.numeric import Backend, make_backend
from busr.params import Config, ConfigError, robot_params
from busr.plant import Plant, thruster_force
from busr.ranges import check_fixed_limits
from busr.sensors import make_inputs
from busr.simulate import disturbance_function, initial_plant_state
from busr.trajectory import leader_state
from codegen import structs
from sil.build import Build, build_numeric
from sil.compare import Mismatch, StructComparator
from sil.layout import Layout, pack_inputs, pack_params

CALL_MODES = ("batch", "single")


@dataclass
class RunResult:
    """Counts of one SIL run (one scenario, numeric, controller, actuator mode)."""

    scenario: str
    numeric: str
    controller: str
    actuators: str
    call: str
    robots: int
    steps: int
    values_compared: int
    mismatches: int
    fault_steps: int
    saturated_steps: int
    seconds: float
    first_mismatch: Mismatch | None = None

    def to_dict(self) -> dict:
        d = asdict(self)
        d["first_mismatch"] = self.first_mismatch.to_dict() if self.first_mismatch else None
        return d


class CController:
    """The C build stepping n robots whose structs live in numpy arrays."""

    def __init__(self, build: Build, n: int) -> None:
        self.build = build
        self.n = n
        lay = Layout(build.ffi, build.max_neighbours)
        self.layout = lay
        self.params = lay.array("busr_params", n)
        self.state = lay.array("busr_state", n)
        self.inputs = lay.array("busr_inputs", n)
        self.outputs = lay.array("busr_outputs", n)
        self._p = lay.pointer("busr_params", self.params)
        self._s = lay.pointer("busr_state", self.state)
        self._i = lay.pointer("busr_inputs", self.inputs)
        self._o = lay.pointer("busr_outputs", self.outputs)
        self._each = [(self._p + i, self._s + i, self._i + i, self._o + i) for i in range(n)]
        for i in range(n):
            build.lib.busr_initial_state(self._s + i)

    def step_batch(self) -> None:
        self.build.lib.busr_step_batch(self.n, self._p, self._s, self._i, self._o)

    def step_single(self) -> None:
        f = self.build.lib.busr_step
        for p, s, i, o in self._each:
            f(p, s, i, o)

    def output_bits(self) -> np.ndarray:
        return self.layout.bits_view("busr_outputs", self.outputs)

    def state_bits(self) -> np.ndarray:
        return self.layout.bits_view("busr_state", self.state)


def run_sil(
    cfg: Config,
    numeric: str,
    controller: str | None = None,
    actuators: str | None = None,
    *,
    build: Build | None = None,
    call: str = "batch",
    max_steps: int | None = None,
    keep_going: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> RunResult:
    """Run scenario ``cfg`` closed loop with the C controller of backend ``numeric``.

    Stops after the first step with a mismatch unless ``keep_going``."""
    if call not in CALL_MODES:
        raise ConfigError(f"call: expected one of {', '.join(CALL_MODES)}, got {call!r}")
    controller = controller or cfg.controller
    actuators = actuators or cfg.actuators
    b = make_backend(numeric)
    check_fixed_limits(cfg, b)
    build = build or build_numeric(numeric)
    if build.numeric != b.name:
        raise ValueError(f"build is {build.numeric}, run is {b.name}")
    if cfg.max_neighbours > build.max_neighbours:
        raise ConfigError(
            f"graph.adjacency: a robot hears {cfg.max_neighbours} neighbours, the build has "
            f"{build.max_neighbours} slots"
        )
    n, h = cfg.n, cfg.step
    n_steps = cfg.steps if max_steps is None else min(cfg.steps, max_steps)
    params = [robot_params(cfg, b, i, controller, actuators) for i in range(n)]
    neighbours = [cfg.neighbours(i) for i in range(n)]
    states = [initial_state(b) for _ in range(n)]
    c = CController(build, n)
    for i in range(n):
        pack_params(c.params, i, params[i])
    cmp_out = StructComparator(b, structs.OUTPUTS, "outputs", build.max_neighbours)
    cmp_state = StructComparator(b, structs.STATE, "state", build.max_neighbours)
    cmp_state.check_names(states[0])
    c_step = c.step_batch if call == "batch" else c.step_single

    plant = Plant(cfg.plant_a1, cfg.plant_a2, cfg.plant_b, disturbance_function(cfg))
    x = initial_plant_state(cfg)
    values = mismatches = faults = saturated = 0
    first: Mismatch | None = None
    py_out = np.empty((n, len(cmp_out.names)), dtype=np.uint64)
    py_state = np.empty((n, len(cmp_state.names)), dtype=np.uint64)
    t0 = time.perf_counter()
    steps_done = 0
    for k in range(n_steps):
        t = k * h
        lp, lv = leader_state(cfg.trajectory, t)
        for i in range(n):
            inp = make_inputs(b, x[i, 0:3], x[i, 3], x[i, 4:7], lp, lv, [x[j, 0:3] for j in neighbours[i]])
            out, states[i] = step(b, params[i], states[i], inp)
            if k == 0 and i == 0:
                cmp_out.check_names(out)
            py_out[i] = cmp_out.python_row(out)
            py_state[i] = cmp_state.python_row(states[i])
            pack_inputs(c.inputs, i, inp)
        c_step()
        c_out = cmp_out.c_rows(c.output_bits())
        c_state = cmp_state.c_rows(c.state_bits())
        values += c_out.size + c_state.size
        steps_done += 1
        for cmp, cm, pm in ((cmp_out, c_out, py_out), (cmp_state, c_state, py_state)):
            diff = cm != pm
            if diff.any():
                mismatches += int(diff.sum())
                if first is None:
                    first = _first(cfg, b, controller, actuators, k, cmp, cm, pm, diff)
        faults += int(np.count_nonzero(c.outputs["fault"]))
        saturated += int(np.count_nonzero(c.outputs["saturation"]))
        if mismatches and not keep_going:
            break
        thrust, servo = _commands(b, c)
        tau_plant = np.zeros((n, 4))
        for i in range(n):
            tau_plant[i, 0:3] = thruster_force(thrust[i], servo[i])
        x = plant.step(x, tau_plant, t, h)
        if progress is not None:
            progress(k + 1, n_steps)
    return RunResult(
        cfg.name,
        b.name,
        controller,
        actuators,
        call,
        n,
        steps_done,
        values,
        mismatches,
        faults,
        saturated,
        time.perf_counter() - t0,
        first,
    )


def _commands(b: Backend, c: CController) -> tuple[np.ndarray, np.ndarray]:
    """The C thrusts and servo angles as float64 (exact values of the backend type)."""
    tf = b.to_float
    thrust = np.array([[tf(v) for v in row] for row in c.outputs["thrust"].tolist()])
    servo = np.array([[tf(v) for v in row] for row in c.outputs["servo"].tolist()])
    return thrust, servo


def _first(
    cfg: Config,
    b: Backend,
    controller: str,
    actuators: str,
    k: int,
    cmp: StructComparator,
    cm: np.ndarray,
    pm: np.ndarray,
    diff: np.ndarray,
) -> Mismatch:
    robot, idx = (int(v) for v in np.argwhere(diff)[0])
    cb, pb = int(cm[robot, idx]), int(pm[robot, idx])
    return Mismatch(
        cfg.name,
        b.name,
        controller,
        actuators,
        robot,
        k,
        f"{cmp.label}.{cmp.names[idx]}",
        cmp.bits_text(idx, cb),
        cmp.bits_text(idx, pb),
        cmp.value(idx, cb),
        cmp.value(idx, pb),
    )
