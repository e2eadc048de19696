"""Closed-loop SIL of many runs at once: every robot of every run in one batch step per step.

A fleet is a list of runs of one numeric backend (any scenarios, controllers and actuator
modes).  Per step k the runs' plants (``busr.sim.world.World``) give every lane's measurements,
typed once (``World.batch_inputs``); the batch reference (``busr.numeric.batch``) steps every lane and
the C build steps every lane in one ``busr_step_batch`` call (or one ``busr_step`` per lane,
``call="single"``) on the same typed inputs; every output and state scalar of every lane is
compared as raw bits, counted per run; the C's thrusts and servo angles drive the plants.  A
run that ends (its last step, its first mismatch unless ``keep_going``, or a divergence)
leaves the fleet; the others go on.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields

import numpy as np

from busr.control.controller import RobotInputs, RobotOutputs, RobotState, initial_state, step
from busr.errors import DivergenceError
from busr.numeric.backends import make_backend
from busr.numeric.batch import BatchFixed, make_batch
from busr.numeric.lanes import stack, take
from busr.scenario.robot_params import robot_params
from busr.scenario.schema import Config
from busr.sim.world import Measurements, World, thruster_forces
from sil import layout as structs
from sil.build import Build
from sil.compare import Mismatch, StructComparator, bit_rows, first_mismatch
from sil.lane_io import StructColumns
from sil.layout import Layout, pack
from sil.result import OUTPUT_FIELDS, STATE_FIELDS, RunResult, check_call


@dataclass(frozen=True)
class FleetRun:
    """One run of a fleet."""

    cfg: Config
    controller: str
    actuators: str
    max_steps: int | None = None
    label: str = ""  # RunResult.scenario (default: the config's name)

    @property
    def steps(self) -> int:
        return self.cfg.steps if self.max_steps is None else min(self.cfg.steps, self.max_steps)


@dataclass
class FleetOutcome:
    """A run's result, its divergence (if it diverged) and its fixed-point saturations."""

    result: RunResult
    diverged: DivergenceError | None = None
    saturations: int = 0


@dataclass
class _Tally:
    values: int = 0
    mismatches: int = 0
    faults: int = 0
    saturated: int = 0
    steps: int = 0
    first: Mismatch | None = None
    seconds: float = 0.0
    diverged: DivergenceError | None = None
    saturations: int = 0


class CLanes:
    """The C build's structs of every lane, in numpy arrays (``sil.layout``); the reference's
    columns go in and are compared through ``sil.lane_io``."""

    def __init__(self, build: Build, params: Sequence, k_slots: int) -> None:
        self.build = build
        self.layout = Layout(build.ffi, build.max_neighbours)
        self._inputs_io = StructColumns(self.layout, "busr_inputs", structs.INPUTS, slots=k_slots)
        self._outputs_io = StructColumns(self.layout, "busr_outputs", structs.OUTPUTS)
        self._state_io = StructColumns(self.layout, "busr_state", structs.STATE)
        n = len(params)
        self.params = self.layout.array("busr_params", n)
        for i, p in enumerate(params):
            pack(self.params, i, p)
        self.state = self.layout.array("busr_state", n)
        self.inputs = self.layout.array("busr_inputs", n)
        self.outputs = self.layout.array("busr_outputs", n)
        self.py_outputs = self.layout.array("busr_outputs", n)  # the reference's, laid out as the C's
        self.py_state = self.layout.array("busr_state", n)
        self._pointers()
        for i in range(n):
            build.lib.busr_initial_state(self._s + i)

    def _pointers(self) -> None:
        lay = self.layout
        self.n = len(self.params)
        self._p = lay.pointer("busr_params", self.params)
        self._s = lay.pointer("busr_state", self.state)
        self._i = lay.pointer("busr_inputs", self.inputs)
        self._o = lay.pointer("busr_outputs", self.outputs)

    def keep(self, lanes: np.ndarray) -> None:
        self.params = np.ascontiguousarray(self.params[lanes])
        self.state = np.ascontiguousarray(self.state[lanes])
        self.inputs = np.ascontiguousarray(self.inputs[lanes])
        self.outputs = np.ascontiguousarray(self.outputs[lanes])
        self.py_outputs = np.ascontiguousarray(self.py_outputs[lanes])
        self.py_state = np.ascontiguousarray(self.py_state[lanes])
        self._pointers()

    def put_inputs(self, inp: RobotInputs) -> None:
        """The typed batch inputs into the C structs, raw values (the int64 lanes of fixed point
        keep their low 32 bits: they are in range; scalars go to every lane)."""
        self._inputs_io.scatter(self.inputs, inp)

    def step(self, call: str) -> None:
        lib = self.build.lib
        if call == "batch":
            lib.busr_step_batch(self.n, self._p, self._s, self._i, self._o)
        else:
            for i in range(self.n):
                lib.busr_step(self._p + i, self._s + i, self._i + i, self._o + i)

    def put_reference(self, out: RobotOutputs, state: RobotState) -> None:
        """The reference's outputs and next state into structs laid out as the C's (raw values),
        for the rows of a mismatch report."""
        self._outputs_io.scatter(self.py_outputs, out)
        self._state_io.scatter(self.py_state, state)

    def differences(self, out: RobotOutputs, state: RobotState) -> np.ndarray:
        """(lanes,) how many output and state scalars of the reference's ``out`` and ``state``
        differ from the C's, as raw bits."""
        per_lane = np.zeros(self.n, dtype=np.int64)
        self._outputs_io.compare(self.outputs, out, per_lane)
        self._state_io.compare(self.state, state, per_lane)
        return per_lane

    def rows(self, reference: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """(outputs, state) raw-bit rows of the C structs (or the reference's)."""
        lay = self.layout
        out, state = (self.py_outputs, self.py_state) if reference else (self.outputs, self.state)
        return (
            bit_rows(lay.bits_view("busr_outputs", out), OUTPUT_FIELDS),
            bit_rows(lay.bits_view("busr_state", state), STATE_FIELDS),
        )


def run_fleet(
    runs: Sequence[FleetRun],
    numeric: str,
    build: Build,
    *,
    call: str = "batch",
    keep_going: bool = False,
    raise_divergence: bool = True,
    progress: Callable[[int], None] | None = None,
    perturb: Callable[[int, World, object], None] | None = None,
) -> list[FleetOutcome]:
    """Run every run closed loop against the C build ``build``; one outcome per run, in order.

    ``progress(runs)`` is told after every step how many runs it advanced.  A divergence
    raises (``raise_divergence``) or ends that run (its result counts what was compared
    until then).  ``perturb(k, world, m)`` may edit
    step k's measurements ``m`` before they are typed (fault injection)."""
    check_call(call)
    b = make_backend(numeric)
    if build.numeric != b.name:
        raise ValueError(f"build is {build.numeric}, fleet is {b.name}")
    cfgs = [r.cfg for r in runs]
    world = World(cfgs, limits=False)
    if world.k_slots > build.max_neighbours:
        raise ValueError(
            f"a robot hears {world.k_slots} neighbours, the build has {build.max_neighbours} slots"
        )
    scalar_params = [
        robot_params(r.cfg, b, i, r.controller, r.actuators) for r in runs for i in range(r.cfg.n)
    ]
    bb = make_batch(b, world.lanes)
    params = stack(bb, scalar_params)
    state = initial_state(bb)
    c = CLanes(build, scalar_params, world.k_slots)
    cmp_out = StructComparator(b, structs.OUTPUTS, "outputs", build.max_neighbours)
    cmp_state = StructComparator(b, structs.STATE, "state", build.max_neighbours)
    n_values = len(cmp_out.names) + len(cmp_state.names)

    live = list(range(len(runs)))  # fleet run index -> runs index
    tally = [_Tally() for _ in runs]
    t0 = time.perf_counter()
    last = t0
    k = 0
    while live:
        if isinstance(bb, BatchFixed):
            bb.tick = k
        m = world.measurements(k)
        if perturb is not None:
            m = Measurements(**{f.name: np.array(getattr(m, f.name)) for f in fields(m)})  # its own copy
            perturb(k, world, m)
        inp = world.batch_inputs(bb, m)
        c.put_inputs(inp)
        with bb.quiet():
            out, state = step(bb, params, state, inp)
        c.step(call)
        per_lane = c.differences(out, state)
        starts = world.start[:-1]
        per_run = np.add.reduceat(per_lane, starts)
        faults = np.add.reduceat(c.outputs["fault"] != 0, starts)
        saturated = np.add.reduceat(c.outputs["saturation"] != 0, starts)
        ended = []
        for fr, r in enumerate(live):
            t = tally[r]
            s, e = world.start[fr], world.start[fr + 1]
            t.values += n_values * int(e - s)
            t.steps += 1
            t.faults += int(faults[fr])
            t.saturated += int(saturated[fr])
            if per_run[fr]:
                t.mismatches += int(per_run[fr])
                if t.first is None:
                    c.put_reference(out, state)
                    (c_out, c_state), (py_out, py_state) = c.rows(), c.rows(reference=True)
                    compared = ((cmp_out, c_out[s:e], py_out[s:e]), (cmp_state, c_state[s:e], py_state[s:e]))
                    run = runs[r]
                    t.first = first_mismatch(
                        run.label or run.cfg.name, run.controller, run.actuators, k, compared
                    )
                if not keep_going:
                    ended.append(fr)
                    continue
            if t.steps >= runs[r].steps:
                ended.append(fr)
        thrust, servo = c.outputs["thrust"], c.outputs["servo"]
        if isinstance(bb, BatchFixed):  # raw int32: the values; floats widen exactly where they are used
            thrust, servo = bb.to_float(thrust), bb.to_float(servo)
        if world.links.wants_errors:
            world.broadcast(k, bb.to_float(c.outputs["error"]))
        diverged = world.step(k, thruster_forces(thrust, servo))
        for fr, err in diverged.items():
            if raise_divergence:
                raise err
            tally[live[fr]].diverged = err
            if fr not in ended:
                ended.append(fr)
        if progress is not None:
            progress(len(live))
        now = time.perf_counter()
        lanes = np.diff(world.start)  # each run's share of the step: its robots
        share = (now - last) / max(1, int(lanes.sum()))
        for fr, r in enumerate(live):
            tally[r].seconds += share * int(lanes[fr])
        last = now
        if ended:
            for fr in ended:
                if isinstance(bb, BatchFixed):
                    s, e = world.start[fr], world.start[fr + 1]
                    tally[live[fr]].saturations = int(bb.lane_saturations[s:e].sum())
            keep = [fr for fr in range(len(live)) if fr not in ended]
            kept = world.keep_runs(keep)
            params, state = take(params, kept), take(state, kept)
            c.keep(kept)
            if isinstance(bb, BatchFixed):
                bb.take_lanes(kept)
            bb.lanes = world.lanes
            live = [live[fr] for fr in keep]
        k += 1
    return [
        FleetOutcome(
            RunResult(
                r.label or r.cfg.name,
                b.name,
                r.controller,
                r.actuators,
                call,
                r.cfg.n,
                t.steps,
                t.values,
                t.mismatches,
                t.faults,
                t.saturated,
                t.seconds,
                t.first,
            ),
            t.diverged,
            t.saturations,
        )
        for r, t in zip(runs, tally, strict=True)
    ]
