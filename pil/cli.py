"""``busr firmware build`` and ``busr pil``: cross-compiled firmware, processor-in-the-loop runs."""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

from busr.params import Config, ConfigError, load_config
from busr.scenario_files import load_scenario, scenario_path, shipped_scenarios
from pil.build import BuildError, build_firmware
from pil.link import LinkError
from pil.runner import run_pil
from pil.toolchain import ToolchainMissingError
from sil.cli import report

TARGETS = ("stm32f407", "jetson")
EXIT_ENVIRONMENT = 3  # toolchain or emulator missing, build or link failure


def register(subparsers: Any) -> None:
    fw = subparsers.add_parser("firmware", help="generate and cross-compile the target firmware")
    fw_sub = fw.add_subparsers(dest="firmware_command", required=True, metavar="COMMAND")
    b = fw_sub.add_parser(
        "build",
        help="generate the C, cross-compile it, report flash, RAM and stack",
        description=(
            "Generate the controller and protocol C for the target, cross-compile the firmware with "
            "the numeric contract's flags and -Wall -Wextra -Werror, and print the size report "
            "(flash, RAM) and the deepest stack (-fstack-usage call graph)."
        ),
    )
    _common(b)
    b.add_argument("--out", required=True, metavar="DIR", help="build folder (created)")
    b.add_argument("--json", metavar="FILE", help="write the report as JSON")
    b.add_argument("--robot", type=int, default=1, help="robot id of the deployment images (default 1)")
    auth = b.add_mutually_exclusive_group()
    auth.add_argument(
        "--key",
        metavar="FILE",
        help="key file (busr keys new) holding the robot's key, built into the deployment images, "
        "which then accept authenticated commands only; default: a new key file robot-N.keys in --out",
    )
    auth.add_argument(
        "--plain", action="store_true", help="no authentication, E2E only (bench work; not for deployment)"
    )
    b.set_defaults(handler=build_main)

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
        "--scenario", default="straight", help=f"shipped scenario ({', '.join(shipped_scenarios())})"
    )
    p.add_argument("--controller", choices=("adrc", "pid"), help="default: the scenario's")
    p.add_argument("--actuators", choices=("ideal", "limited"), help="default: the scenario's")
    p.add_argument("--steps", type=int, metavar="N", help="stop after N steps")
    p.add_argument("--keep-going", action="store_true", help="finish the run after a mismatch")
    p.add_argument("--out", metavar="DIR", help="keep the firmware build here (default: a temporary folder)")
    p.add_argument("--json", metavar="FILE", help="write the counts as JSON (as busr sil does)")
    p.set_defaults(handler=pil_main)


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--target", required=True, choices=TARGETS)
    p.add_argument("--numeric", required=True, help="stm32f407: f32, fixed or qF; jetson: f64 or f32")
    p.add_argument("--config", metavar="FILE", help="scenario TOML: sets the neighbour slots (and the run)")


def _environment_error(e: Exception) -> int:
    print(f"busr: {e}", file=sys.stderr)
    return EXIT_ENVIRONMENT


def build_main(args: argparse.Namespace) -> int:
    config = Path(args.config) if args.config else None
    try:
        if not 1 <= args.robot <= 15:
            raise ConfigError(f"robot: id {args.robot} outside 1..15")
        fw = build_firmware(
            args.target,
            args.numeric,
            Path(args.out),
            config,
            robot=args.robot,
            key_file=Path(args.key) if args.key else None,
            plain=args.plain,
        )
    except (ToolchainMissingError, BuildError) as e:
        return _environment_error(e)
    print(fw.report())
    if args.json:
        Path(args.json).write_text(json.dumps(fw.to_dict(), indent=2) + "\n", encoding="utf-8")
    return 0


def _scenario(args: argparse.Namespace) -> tuple[Config, Path]:
    if args.config:
        path = Path(args.config)
        return load_config(path), path
    return load_scenario(args.scenario), scenario_path(args.scenario)


def pil_main(args: argparse.Namespace) -> int:
    if args.steps is not None and args.steps < 1:
        raise ConfigError("steps: must be >= 1")
    cfg, path = _scenario(args)
    try:
        with tempfile.TemporaryDirectory(prefix="busr-pil-") as tmp:
            out = Path(args.out) if args.out else Path(tmp)
            fw = build_firmware(args.target, args.numeric, out, path)
            print(fw.report())
            r = run_pil(
                cfg,
                args.target,
                fw.numeric,
                args.controller,
                args.actuators,
                build=fw,
                max_steps=args.steps,
                keep_going=args.keep_going,
            )
    except (ToolchainMissingError, BuildError, LinkError) as e:
        return _environment_error(e)
    print(
        f"busr pil: {r.scenario} {r.numeric} {r.controller} {r.actuators} on {args.target} (emulated): "
        f"{r.robots} robots {r.steps} steps {r.values_compared} values {r.mismatches} mismatches "
        f"{r.fault_steps} faults {r.seconds:.1f} s"
    )
    summary = report([r], r.seconds)
    summary["target"] = args.target
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    return 1 if r.mismatches else 0
