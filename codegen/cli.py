"""``busr codegen``: write the generated C of one (target, numeric) pair and its manifest."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from busr.cliutil import log
from busr.params import ConfigError
from codegen.generator import generate
from codegen.targets import TARGETS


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
    p.add_argument("--target", required=True, choices=sorted(TARGETS), help="host (SIL), jetson or stm32f407")
    p.add_argument(
        "--numeric", required=True, help="f64 or f32 (jetson), f32 or fixed/qF (stm32f407), any (host)"
    )
    p.add_argument(
        "--config", metavar="FILE", help="scenario TOML: sets BUSR_MAX_NEIGHBOURS to its largest in-degree"
    )
    p.add_argument("--max-neighbours", type=int, metavar="K", help="neighbour slots (default: config or 8)")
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
    if args.config is not None and not Path(args.config).is_file():
        raise ConfigError(f"config: cannot read {args.config}")
    code = generate(
        args.target,
        args.numeric,
        args.config,
        max_neighbours=args.max_neighbours,
        template_dir=args.templates,
    )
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
    code.write(out)
    mn = code.manifest["inputs"]["max_neighbours"]
    log.info(
        f"codegen: wrote {len(files)} files to {out} "
        f"(target {code.target}, numeric {code.numeric}, max neighbours {mn})"
    )
    return 0


def _same(path: Path, text: str) -> bool:
    return path.is_file() and path.read_bytes() == text.encode("utf-8")
