"""``busr firmware build`` and ``busr pil``: cross-compiled firmware, processor-in-the-loop runs."""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path
from typing import Any

from busr.analysis.ranges import check_fixed_limits
from busr.cli.checks import (
    check_int,
    input_file,
    json_on_stdout,
    output_dir,
    output_file,
    write_json,
)
from busr.cli.util import Default, is_default, log, plural, progress
from busr.errors import ConfigError
from busr.numeric.backends import Backend
from busr.scenario.files import scenario_path, shipped_scenarios
from busr.scenario.schema import Config
from busr.sim.budget import check_run_size
from codegen.config_file import ConfigFile, read_config_file
from codegen.targets import Target, resolve
from pil.boards import BOARDS, DEFAULT_BOARD
from pil.build import MAX_ROBOTS, BuildError, FirmwareBuild, build_firmware, default_key_file
from pil.link import LinkError
from pil.runner import run_pil
from pil.toolchain import FIRMWARE_TARGETS, ToolchainMissingError
from sil.cli import report

TARGETS = FIRMWARE_TARGETS
EXIT_ENVIRONMENT = 3  # toolchain or emulator missing, build or link failure
DEFAULT_SCENARIO = "straight"


def register(subparsers: Any) -> None:
    fw = subparsers.add_parser("firmware", help="generate and cross-compile the target firmware")
    fw_sub = fw.add_subparsers(dest="firmware_command", required=True, metavar="COMMAND")
    b = fw_sub.add_parser(
        "build",
        help="generate the C, cross-compile it, report flash, RAM and stack",
        description=(
            "Generate the controller and protocol C for the target, cross-compile the firmware with "
            "the numeric contract's flags and -Wall -Wextra -Werror, and print the size report "
            "(flash, RAM) and the deepest stack (-fstack-usage call graph).  stm32f407: .elf, .bin "
            "and .hex of each image.  The deployment images hold the robot's key: every output "
            "file that holds it (the images' .elf, .bin, .hex) is written mode 0600 (busr-jetson "
            "0700: owner only), and the key's C source and object are not kept.  No key file is "
            "written into --out."
        ),
    )
    _common(b)
    _board(b)
    b.add_argument("--out", required=True, metavar="DIR", help="build folder (created, with its parents)")
    b.add_argument("--json", metavar="FILE", help="write the report as JSON (- for stdout)")
    b.add_argument("--robot", type=int, default=1, help="robot id of the deployment images (default 1)")
    auth = b.add_mutually_exclusive_group()
    auth.add_argument(
        "--key",
        metavar="FILE",
        help="key file (busr keys new) holding the robot's key, built into the deployment images, "
        "which then accept authenticated commands only (those images are written mode 0600); "
        "default: robot-N.keys beside --out (in its parent folder), created mode 0600 if missing",
    )
    auth.add_argument(
        "--plain", action="store_true", help="no authentication, E2E only (bench work; not for deployment)"
    )
    b.add_argument(
        "--bench-weak-nonce",
        action="store_true",
        help="for emulators and benches only (QEMU models no RNG): start authenticated sessions even when "
        "the RNG fails, with a nonce from the boot counter and boot-to-boot timing that can repeat across "
        "power cycles; by default such a node reports WEAK_NONCE and refuses authenticated commands",
    )
    b.set_defaults(handler=build_main)

    e = fw_sub.add_parser(
        "export",
        help="write a self-contained firmware project (CMake, make, README) for one robot",
        description=(
            "Write a project folder for robot N of a scenario: the generated controller with the robot's "
            "parameters built in, the protocol C, the firmware glue, CMakeLists.txt with a cross toolchain "
            "file, a plain Makefile and a README with the board's pins and how to flash and connect.  "
            "Building it gives the command node, the on-board controller and the PIL image "
            "(stm32f407: .elf, .bin, .hex) and prints their size report."
        ),
    )
    e.add_argument("--target", required=True, choices=TARGETS)
    e.add_argument("--numeric", required=True, help="stm32f407: f32, fixed or qF; jetson*: f64 or f32")
    e.add_argument("--config", required=True, metavar="FILE", help="scenario TOML: the robot's parameters")
    e.add_argument("--robot", required=True, type=int, metavar="N", help="the robot (1-based)")
    _board(e)
    e.add_argument(
        "--out", required=True, metavar="DIR", help="project folder (new, empty or an earlier export)"
    )
    e.set_defaults(handler=export_main)

    r = fw_sub.add_parser(
        "run",
        help="run the command-node firmware on QEMU as a node on a pseudo-terminal",
        description=(
            "Build the command-node image busr-fw.elf as busr firmware build does (or take --elf), start "
            "it on qemu-system-arm -M netduinoplus2 with USART1 on a new pseudo-terminal, print the "
            "device (node on /dev/pts/N: use --serial /dev/pts/N) and run until Ctrl-C or --duration: "
            "a node to try busr bus send / estop / stream / monitor --serial against.  Exits 3 when "
            "QEMU or the toolchain is missing or QEMU stops by itself."
        ),
    )
    where = r.add_mutually_exclusive_group(required=True)
    where.add_argument("--qemu", action="store_true", help="on QEMU's netduinoplus2 (STM32F405, Cortex-M4F)")
    r.add_argument("--numeric", default="f32", help="f32, fixed or qF")
    r.add_argument("--config", metavar="FILE", help="scenario TOML: sets the neighbour slots")
    _board(r)
    r.add_argument("--robot", type=int, default=1, help="the node's robot id")
    keyed = r.add_mutually_exclusive_group()
    keyed.add_argument(
        "--key", "--auth", metavar="FILE", dest="key",
        help="key file holding the robot's key (busr keys new): an authenticated node; the host passes "
        "the same file as --auth",
    )  # fmt: skip
    keyed.add_argument("--plain", action="store_true", help="no authentication, E2E only (bench work)")
    r.add_argument("--out", metavar="DIR", help="keep the build here (default: a temporary folder)")
    r.add_argument("--elf", metavar="FILE", help="run this busr-fw.elf (built before) instead of building")
    r.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: until Ctrl-C)")
    r.set_defaults(handler=run_main, target="stm32f407")

    p = subparsers.add_parser(
        "pil",
        help="run the firmware on the emulated target against the Python reference, bit for bit",
        description=(
            "Run the firmware on QEMU (netduinoplus2 for the Cortex-M4F, qemu-arm for the Cortex-A15) "
            "with the float64 plant on the host: every step the robots' typed inputs go to the target "
            "over its serial link, every output and state field comes back as raw bits and is compared "
            "with the Python reference.  Exits 1 on a mismatch."
        ),
    )
    _common(p)
    p.add_argument(
        "--scenario",
        default=Default(DEFAULT_SCENARIO),
        help=f"shipped scenario ({', '.join(shipped_scenarios())})",
    )
    p.add_argument("--controller", choices=("adrc", "pid"), help="default: the scenario's")
    p.add_argument("--actuators", choices=("ideal", "limited"), help="default: the scenario's")
    p.add_argument("--steps", type=int, metavar="N", help="stop after N steps")
    p.add_argument("--keep-going", action="store_true", help="finish the run after a mismatch")
    p.add_argument("--out", metavar="DIR", help="keep the firmware build here (default: a temporary folder)")
    p.add_argument(
        "--elf",
        metavar="FILE",
        help="run this PIL image instead of building one (busr-pil.elf or busr-jetson from busr firmware "
        "export, or from your own build with your own flags); its hello must match --target and --numeric",
    )
    p.add_argument("--json", metavar="FILE", help="write the counts as JSON (as busr sil does; - for stdout)")
    p.add_argument(
        "--junit",
        metavar="FILE",
        help="write JUnit XML: the run as one test case, its first mismatch as the failure message "
        "(an emulator or toolchain problem as an error)",
    )
    p.add_argument("--force", action="store_true", help="run even if the run is longer than 10^7 robot-steps")
    p.set_defaults(handler=pil_main)


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--target", required=True, choices=TARGETS)
    p.add_argument("--numeric", required=True, help="stm32f407: f32, fixed or qF; jetson*: f64 or f32")
    p.add_argument("--config", metavar="FILE", help="scenario TOML: sets the neighbour slots (and the run)")


def _board(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--board",
        choices=tuple(BOARDS),
        help=f"stm32f407: the board header (pins, crystal; default {DEFAULT_BOARD})",
    )


def _environment_error(e: Exception) -> int:
    print(f"busr: {e}", file=sys.stderr)
    return EXIT_ENVIRONMENT


def _check_build(args: argparse.Namespace) -> tuple[Target, Backend, ConfigFile | None]:
    """Target, numeric, config and output paths, before any tool is looked for: the target, the
    backend and the config (read), resolved once for everything that follows."""
    target, backend = resolve(args.target, args.numeric)
    output_dir(args.out, "out", parents=True)
    output_file(args.json, "json", stdout=True)
    output_file(getattr(args, "junit", None), "junit")
    input_file(args.config, "config")
    config = read_config_file(args.config) if args.config else None
    if config is not None and config.cfg.n > MAX_ROBOTS:
        raise ConfigError(f"robots: the firmware holds {MAX_ROBOTS} robots, the scenario has {config.cfg.n}")
    return target, backend, config


def _build(
    args: argparse.Namespace,
    target: Target,
    backend: Backend,
    out: Path,
    config: ConfigFile | None,
    **options: object,
) -> FirmwareBuild:
    """build_firmware with a progress bar over the compiled and linked files."""
    with progress(None, f"build {args.target} {args.numeric}", unit="file") as bar:
        return build_firmware(target, backend, out, config, progress=lambda name: bar.update(1), **options)


def _check_board(args: argparse.Namespace) -> None:
    if getattr(args, "board", None) is not None and args.target != "stm32f407":
        raise ConfigError(f"board: boards are for the stm32f407 target, not {args.target}")


def build_main(args: argparse.Namespace) -> int:
    target, backend, config = _check_build(args)
    _check_board(args)
    if not 1 <= args.robot <= 15:
        raise ConfigError(f"robot: id {args.robot} outside 1..15")
    key_file = Path(args.key) if args.key else None
    if key_file is not None:
        input_file(args.key, "key")
    new_key = default_key_file(Path(args.out), args.robot)
    new_key = None if key_file or args.plain or new_key.exists() else new_key
    with json_on_stdout(args.json) as stdout:
        try:
            fw = _build(
                args, target, backend, Path(args.out), config, board=args.board, robot_id=args.robot,
                key_file=key_file, plain=args.plain, bench_weak_nonce=args.bench_weak_nonce,
            )  # fmt: skip
        except (ToolchainMissingError, BuildError) as e:
            return _environment_error(e)
        print(fw.report())
        if new_key is not None and fw.authenticated:
            log.info(f"new key file {new_key} (mode 0600, beside --out): give it to the host as --auth")
        if args.json:
            write_json(args.json, fw.to_dict(), stdout=stdout)
    return 0


def export_main(args: argparse.Namespace) -> int:
    from pil.export import export_project

    target, backend = resolve(args.target, args.numeric)
    _check_board(args)
    input_file(args.config, "config")
    output_dir(args.out, "out", parents=True)
    config = read_config_file(args.config)
    check_int(args.robot, "robot", 1, config.cfg.n)
    ex = export_project(target, backend, config, args.robot, Path(args.out), board=args.board)
    print(ex.summary())
    return 0


def run_main(args: argparse.Namespace) -> int:
    from pil.node_run import run_main as run

    try:
        return run(args)
    except (ToolchainMissingError, BuildError, RuntimeError, OSError) as e:
        return _environment_error(e)


def _elf_build(args: argparse.Namespace, b_name: str, out: Path) -> FirmwareBuild:
    """A FirmwareBuild of an image built elsewhere: its layout is read from its hello."""
    from pil.size_report import Image

    path = Path(args.elf)
    name = "pil" if args.target == "stm32f407" else "jetson"
    return FirmwareBuild(
        args.target, b_name, str(out), [], None, MAX_ROBOTS, 0, {name: Image(str(path.resolve()), 0, 0)}
    )


def _scenario(args: argparse.Namespace, config: ConfigFile | None) -> ConfigFile:
    """The scenario that runs: ``--config`` (read before), else the shipped ``--scenario``."""
    return config if config is not None else read_config_file(scenario_path(args.scenario))


def describe_run(args: argparse.Namespace, cfg: Config) -> str:
    """Which scenario, controller and actuator mode run, and which of them are defaults."""
    if args.config:
        scenario = f"scenario {cfg.name} (from {args.config})"
    else:
        default = " (the default; --scenario to choose)" if is_default(args.scenario) else ""
        scenario = f"scenario {cfg.name}{default}"
    controller = args.controller or f"{cfg.controller} (the scenario's)"
    actuators = args.actuators or f"{cfg.actuators} (the scenario's)"
    steps = f"first {plural(min(args.steps, cfg.steps), 'step')}" if args.steps else plural(cfg.steps, "step")
    return (
        f"{scenario}, controller {controller}, actuators {actuators}, {steps} x {plural(cfg.n, 'robot')}, "
        f"{args.target} {args.numeric} on its emulator"
    )


def pil_main(args: argparse.Namespace) -> int:
    check_int(args.steps, "steps", 1)
    target, backend, config = _check_build(args)
    scenario = _scenario(args, config)
    cfg = scenario.cfg
    check_run_size(cfg, max_steps=args.steps, force=args.force)
    check_fixed_limits(cfg, backend)
    if cfg.n > MAX_ROBOTS:
        raise ConfigError(f"robots: the firmware holds {MAX_ROBOTS} robots, the scenario has {cfg.n}")
    if args.elf:
        from pil.elf import check_image, check_regular

        check_regular(Path(args.elf))  # before anything opens it: a device or a pipe
        input_file(args.elf, "elf")
        check_image(Path(args.elf), args.target)
    log.info(describe_run(args, cfg))
    with json_on_stdout(args.json) as stdout:
        try:
            with tempfile.TemporaryDirectory(prefix="busr-pil-") as tmp:
                out = Path(args.out) if args.out else Path(tmp)
                if args.elf:
                    out.mkdir(parents=True, exist_ok=True)
                    fw = _elf_build(args, backend.name, out)
                    log.info(f"running {args.elf} (not rebuilt)")
                else:
                    fw = _build(args, target, backend, out, scenario)
                    print(fw.report())
                total = min(cfg.steps, args.steps) if args.steps else cfg.steps
                with progress(total, f"busr pil {args.target}") as bar:
                    r = run_pil(
                        cfg,
                        target,
                        backend,
                        fw,
                        args.controller,
                        args.actuators,
                        max_steps=args.steps,
                        keep_going=args.keep_going,
                        progress=lambda k, n: bar.update(1),
                    )
        except (ToolchainMissingError, BuildError, LinkError) as e:
            if args.junit:
                from sil.junit import write_junit

                name = f"{cfg.name} {args.numeric} on {args.target}"
                write_junit(args.junit, "busr pil", f"busr.pil.{args.target}", [], [(name, str(e))])
            return _environment_error(e)
        print(
            f"busr pil: {r.scenario} {r.numeric} {r.controller} {r.actuators} on {args.target} (emulated): "
            f"{plural(r.robots, 'robot')} {plural(r.steps, 'step')} {plural(r.values_compared, 'value')} "
            f"{plural(r.mismatches, 'mismatch')} {plural(r.fault_steps, 'fault')} {r.seconds:.1f} s"
        )
        summary = report([r], r.seconds)
        summary["target"] = args.target
        if args.json:
            write_json(args.json, summary, stdout=stdout)
    if args.junit:
        from sil.junit import write_junit

        write_junit(args.junit, "busr pil", f"busr.pil.{args.target}", [r])
        log.info(f"JUnit report written to {args.junit}")
    return 1 if r.mismatches else 0
