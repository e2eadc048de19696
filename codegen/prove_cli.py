"""``busr prove``: the generated controller C free of run-time errors for every input and every
step, by Frama-C's EVA (sound abstract interpretation); docs/proof.md says what that means."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from busr.cli.checks import (
    input_dir,
    input_file,
    json_on_stdout,
    output_dir,
    output_file,
    write_json,
)
from busr.cli.util import log
from busr.errors import ConfigError
from busr.scenario.files import scenario_path
from codegen.cli import generate_checked
from codegen.config_file import read_config_file
from codegen.eva import frama_c
from codegen.prove import Proof, prove_controller, prove_protocol
from codegen.targets import TARGETS, resolve


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "prove",
        help="prove the generated controller C free of run-time errors (Frama-C EVA)",
        description=(
            "Generate the C as busr codegen does, write an analysis harness per robot (any state inside "
            "the invariant, every input), run Frama-C's EVA on it, print each file's alarms.  Exit 1 "
            "on any alarm or an invariant not proven, 2 on a usage error or without frama-c."
        ),
    )
    p.add_argument("--target", choices=sorted(TARGETS), help="as busr codegen (not with --protocol)")
    p.add_argument("--numeric", help="as busr codegen (not with --protocol)")
    p.add_argument(
        "--protocol",
        action="store_true",
        help="prove the protocol C instead: receiver (plain and authenticated), codec, serial deframer, CMAC",
    )
    p.add_argument("--config", metavar="FILE", help="scenario TOML (default: the shipped straight)")
    p.add_argument("--robot", metavar="N|all", default="all", help="the robots whose parameters are proven")
    p.add_argument("--controller", choices=("adrc", "pid"), help="default: the scenario's")
    p.add_argument(
        "--actuators",
        choices=("ideal", "limited"),
        help="default: limited on jetson/stm32f407, the scenario's on host",
    )
    p.add_argument("--templates", metavar="DIR", help="templates found here replace the built-in ones")
    p.add_argument(
        "--out",
        metavar="DIR",
        help="folder for the sources, harnesses, prove.sh, logs and results.json "
        "(default: busr-prove-TARGET-NUMERIC in the current folder)",
    )
    p.add_argument("--json", metavar="FILE", help="also write the results as JSON here ('-': stdout)")
    p.set_defaults(handler=main)


def main(args: argparse.Namespace) -> int:
    if args.protocol:
        return _protocol(args)
    if args.target is None or args.numeric is None:
        raise ConfigError("target: give --target T --numeric N (or --protocol)")
    target, backend = resolve(args.target, args.numeric)
    if args.config is None:
        args.config = str(scenario_path("straight"))
        log.warning(f"prove: no --config, proving the shipped straight scenario ({args.config})")
    input_file(args.config, "config")
    input_dir(args.templates, "templates")
    out = Path(args.out or f"busr-prove-{args.target}-{args.numeric}")
    if args.out is None:
        log.warning(f"prove: writing to {out}")
    output_dir(str(out), "out")
    output_file(args.json, "json", stdout=True)
    with json_on_stdout(args.json) as stdout:
        frama_c()  # exit 2 naming the package before anything is built
        code = generate_checked(
            argparse.Namespace(
                target=args.target,
                numeric=args.numeric,
                config=args.config,
                max_neighbours=None,
                templates=args.templates,
                robot=args.robot,
                controller=args.controller,
                actuators=args.actuators,
            ),
            target,
            backend,
            read_config_file(args.config),
        )
        for name in code.overridden_templates:
            log.warning(f"prove: template {name} from {args.templates} (overrides the built-in one)")
        proof = prove_controller(code, args.config, args.robot, args.controller, args.actuators, out)
        report(proof, out)
        data = proof.to_json()
        write_json(str(out / "results.json"), data, "out")
        if args.json is not None:
            write_json(args.json, data, "json", stdout)
    return 0 if proof.alarms == 0 and proof.invariant else 1


def _protocol(args: argparse.Namespace) -> int:
    for name in ("target", "numeric", "config", "controller", "actuators"):
        if getattr(args, name) is not None:
            raise ConfigError(f"{name}: --protocol proves the protocol C, which has no --{name}")
    input_dir(args.templates, "templates")
    out = Path(args.out or "busr-prove-protocol")
    if args.out is None:
        log.warning(f"prove: writing to {out}")
    output_dir(str(out), "out")
    output_file(args.json, "json", stdout=True)
    with json_on_stdout(args.json) as stdout:
        frama_c()
        proof = prove_protocol(out, args.templates)
        for name in proof.overridden:
            log.warning(f"prove: template {name} from {args.templates} (overrides the built-in one)")
        report(proof, out)
        data = proof.to_json()
        write_json(str(out / "results.json"), data, "out")
        if args.json is not None:
            write_json(args.json, data, "json", stdout)
    return 0 if proof.alarms == 0 and proof.invariant else 1


def report(proof: Proof, out: Path) -> None:
    """The table of files and alarms, each robot's verdict, each alarm with its line."""
    what = "protocol C" if proof.target == "protocol" else f"{proof.target} {proof.numeric} ({proof.config})"
    print(f"busr prove: {what}, EVA machdep {proof.machdep}")
    files = proof.file_alarms()
    width = max(len(f) for f in files)
    print(f"  {'file':<{width}}  alarms")
    for f, n in files.items():
        print(f"  {f:<{width}}  {n}")
    for r in proof.robots:
        verdict = "proven" if r.invariant else "NOT proven"
        print(
            f"  {r.label}: {len(r.rte_alarms)} alarms, invariant {verdict} "
            f"({r.seconds:.1f} s{'' if r.terminated else ', analysis did not reach the end'})"
        )
        for a in r.alarms:
            via = f" (called at {a.via})" if a.via else ""
            print(f"    {a.file}:{a.line}{via}: {a.message}")
    total = sum(r.seconds for r in proof.robots)
    print(
        f"busr prove: {proof.alarms} alarms, invariant {'proven' if proof.invariant else 'NOT proven'}, "
        f"{total:.1f} s; harnesses, prove.sh and logs in {out}"
    )
    sys.stdout.flush()
