"""The ``busr`` command line: ``busr sim | codegen | sil | bus | protocol ...``.

Each command group lives in its own module with ``register(subparsers)``; this module only
dispatches.  Config errors print one line naming the field and exit with code 2; a run that
diverged prints one line naming the robot, step and value and exits with code 1.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from busr.cli_checks import OneLineParser
from busr.errors import EXIT_CONFIG, EXIT_DIVERGED, ConfigError, DivergenceError, one_line

# modules that add subcommands: each defines register(subparsers) -> None
COMMAND_MODULES = ("busr.sim_cli", "codegen.cli", "sil.cli", "bus.cli", "pil.cli")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="busr", description="VS-C-POV-ADRC formation control: simulate, generate C, prove equivalence."
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name != name:
                raise
            continue
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.handler(args) or 0)
    except ConfigError as e:
        print(f"busr: error: {one_line(e)}", file=sys.stderr)
        return EXIT_CONFIG
    except DivergenceError as e:
        print(f"busr: error: {one_line(e)}", file=sys.stderr)
        return EXIT_DIVERGED
    except KeyboardInterrupt:
        print("busr: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
