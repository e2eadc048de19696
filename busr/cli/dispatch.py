# PYTHON_ARGCOMPLETE_OK
"""The ``busr`` command line: ``busr sim | codegen | sil | campaign | pil | bus | protocol ...``.

Each command group lives in its own module with ``register(subparsers)``; this module only
dispatches and adds what every command shares: ``--version``, ``-v``/``-q`` (``busr.cli.util``),
defaults in every ``--help``, and tab completion (argcomplete).  Config errors print one line
naming the field and exit with code 2; a run that diverged prints one line naming the robot,
step and value and exits with code 1.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import signal
import sys
import threading
from collections.abc import Iterator

from busr import __version__
from busr.cli.checks import OneLineParser
from busr.cli.util import HelpFormatter, add_verbosity, setup_logging
from busr.errors import EXIT_CONFIG, EXIT_DIVERGED, ConfigError, DivergenceError, one_line

# the module that registers each top-level command, in --help order: each module defines
# register(subparsers) -> None.  A run imports only its own command's module (numpy,
# python-can, jinja2 and cffi load only for the commands that use them).
COMMAND_MODULE = {
    "sim": "busr.cli.sim",
    "comms": "busr.cli.comms",
    "codegen": "codegen.cli",
    "prove": "codegen.prove_cli",
    "sil": "sil.cli",
    "campaign": "campaign.cli",
    "firmware": "pil.cli",
    "pil": "pil.cli",
    "bus": "bus.cli",
    "keys": "bus.cli",
    "protocol": "bus.cli",
    "completion": "busr.cli.completion",
}
COMMAND_MODULES = tuple(dict.fromkeys(COMMAND_MODULE.values()))  # every one, once


def _subparsers(p: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
    """The parsers of p's subcommands (one level)."""
    out: list[argparse.ArgumentParser] = []
    for a in p._actions:
        if isinstance(a, argparse._SubParsersAction):
            out += list(dict.fromkeys(a.choices.values()))
    return out


def _finish(p: argparse.ArgumentParser) -> None:
    """Every parser below p: the shared formatter, and -v/-q on the commands that run."""
    for sp in _subparsers(p):
        sp.formatter_class = HelpFormatter
        if _subparsers(sp):
            _finish(sp)
        else:
            add_verbosity(sp)


def command_of(argv: list[str]) -> str | None:
    """The top-level command argv names (its first word that is not an option), if it is one;
    None for the top-level help, which lists every command."""
    for a in argv:
        if a in ("-h", "--help"):
            return None
        if not a.startswith("-"):
            return a if a in COMMAND_MODULE else None
    return None


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The whole parser, or with ``command`` only that command's branch (the others unimported)."""
    parser = OneLineParser(
        prog="busr",
        description="VS-C-POV-ADRC formation control: simulate, generate C, prove equivalence, "
        "drive thrusters over CAN or serial.",
        formatter_class=HelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"busr {__version__}")
    add_verbosity(parser, top=True)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in (COMMAND_MODULE[command],) if command else COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name != name:
                raise
            continue
        module.register(sub)
    _finish(parser)
    return parser


@contextlib.contextmanager
def terminate_as_interrupt() -> Iterator[None]:
    """SIGTERM (``kill PID``) stops a command as Ctrl-C does, so its cleanup runs: a node prints
    its summary, ``firmware run`` stops QEMU.  Matters where Ctrl-C cannot reach (a command started
    in the background of a script inherits SIGINT ignored).  The previous handler comes back after."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def main(argv: list[str] | None = None) -> int:
    words = sys.argv[1:] if argv is None else argv
    completing = "_ARGCOMPLETE" in os.environ  # tab completion offers every command
    parser = build_parser(None if completing else command_of(words))
    try:
        import argcomplete
    except ModuleNotFoundError:  # completion is optional at run time
        pass
    else:
        argcomplete.autocomplete(parser)
    args = parser.parse_args(argv)
    setup_logging(args.verbose, args.quiet)
    try:
        with terminate_as_interrupt():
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
    except BrokenPipeError:  # busr ... | head: the reader left
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    sys.exit(main())
