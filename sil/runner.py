"""The closed loop of SIL and PIL: the float64 plant driven by a controller device, the Python
reference in lockstep on the same typed inputs, every output and state field compared as raw bits.

Per step k (``closed_loop``): the leader reference and every robot's measurements are converted
once by ``busr.sim.sensors.make_inputs``; the reference steps each robot; the device steps all robots
from the same typed inputs and its own state; outputs and next states of both are compared bit
for bit; the device's thrusts and servo angles drive ``busr.sim.plant``.  A ``Device`` is the C build
through cffi (``CDevice``: one batch call, or one call per robot) or the firmware on an emulated
target (``pil.runner.LinkDevice``).  Nothing here computes a controller equation.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager, nullcontext
from typing import Protocol

import numpy as np

from busr.analysis.ranges import check_fixed_limits
from busr.control.controller import RobotInputs, RobotParams, initial_state, step
from busr.errors import ConfigError
from busr.numeric.backends import Backend, make_backend
from busr.scenario.faults import apply_to_robot, by_step
from busr.scenario.robot_params import robot_params
from busr.scenario.schema import Config
from busr.scenario.trajectory import leader_state
from busr.sim.links import Links
from busr.sim.plant import Plant
from busr.sim.sensors import make_inputs
from busr.sim.simulate import disturbance_function
from busr.sim.world import initial_plant_state, thruster_forces
from sil import layout as structs
from sil.build import Build, build_numeric
from sil.compare import Mismatch, StructComparator, bit_rows, first_mismatch
from sil.fleet import FleetRun, run_fleet
from sil.layout import Layout, pack
from sil.result import OUTPUT_FIELDS, STATE_FIELDS, RunResult, check_call

COMMANDS = tuple(f"thrust[{j}]" for j in range(4)) + tuple(f"servo[{j}]" for j in range(4))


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


class Device(Protocol):
    """A controller implementation the closed loop drives: n robots, each with its own state,
    kept by the device.  Results come back as raw bits, rows (n, scalars) of uint64 in
    ``sil.layout.scalars`` order (``codegen.structs.OUTPUTS`` and ``STATE``)."""

    call: str  # RunResult.call: "batch", "single", "pil-<target>"
    max_neighbours: int  # neighbour slots of the build
    robot_major: bool  # first mismatch robot by robot, not every robot's outputs before states

    def prepare(self, params: Sequence[RobotParams]) -> None:
        """Take every robot's parameters and reset its state (once, before the first step)."""
        ...

    def step(self, k: int, inputs: Sequence[RobotInputs]) -> tuple[np.ndarray, np.ndarray]:
        """Step k of every robot: (outputs, next states) as raw-bit rows."""
        ...


class CDevice:
    """The host C build through cffi: all robots in one batch call, or one call per robot."""

    robot_major = False

    def __init__(self, build: Build, call: str = "batch") -> None:
        check_call(call)
        self.build = build
        self.call = call
        self.max_neighbours = build.max_neighbours

    def prepare(self, params: Sequence[RobotParams]) -> None:
        self.c = c = CController(self.build, len(params))
        for i, p in enumerate(params):
            pack(c.params, i, p)
        self._step = c.step_batch if self.call == "batch" else c.step_single

    def step(self, k: int, inputs: Sequence[RobotInputs]) -> tuple[np.ndarray, np.ndarray]:
        c = self.c
        for i, inp in enumerate(inputs):
            pack(c.inputs, i, inp)
        self._step()
        return bit_rows(c.output_bits(), OUTPUT_FIELDS), bit_rows(c.state_bits(), STATE_FIELDS)


def closed_loop(
    cfg: Config,
    b: Backend,
    controller: str,
    actuators: str,
    device: Device,
    *,
    max_steps: int | None = None,
    keep_going: bool = False,
    progress: Callable[[int, int], None] | None = None,
    around_steps: Callable[[], AbstractContextManager[None]] | None = None,
) -> RunResult:
    """Run scenario ``cfg`` closed loop with ``device`` against the reference of backend ``b``.

    Stops after the first step with a mismatch unless ``keep_going``.  ``around_steps`` is
    entered once the device holds its parameters and left after the last step.  ``seconds``
    counts the steps only."""
    n, h = cfg.n, cfg.step
    n_steps = cfg.steps if max_steps is None else min(cfg.steps, max_steps)
    params = [robot_params(cfg, b, i, controller, actuators) for i in range(n)]
    links = Links([cfg])
    states = [initial_state(b) for _ in range(n)]
    cmp_out = StructComparator(b, structs.OUTPUTS, "outputs", device.max_neighbours)
    cmp_state = StructComparator(b, structs.STATE, "state", device.max_neighbours)
    cmp_state.check_names(states[0])
    fault_at, sat_at = cmp_out.names.index("fault"), cmp_out.names.index("saturation")
    commands_at = [cmp_out.names.index(name) for name in COMMANDS]
    error_at = [cmp_out.names.index(f"error[{a}]") for a in range(3)]

    plant = Plant(cfg.plant_a1, cfg.plant_a2, cfg.plant_b, disturbance_function(cfg))
    x = initial_plant_state(cfg)
    fault_steps = by_step(cfg.faults)
    values = mismatches = faults = saturated = steps_done = 0
    first: Mismatch | None = None
    py_out = np.empty((n, len(cmp_out.names)), dtype=np.uint64)
    py_state = np.empty((n, len(cmp_state.names)), dtype=np.uint64)
    device.prepare(params)
    with around_steps() if around_steps is not None else nullcontext():
        t0 = time.perf_counter()
        for k in range(n_steps):
            t = k * h
            lp, lv = leader_state(cfg.trajectory, t)
            inputs = []
            injected = fault_steps.get(k, ())
            got = links.receive(k, x[:, 0:3])
            for i in range(n):
                heard = len(params[i].neighbour_weight)
                raw = (x[i, 0:3], x[i, 3], x[i, 4:7], lp, lv, got.payload[i, :heard])
                inp = make_inputs(
                    b, *apply_to_robot(injected, i, *raw) if injected else raw,
                    got.age[i, :heard], got.valid[i, :heard],
                )  # fmt: skip
                out, states[i] = step(b, params[i], states[i], inp)
                if k == 0 and i == 0:
                    cmp_out.check_names(out)
                py_out[i] = cmp_out.python_row(out)
                py_state[i] = cmp_state.python_row(states[i])
                inputs.append(inp)
            c_out, c_state = device.step(k, inputs)
            values += c_out.size + c_state.size
            steps_done += 1
            differ = int(np.count_nonzero(c_out != py_out)) + int(np.count_nonzero(c_state != py_state))
            if differ:
                mismatches += differ
                if first is None:
                    compared = ((cmp_out, c_out, py_out), (cmp_state, c_state, py_state))
                    first = first_mismatch(cfg.name, controller, actuators, k, compared, device.robot_major)
            faults += int(np.count_nonzero(c_out[:, fault_at]))
            saturated += int(np.count_nonzero(c_out[:, sat_at]))
            if mismatches and not keep_going:
                break
            commands = cmp_out.reals(c_out, commands_at)  # thrusts, then servo angles
            links.sent_errors(k, cmp_out.reals(c_out, error_at))
            tau_plant = np.zeros((n, 4))
            tau_plant[:, 0:3] = thruster_forces(commands[:, 0:4], commands[:, 4:8])
            x = plant.step(x, tau_plant, t, h)
            if progress is not None:
                progress(k + 1, n_steps)
        seconds = time.perf_counter() - t0
    return RunResult(
        cfg.name, b.name, controller, actuators, device.call, n, steps_done, values, mismatches,
        faults, saturated, seconds, first,
    )  # fmt: skip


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
    path: str = "batch",
) -> RunResult:
    """Run scenario ``cfg`` closed loop with the C controller of backend ``numeric``.

    ``path``: the reference steps every robot in one batch step (``batch``, ``sil.fleet``) or
    robot by robot (``scalar``, ``closed_loop``).  Stops after the first step with a mismatch
    unless ``keep_going``."""
    check_call(call)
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
    if path == "batch":
        done = 0

        def advanced(runs: int) -> None:
            nonlocal done
            done += runs
            if progress is not None:
                progress(done, n_steps)

        n_steps = cfg.steps if max_steps is None else min(cfg.steps, max_steps)
        run = FleetRun(cfg, controller, actuators, max_steps)
        return run_fleet([run], numeric, build, call=call, keep_going=keep_going, progress=advanced)[0].result
    return closed_loop(
        cfg, b, controller, actuators, CDevice(build, call),
        max_steps=max_steps, keep_going=keep_going, progress=progress,
    )  # fmt: skip
