"""The PIL run: the firmware on an emulated target, the float64 plant and the Python reference on
the host, every output and state field compared as raw bits each step.

The closed loop is SIL's (``sil.runner.closed_loop``); the device is the target behind its link
(``LinkDevice``): per step the typed inputs of every robot go to the target as raw bits in one
request, the target steps its own controller state and answers with every output and state
field.  Counts and the first mismatch are reported as by ``busr sil``.
"""

from __future__ import annotations

import dataclasses
import socket
import struct
import subprocess
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import AbstractContextManager, contextmanager
from pathlib import Path

import numpy as np

from busr.analysis.ranges import check_fixed_limits
from busr.control.controller import RobotInputs, RobotParams
from busr.errors import ConfigError
from busr.numeric.backends import Backend
from busr.scenario.schema import Config
from codegen.targets import Target
from pil import glue
from pil.build import FirmwareBuild
from pil.link import Link, LinkError, PipeStream, SocketStream
from pil.toolchain import require
from sil.layout import WireLayout, wire_layout
from sil.result import RunResult
from sil.runner import closed_loop

BOOT_TIMEOUT = 60.0  # s until the target answers hello (QEMU start-up on a loaded machine)
_HELLO = struct.Struct("<BBBBHHI")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


ICOUNT_SHIFT = 3
"""QEMU's emulated clock for the Cortex-M4F: one instruction per 2**3 = 8 ns (125 MIPS, the order
of a 168 MHz M4), counted, not measured on the host (``-icount shift=3``)."""


def icount(image: str) -> tuple[str, ...]:
    """The ``-icount`` option of an image.  The PIL image only answers requests: with
    ``sleep=off`` its clock counts instructions alone (waiting for the next byte takes no
    emulated time), so what it computes and when, as it sees it, is the same on any host at any
    load.  The node images (``fw``, ``onboard``) are real-time devices fed at 50 Hz by the host:
    their emulated clock must be the host's (QEMU's default without ``-icount``); counted
    instructions would run their 100 ms watchdog and heartbeat several times too fast while they
    are busy taking bytes."""
    return ("-icount", f"shift={ICOUNT_SHIFT},sleep=off") if image == "pil" else ()


def qemu_command(
    build: FirmwareBuild, port: int, extra: tuple[str, ...] = (), image: str = "pil"
) -> list[str]:
    """The emulator command line of a build's image (``port``: the STM32's USART1 socket)."""
    if build.target == "stm32f407":
        chardev = f"socket,id=u1,host=127.0.0.1,port={port},server=on,wait=on,nodelay=on"
        return [
            require("stm32f407", compiler=False).emulator,
            "-M", "netduinoplus2",
            "-display", "none",
            "-monitor", "none",
            "-serial", "chardev:u1",
            "-chardev", chardev,
            "-semihosting-config", "enable=on,target=native",
            *icount(image),
            *extra,
            "-kernel", str(build.image(image)),
        ]  # fmt: skip
    tools = require(build.target, compiler=False)
    return [tools.emulator, "-L", tools.sysroot, *extra, str(build.image("jetson")), "--pil"]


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


KIND_NAMES = {0: "f64", 1: "f32", 2: "fixed"}


def hello_numeric(hello: bytes) -> str:
    """The numeric backend a hello reply announces: f64, f32 or qF."""
    _, kind, _, frac, *_ = _HELLO.unpack_from(hello, 1)
    return f"q{frac}" if kind == 2 else KIND_NAMES.get(kind, f"kind {kind}")


def hello_target(hello: bytes) -> str:
    return hello[_HELLO.size + 1 :].decode("ascii", "replace")


def check_hello(hello: bytes, b: Backend, lay: WireLayout, n_robots: int) -> None:
    """The firmware speaks this build's layout and holds enough robots."""
    version, kind, value_bytes, frac, max_robots, _, digest = _HELLO.unpack_from(hello, 1)
    if (kind, value_bytes, frac) != (glue.numeric_kind(b), b.bits_width // 8, getattr(b, "frac_bits", 0)):
        raise LinkError(
            f"the firmware was built for numeric {hello_numeric(hello)}, the run is {b.name}: "
            "build it for this numeric or pass --numeric " + hello_numeric(hello)
        )
    if digest != lay.digest():
        raise LinkError("the firmware's struct layout differs from the host's: rebuild it")
    if n_robots > max_robots:
        raise ConfigError(f"robots: the firmware holds {max_robots} robots, the scenario has {n_robots}")


def neighbour_slots(hello: bytes, b: Backend, first: tuple[int, ...] = ()) -> int:
    """The neighbour slots of an image built elsewhere: the count whose wire layout has the
    hello's layout hash (tried first: ``first``, then 1..1024)."""
    digest = _HELLO.unpack_from(hello, 1)[-1]
    for k in (*first, *range(1, 1025)):
        if wire_layout(b, k).digest() == digest:
            return k
    raise ConfigError(
        f"elf: the image's struct layout (hash {digest:#010x}) is no {b.name} build of this busr "
        "version: export or build it again from this checkout"
    )


def run_pil(
    cfg: Config,
    target: Target,
    b: Backend,
    build: FirmwareBuild,
    controller: str | None = None,
    actuators: str | None = None,
    *,
    max_steps: int | None = None,
    keep_going: bool = False,
    emulator_args: tuple[str, ...] = (),
    progress: Callable[[int, int], None] | None = None,
    around_steps: Callable[[], AbstractContextManager[None]] | None = None,
) -> RunResult:
    """Run scenario ``cfg`` closed loop with the firmware ``build`` of (target, backend), resolved
    once by the caller (``codegen.targets.resolve``), on the target's emulator.

    Stops after the first step with a mismatch unless ``keep_going``.  ``around_steps`` is entered
    once the target has booted and holds its parameters, and left after the last step (e.g. to log
    its execution)."""
    controller = controller or cfg.controller
    actuators = actuators or cfg.actuators
    check_fixed_limits(cfg, b)
    require(target.name, compiler=False)
    if build.numeric != b.name or build.target != target.name:
        raise ValueError(f"build is {build.target} {build.numeric}, run is {target.name} {b.name}")
    if build.max_neighbours is not None:
        _check_slots(cfg, build.max_neighbours)
    t0 = time.perf_counter()
    with target_link(build, Path(build.out) / "emulator.log", emulator_args) as link:
        device = LinkDevice(link, b, build, target.name, first=(cfg.max_neighbours, 8))
        _check_slots(cfg, device.max_neighbours)
        r = closed_loop(
            cfg, b, controller, actuators, device,
            max_steps=max_steps, keep_going=keep_going, progress=progress, around_steps=around_steps,
        )  # fmt: skip
    return dataclasses.replace(r, seconds=time.perf_counter() - t0)  # boot and shutdown included


def _check_slots(cfg: Config, slots: int) -> None:
    if cfg.max_neighbours > slots:
        raise ConfigError(
            f"graph.adjacency: a robot hears {cfg.max_neighbours} neighbours, the firmware has "
            f"{slots} slots (build it with --config)"
        )


class LinkDevice:
    """The firmware on the emulated target behind a handshaken link; it keeps every robot's
    controller state.  A step is one request with every robot's inputs, one reply with every
    robot's outputs and next state (records in robot order)."""

    robot_major = True  # the first mismatch in reply order: robot by robot, outputs then state

    def __init__(
        self, link: Link, b: Backend, build: FirmwareBuild, target: str, first: tuple[int, ...] = ()
    ) -> None:
        self.link = link
        self.b = b
        self.call = f"pil-{target}"
        if build.max_neighbours is None:  # an image built elsewhere (--elf): its hello says
            check_external_hello(link.hello, b, target)
            self.max_neighbours = neighbour_slots(link.hello, b, first)
        else:
            self.max_neighbours = build.max_neighbours
        self.lay = wire_layout(b, self.max_neighbours)
        self.params: Sequence[RobotParams] = ()

    def prepare(self, params: Sequence[RobotParams]) -> None:
        check_hello(self.link.hello, self.b, self.lay, len(params))
        for i, p in enumerate(params):
            self.link.request(b"P" + bytes([i]) + self.lay.params.pack(p))
        self.params = params

    def step(self, k: int, inputs: Sequence[RobotInputs]) -> tuple[np.ndarray, np.ndarray]:
        lay, n = self.lay, len(inputs)
        req = bytearray(b"S" + struct.pack("<IB", k, n))
        for i, inp in enumerate(inputs):
            req += struct.pack("<BH", i, lay.inputs.size) + lay.inputs.pack(inp)
        records = _records(self.link.request(bytes(req)), k, n, lay.result_size)
        osize = lay.outputs.size
        out = np.array([lay.outputs.unpack_bits(rec[:osize]) for rec in records], dtype=np.uint64)
        state = np.array([lay.state.unpack_bits(rec[osize:]) for rec in records], dtype=np.uint64)
        return out, state


def check_external_hello(hello: bytes, b: Backend, target: str) -> None:
    """An image built elsewhere is a PIL image of this target and numeric (ConfigError naming
    what it is instead)."""
    name = hello_target(hello)
    if name != target:
        raise ConfigError(f"elf: the image answers as target {name!r}, not {target} (give --target {name})")
    numeric = hello_numeric(hello)
    if numeric != b.name:
        raise ConfigError(f"elf: the image computes in {numeric}, not {b.name} (--numeric {numeric})")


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
