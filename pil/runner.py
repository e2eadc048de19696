"""The PIL run: the firmware on an emulated target, the float64 plant and the Python reference on
the host, every output and state field compared as raw bits each step.

Per step k: the plant state becomes every robot's typed inputs through the one shared
conversion (``busr.sensors.make_inputs``); the reference steps each robot; the same raw bits go
to the target in one request; the target steps its own controller state and answers with every
output and state field; both are compared bit for bit and the target's thrusts and servo angles
drive ``busr.plant``.  Counts and the first mismatch are reported as by ``busr sil``.
"""

from __future__ import annotations

import socket
import struct
import subprocess
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, ExitStack, contextmanager
from pathlib import Path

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
from pil import glue
from pil.build import FirmwareBuild, build_firmware
from pil.layout import WireLayout, check_matches_reference, wire_layout
from pil.link import Link, LinkError, PipeStream, SocketStream
from pil.toolchain import require
from sil.compare import Mismatch, StructComparator
from sil.runner import RunResult

BOOT_TIMEOUT = 60.0  # s until the target answers hello (QEMU start-up on a loaded machine)
_HELLO = struct.Struct("<BBBBHHI")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def qemu_command(
    build: FirmwareBuild, port: int, extra: tuple[str, ...] = (), image: str = "pil"
) -> list[str]:
    """The emulator command line of a build's image (``port``: the STM32's USART1 socket)."""
    if build.target == "stm32f407":
        chardev = f"socket,id=u1,host=127.0.0.1,port={port},server=on,wait=on,nodelay=on"
        return [
            require("stm32f407").emulator,
            "-M", "netduinoplus2",
            "-display", "none",
            "-monitor", "none",
            "-serial", "chardev:u1",
            "-chardev", chardev,
            "-semihosting-config", "enable=on,target=native",
            *extra,
            "-kernel", str(build.image(image)),
        ]  # fmt: skip
    return [require("jetson").emulator, *extra, str(build.image("jetson")), "--pil"]


@contextmanager
def target_link(build: FirmwareBuild, log: Path, extra: tuple[str, ...] = ()) -> Iterator[Link]:
    """Start the emulated target and yield a handshaken link; stops the target on exit."""
    port = free_port()
    with log.open("wb") as err:
        if build.target == "stm32f407":
            proc = subprocess.Popen(
                qemu_command(build, port, extra), stdin=subprocess.DEVNULL, stdout=err, stderr=err
            )
            try:
                stream = SocketStream(port, BOOT_TIMEOUT)
            except LinkError:
                proc.kill()
                proc.wait()
                raise
        else:
            proc = subprocess.Popen(
                qemu_command(build, port, extra), stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=err
            )
            stream = PipeStream(proc)
        try:
            link = Link(stream)
            link.handshake(BOOT_TIMEOUT)
            yield link
            link.request(b"Q\x00")
            stream.close()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
        finally:
            stream.close()
            if proc.poll() is None:
                proc.kill()
            proc.wait()


def check_hello(hello: bytes, b: Backend, lay: WireLayout, n_robots: int) -> None:
    """The firmware speaks this build's layout and holds enough robots."""
    version, kind, value_bytes, frac, max_robots, _, digest = _HELLO.unpack_from(hello, 1)
    if (kind, value_bytes, frac) != (glue.numeric_kind(b), b.bits_width // 8, getattr(b, "frac_bits", 0)):
        raise LinkError(f"the firmware was built for another numeric backend than {b.name}")
    if digest != lay.digest():
        raise LinkError("the firmware's struct layout differs from the host's: rebuild it")
    if n_robots > max_robots:
        raise ConfigError(f"robots: the firmware holds {max_robots} robots, the scenario has {n_robots}")


def run_pil(
    cfg: Config,
    target: str,
    numeric: str,
    controller: str | None = None,
    actuators: str | None = None,
    *,
    build: FirmwareBuild | None = None,
    config_file: Path | None = None,
    max_steps: int | None = None,
    keep_going: bool = False,
    emulator_args: tuple[str, ...] = (),
    progress: Callable[[int, int], None] | None = None,
    around_steps: Callable[[], AbstractContextManager[None]] | None = None,
) -> RunResult:
    """Run scenario ``cfg`` closed loop with the firmware of (target, numeric) on its emulator.

    Builds the firmware into a temporary folder unless ``build`` is given.  Stops after the first
    step with a mismatch unless ``keep_going``.  ``around_steps`` is entered once the target has
    booted and holds its parameters, and left after the last step (e.g. to log its execution)."""
    controller = controller or cfg.controller
    actuators = actuators or cfg.actuators
    b = make_backend(numeric)
    check_fixed_limits(cfg, b)
    require(target)
    if build is None:
        with tempfile.TemporaryDirectory(prefix="busr-pil-") as tmp:
            fw = build_firmware(target, numeric, Path(tmp), config_file)
            return run_pil(
                cfg, target, numeric, controller, actuators, build=fw, max_steps=max_steps,
                keep_going=keep_going, emulator_args=emulator_args, progress=progress,
                around_steps=around_steps,
            )  # fmt: skip
    if build.numeric != b.name or build.target != target:
        raise ValueError(f"build is {build.target} {build.numeric}, run is {target} {b.name}")
    if cfg.max_neighbours > build.max_neighbours:
        raise ConfigError(
            f"graph.adjacency: a robot hears {cfg.max_neighbours} neighbours, the firmware has "
            f"{build.max_neighbours} slots (build it with --config)"
        )
    n, h = cfg.n, cfg.step
    n_steps = cfg.steps if max_steps is None else min(cfg.steps, max_steps)
    lay = wire_layout(b, build.max_neighbours)
    params = [robot_params(cfg, b, i, controller, actuators) for i in range(n)]
    neighbours = [cfg.neighbours(i) for i in range(n)]
    states = [initial_state(b) for _ in range(n)]
    cmp_out = StructComparator(b, structs.OUTPUTS, "outputs", build.max_neighbours)
    cmp_state = StructComparator(b, structs.STATE, "state", build.max_neighbours)
    cmp_state.check_names(states[0])
    thrust_at = [cmp_out.names.index(f"thrust[{j}]") for j in range(4)]
    servo_at = [cmp_out.names.index(f"servo[{j}]") for j in range(4)]
    fault_at, sat_at = cmp_out.names.index("fault"), cmp_out.names.index("saturation")
    osize = lay.outputs.size

    plant = Plant(cfg.plant_a1, cfg.plant_a2, cfg.plant_b, disturbance_function(cfg))
    x = initial_plant_state(cfg)
    values = mismatches = faults = saturated = steps_done = 0
    first: Mismatch | None = None
    log = Path(build.out) / "emulator.log"
    t0 = time.perf_counter()
    with target_link(build, log, emulator_args) as link, ExitStack() as stack:
        check_hello(link.hello, b, lay, n)
        for i in range(n):
            link.request(b"P" + bytes([i]) + lay.params.pack(params[i]))
        if around_steps is not None:
            stack.enter_context(around_steps())
        for k in range(n_steps):
            t = k * h
            lp, lv = leader_state(cfg.trajectory, t)
            req = bytearray(b"S" + struct.pack("<IB", k, n))
            py_rows = []
            for i in range(n):
                inp = make_inputs(
                    b, x[i, 0:3], x[i, 3], x[i, 4:7], lp, lv, [x[j, 0:3] for j in neighbours[i]]
                )
                if k == 0 and i == 0:
                    check_matches_reference(params[0], inp)
                out, states[i] = step(b, params[i], states[i], inp)
                if k == 0 and i == 0:
                    cmp_out.check_names(out)
                py_rows.append((cmp_out.python_row(out), cmp_state.python_row(states[i])))
                req += struct.pack("<BH", i, lay.inputs.size) + lay.inputs.pack(inp)
            reply = link.request(bytes(req))
            records = _records(reply, k, n, lay.result_size)
            thrust = np.zeros((n, 4))
            servo = np.zeros((n, 4))
            for i, rec in enumerate(records):
                c_out = np.array(lay.outputs.unpack_bits(rec[:osize]), dtype=np.uint64)
                c_state = np.array(lay.state.unpack_bits(rec[osize:]), dtype=np.uint64)
                for cmp, cm, pm in ((cmp_out, c_out, py_rows[i][0]), (cmp_state, c_state, py_rows[i][1])):
                    values += cm.size
                    diff = cm != pm
                    if diff.any():
                        mismatches += int(diff.sum())
                        if first is None:
                            first = _mismatch(cfg, b, controller, actuators, k, i, cmp, cm, pm, diff)
                faults += int(c_out[fault_at] != 0)
                saturated += int(c_out[sat_at] != 0)
                thrust[i] = [b.to_float(b.from_bits(int(c_out[j]))) for j in thrust_at]
                servo[i] = [b.to_float(b.from_bits(int(c_out[j]))) for j in servo_at]
            steps_done += 1
            if mismatches and not keep_going:
                break
            tau_plant = np.zeros((n, 4))
            for i in range(n):
                tau_plant[i, 0:3] = thruster_force(thrust[i], servo[i])
            x = plant.step(x, tau_plant, t, h)
            if progress is not None:
                progress(k + 1, n_steps)
    return RunResult(
        cfg.name, b.name, controller, actuators, f"pil-{target}", n, steps_done, values, mismatches,
        faults, saturated, time.perf_counter() - t0, first,
    )  # fmt: skip


def _records(reply: bytes, k: int, n: int, size: int) -> list[bytes]:
    """The per-robot result records of a step reply, in robot order."""
    step_no, count = struct.unpack_from("<IB", reply, 1)
    if (step_no, count) != (k, n):
        raise LinkError(f"reply for step {step_no} with {count} robots, expected step {k} with {n}")
    out, pos = [], 6
    for i in range(n):
        robot, length = struct.unpack_from("<BH", reply, pos)
        pos += 3
        if robot != i or length != size:
            raise LinkError(f"step {k}: record of robot {robot} has {length} bytes, expected {size}")
        out.append(reply[pos : pos + length])
        pos += length
    return out


def _mismatch(
    cfg: Config,
    b: Backend,
    controller: str,
    actuators: str,
    k: int,
    robot: int,
    cmp: StructComparator,
    cm: np.ndarray,
    pm: np.ndarray,
    diff: np.ndarray,
) -> Mismatch:
    idx = int(np.argwhere(diff)[0][0])
    cb, pb = int(cm[idx]), int(pm[idx])
    return Mismatch(
        cfg.name, b.name, controller, actuators, robot, k, f"{cmp.label}.{cmp.names[idx]}",
        cmp.bits_text(idx, cb), cmp.bits_text(idx, pb), cmp.value(idx, cb), cmp.value(idx, pb),
    )  # fmt: skip
