"""What every ``busr`` command shares: the help formatter that shows defaults, ``-v``/``-q``
through :mod:`logging`, progress bars that follow them, and counted nouns ("1 run", "2 runs")."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

LOGGER_NAME = "busr"
log = logging.getLogger(LOGGER_NAME)


class HelpFormatter(argparse.HelpFormatter):
    """argparse's formatter, adding ``(default: X)`` to every option that has a default and
    whose help does not already say what the default is."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "default" in text.lower() or action.default in (None, False, argparse.SUPPRESS):
            return text
        if action.option_strings or action.nargs in (argparse.OPTIONAL, argparse.ZERO_OR_MORE):
            default = action.default
            shown = " ".join(map(str, default)) if isinstance(default, list | tuple) else "%(default)s"
            return f"{text} (default: {shown})" if text else f"default: {shown}"
        return text


def add_verbosity(p: argparse.ArgumentParser, top: bool = False) -> None:
    """``-v`` / ``-q`` on a parser; on subcommands their default is SUPPRESS so that
    ``busr -v sim`` and ``busr sim -v`` both work."""
    g = p.add_argument_group("output")
    default = 0 if top else argparse.SUPPRESS
    g.add_argument(
        "-v",
        "--verbose",
        action="count",
        default=default,
        help="more detail on stderr (-vv: debug)",
    )
    g.add_argument(
        "-q",
        "--quiet",
        action="count",
        default=default,
        help="only warnings and errors on stderr, no progress bars (results still print)",
    )


def setup_logging(verbose: int, quiet: int) -> None:
    """Messages of the ``busr`` loggers on stderr: INFO by default, DEBUG with -vv, WARNING with -q."""
    level = logging.INFO - 10 * max(0, verbose - 1) if not quiet else logging.WARNING + 10 * (quiet - 1)
    root = logging.getLogger(LOGGER_NAME)
    root.handlers.clear()
    handler = logging.StreamHandler(sys.stderr)
    fmt = "busr: %(message)s" if level > logging.DEBUG else "busr: %(name)s: %(message)s"
    handler.setFormatter(logging.Formatter(fmt))
    root.addHandler(handler)
    root.setLevel(level)
    root.propagate = False
    for name in ("codegen", "sil", "pil", "bus"):
        other = logging.getLogger(name)
        other.handlers[:] = [handler]
        other.setLevel(level)
        other.propagate = False


def quiet() -> bool:
    """True when -q was given (no progress bars); an unconfigured logger is not quiet."""
    return log.level > logging.INFO


@contextmanager
def progress(total: int | None, desc: str, unit: str = "step", **kw: Any) -> Iterator[Any]:
    """A tqdm bar on stderr that appears only when the work takes over a second, stays off with
    -q and when stderr is not a terminal (tqdm's ``disable=None``)."""
    from tqdm import tqdm

    disable = True if quiet() else None
    with tqdm(total=total, desc=desc, unit=unit, delay=1.0, leave=False, disable=disable, **kw) as bar:
        yield bar


def plural(n: int, noun: str, nouns: str | None = None) -> str:
    """``1 run``, ``2 runs``, ``0 mismatches``."""
    if n == 1:
        return f"{n} {noun}"
    return f"{n} {nouns or (noun + 'es' if noun.endswith(('s', 'sh', 'ch', 'x')) else noun + 's')}"
