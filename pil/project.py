"""What a firmware build is made of: the generated files, the firmware glue, and which
translation units with which defines make each image.

One description for both ways of building: ``busr firmware build`` compiles it in place
(``pil.build``), ``busr firmware export`` writes it out as a CMake / make project
(``pil.export``).  Sources are named by a root and a path: ``gen`` (generated into the build or
the project's ``generated/`` folder) or ``fw`` (the repository's ``firmware/``, copied into the
project's ``firmware/``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from busr.errors import ConfigError
from busr.numeric.backends import Backend
from busr.protocol import spec
from codegen.config_c import CONFIG_FILES
from codegen.config_file import ConfigFile
from codegen.generator import GeneratedCode, generate_for
from codegen.protocol_gen import render as render_protocol
from codegen.targets import Target, check_supported
from pil import boards, glue
from pil.toolchain import FIRMWARE_TARGETS, LINUX_TARGETS
from sil.layout import wire_layout

FIRMWARE_DIR = Path(__file__).resolve().parent.parent / "firmware"
MAX_ROBOTS = 8  # robots one PIL image can hold (the host runs a whole formation on one target)
DEFAULT_ROBOT_ID = 1  # BUSR_ROBOT_ID of a build without --robot


@dataclass(frozen=True)
class Unit:
    """One source file: C (compiled with the target's flags) or assembly (architecture flags)."""

    root: str  # "gen" or "fw"
    path: str  # relative to the root

    @property
    def stem(self) -> str:
        return Path(self.path).stem

    @property
    def is_asm(self) -> bool:
        return self.path.endswith(".s")


@dataclass(frozen=True)
class ImageSpec:
    name: str  # "pil", "fw", "onboard", "jetson"
    file: str  # the linked file: "busr-pil.elf", "busr-jetson"
    units: tuple[Unit, ...]  # on top of the project's common units
    defines: tuple[str, ...]  # for these units
    summary: str


@dataclass
class Project:
    target: Target
    backend: Backend
    code: GeneratedCode  # the controller (and busr_config) of codegen
    generated: dict[str, str]  # every generated file: controller, config, protocol, PIL glue
    max_neighbours: int
    max_robots: int
    layout_hash: int
    defines: tuple[str, ...]  # every unit: the board, BUSR_ROBOT_ID, BUSR_HAVE_CONFIG
    include_dirs: tuple[tuple[str, str], ...]  # (root, path)
    common: tuple[Unit, ...]
    images: tuple[ImageSpec, ...]
    firmware_files: tuple[str, ...]  # every file of firmware/ the build reads (relative)
    linker_script: str | None  # under firmware/
    board: str | None
    robot_id: int
    config_robots: tuple[int, ...]  # 1-based numbers of the robots in busr_config (empty: none)

    @property
    def mcu(self) -> bool:
        return self.target.name == "stm32f407"

    def image(self, name: str) -> ImageSpec:
        return next(im for im in self.images if im.name == name)


def _stm32_images() -> tuple[ImageSpec, ...]:
    fw = "stm32f407/"
    return (
        ImageSpec(
            "pil",
            "busr-pil.elf",
            (Unit("fw", fw + "main_pil.c"), Unit("fw", fw + "semihost.c")),
            ("BUSR_SEMIHOSTING",),
            "PIL server on USART1 (parameters uploaded by the host), semihosting exit (QEMU, debugger)",
        ),
        ImageSpec(
            "fw",
            "busr-fw.elf",
            (Unit("fw", fw + "main.c"), Unit("fw", fw + "semihost.c")),
            (),
            "command node: THRUST_CMD + SERVO_CMD pairs from CAN1 or USART1 to the PWM outputs",
        ),
        ImageSpec(
            "onboard",
            "busr-onboard.elf",
            (Unit("fw", fw + "main.c"), Unit("fw", fw + "onboard.c"), Unit("fw", fw + "semihost.c")),
            ("BUSR_ONBOARD",),
            "on-board controller: inputs over USART1, busr_step at 50 Hz, PWM outputs",
        ),
    )


STM32_BOARD = (
    "vectors.c", "rcc.c", "usart.c", "bxcan.c", "pwm.c", "systick.c", "watchdog.c", "rng.c", "bootlog.c",
    "startup.s",
)  # fmt: skip


def make_project(
    target: Target,
    backend: Backend,
    config: ConfigFile | None = None,
    *,
    robots: str | None = None,
    robot_id: int | None = None,
    board: str | None = None,
    max_robots: int = MAX_ROBOTS,
    perturb: dict[str, int] | None = None,
) -> Project:
    """The build of ``target`` with ``backend``: with ``config`` (the scenario file, read) the
    neighbour slots of its scenario and busr_config with ``robots`` built in (a robot number,
    ``"all"``, or ``"none"``; by default all when the scenario's step is the firmware's control
    period, which is then required).  ``robot_id`` is BUSR_ROBOT_ID (default: the one robot of
    ``robots``, else 1).  ``perturb``: codegen's test hook (constants shifted by raw-bit deltas)."""
    name = target.name
    if name not in FIRMWARE_TARGETS:
        raise ConfigError(f"target: firmware targets are {', '.join(FIRMWARE_TARGETS)}, not {name!r}")
    check_supported(target, backend)
    if not FIRMWARE_DIR.is_dir():
        raise ConfigError(f"firmware: sources not found at {FIRMWARE_DIR} (use a source checkout)")
    if name == "stm32f407":
        board = boards.board(board or boards.DEFAULT_BOARD).name
    elif board is not None:
        raise ConfigError(f"board: boards are for the stm32f407 target, not {name}")
    cfg = config.cfg if config is not None else None
    if cfg is None and robots not in (None, "none"):
        raise ConfigError("robot: needs --config FILE (the scenario the robots come from)")
    if cfg is not None and cfg.n > max_robots:
        raise ConfigError(f"robots: the firmware holds {max_robots} robots, the scenario has {cfg.n}")
    chosen = None if cfg is None or robots == "none" else (robots or "all")
    if chosen is not None and round(cfg.step * 1e6) != spec.CONTROL_PERIOD_US:
        if robots is not None:
            raise ConfigError(
                f"simulation.step: the firmware's control period is {spec.CONTROL_PERIOD_US / 1e6} s, "
                f"the scenario's step is {cfg.step} s"
            )
        chosen = None  # PIL runs any step; only the 50 Hz deployment loop needs the scenario's h
    code = generate_for(target, backend, config, robots=chosen, perturb=perturb)
    numbers: tuple[int, ...] = ()
    if chosen is not None:
        numbers = tuple(range(1, cfg.n + 1)) if chosen == "all" else (int(chosen),)
    if robot_id is None:
        robot_id = numbers[0] if len(numbers) == 1 else DEFAULT_ROBOT_ID
    if not 1 <= robot_id <= spec.MAX_ROBOT:
        raise ConfigError(f"robot: the protocol addresses robots 1..{spec.MAX_ROBOT}, not {robot_id}")

    max_nb = int(code.manifest["inputs"]["max_neighbours"])
    lay = wire_layout(backend, max_nb)
    protocol = render_protocol().files
    generated = {**code.all_files(), **protocol, **glue.render(backend, lay, max_robots)}
    gen_c = [*code.sources, *(n for n in sorted(protocol) if n.endswith(".c")), "pil_glue.c"]
    common = [Unit("gen", n) for n in gen_c] + [Unit("fw", "common/pil_server.c")]

    defines = [f"BUSR_ROBOT_ID={robot_id}u"]
    if numbers:
        defines.append("BUSR_HAVE_CONFIG")
    if name == "stm32f407":
        assert board is not None
        if boards.BOARDS[board].define:
            defines.append(boards.BOARDS[board].define)
        common += [Unit("fw", "common/can_rx_path.c")]
        common += [Unit("fw", f"stm32f407/{s}") for s in STM32_BOARD]
        images = _stm32_images()
        board_dir = "stm32f407"
        extra = [
            "common/can_rx_path.h",
            "stm32f407/board.h",
            "stm32f407/stm32f407_regs.h",
            "stm32f407/onboard.h",
            "stm32f407/stm32f407xg.ld",
            *(f"stm32f407/boards/{name}.h" for name in boards.BOARDS),
        ]
        linker = "stm32f407/stm32f407xg.ld"
    else:
        images = (
            ImageSpec(
                "jetson",
                "busr-jetson",
                (Unit("fw", "jetson/main.c"), Unit("fw", "jetson/link.c")),
                (),
                "the controller on the Jetson: --pil, or --robot N with --can IFACE / --serial DEV",
            ),
        )
        board_dir = "jetson"
        extra = ["jetson/link.h"]
        linker = None
    assert name in LINUX_TARGETS or name == "stm32f407"
    files = {u.path for u in common if u.root == "fw"} | {u.path for im in images for u in im.units}
    files |= {"common/pil_server.h", *extra}
    return Project(
        target=target,
        backend=backend,
        code=code,
        generated=generated,
        max_neighbours=max_nb,
        max_robots=max_robots,
        layout_hash=lay.digest(),
        defines=tuple(defines),
        include_dirs=(("gen", "."), ("fw", "common"), ("fw", board_dir)),
        common=tuple(common),
        images=images,
        firmware_files=tuple(sorted(files)),
        linker_script=linker,
        board=board,
        robot_id=robot_id,
        config_robots=numbers,
    )


__all__ = ["CONFIG_FILES", "FIRMWARE_DIR", "MAX_ROBOTS", "ImageSpec", "Project", "Unit", "make_project"]
