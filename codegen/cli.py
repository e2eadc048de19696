"""``busr codegen``: write the generated C of one (target, numeric) pair and its manifest."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import jinja2

from busr.cli.checks import check_int, input_dir, input_file, output_dir
from busr.cli.util import log
from busr.errors import ConfigError
from busr.numeric.backends import Backend
from codegen.config_file import ConfigFile, read_config_file
from codegen.generator import GeneratedCode, generate_for
from codegen.targets import TARGETS, Target, resolve


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "codegen",
        help="generate the controller as C99 for a target and numeric backend",
        description=(
            "Turn the reference blocks into C99: numeric ops header, constants as exact literals, one "
            "source per block, a manifest of inputs and content hashes.  Deterministic: the same inputs "
            "give byte-identical files."
        ),
    )
    p.add_argument(
        "--target",
        required=True,
        choices=sorted(TARGETS),
        help="host (SIL), jetson, jetson-aarch64 or stm32f407",
    )
    p.add_argument(
        "--numeric", required=True, help="f64 or f32 (jetson*), f32 or fixed/qF (stm32f407), any (host)"
    )
    p.add_argument(
        "--config", metavar="FILE", help="scenario TOML: sets BUSR_MAX_NEIGHBOURS to its largest in-degree"
    )
    p.add_argument("--max-neighbours", type=int, metavar="K", help="neighbour slots (default: config or 8)")
    p.add_argument(
        "--robot",
        metavar="N|all",
        help="with --config: also write busr_config.h/.c, robot N's (or every robot's) parameters as "
        "const busr_params of exact literals",
    )
    p.add_argument("--controller", choices=("adrc", "pid"), help="with --robot: default the scenario's")
    p.add_argument(
        "--actuators",
        choices=("ideal", "limited"),
        help="with --robot: default limited on jetson/stm32f407 (firmware always runs limited), the "
        "scenario's on host",
    )
    p.add_argument(
        "--templates", metavar="DIR", help="templates found here replace the built-in ones of the same name"
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created if needed)")
    p.add_argument(
        "--check",
        action="store_true",
        help="write nothing: exit 1 unless DIR already holds exactly these files (byte for byte)",
    )
    p.set_defaults(handler=main)


def main(args: argparse.Namespace) -> int:
    target, backend = resolve(args.target, args.numeric)
    input_file(args.config, "config")
    input_dir(args.templates, "templates")
    check_int(args.max_neighbours, "max_neighbours", 1, 1024)
    if args.check:
        if Path(args.out).exists() and not Path(args.out).is_dir():
            raise ConfigError(f"out: {args.out} is a file, not a folder of generated sources")
    else:
        output_dir(args.out, "out")
    config = read_config_file(args.config) if args.config else None
    code = generate_checked(args, target, backend, config)
    for name in code.overridden_templates:
        log.warning(f"codegen: template {name} from {args.templates} (overrides the built-in one)")
    out = Path(args.out)
    files = code.all_files()
    if args.check:
        stale = [n for n, text in files.items() if not _same(out / n, text)]
        if stale:
            print(f"busr codegen: {out} differs from the generated sources: {', '.join(stale)}")
            return 1
        print(f"busr codegen: {out} is up to date ({len(files)} files)")
        return 0
    try:
        code.write(out)
    except OSError as e:
        raise ConfigError(f"out: cannot write {out} ({e.strerror})") from None
    mn = code.manifest["inputs"]["max_neighbours"]
    log.info(
        f"codegen: wrote {len(files)} files to {out} "
        f"(target {code.target}, numeric {code.numeric}, max neighbours {mn})"
    )
    return 0


def generate_checked(
    args: argparse.Namespace, target: Target, backend: Backend, config: ConfigFile | None
) -> GeneratedCode:
    """``generate_for`` with the errors of user templates as one-line ConfigErrors."""
    try:
        return generate_for(
            target,
            backend,
            config,
            max_neighbours=args.max_neighbours,
            template_dir=args.templates,
            robots=args.robot,
            controller=args.controller,
            actuators=args.actuators,
        )
    except jinja2.TemplateSyntaxError as e:
        raise ConfigError(f"templates: {e.filename or e.name}, line {e.lineno}: {e.message}") from None
    except jinja2.TemplateError as e:
        raise ConfigError(f"templates: a template does not render: {e.message}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"templates: a template in {args.templates} is not UTF-8 text") from None
    except OSError as e:
        raise ConfigError(f"templates: cannot read {e.filename} ({e.strerror})") from None


def _same(path: Path, text: str) -> bool:
    return path.is_file() and path.read_bytes() == text.encode("utf-8")
