"""What every ``busr`` command shares: the help formatter that shows defaults, ``-v``/``-q``
through :mod:`logging`, progress bars that follow them, and counted nouns ("1 run", "2 runs")."""

from __future__ import annotations

import argparse
import logging
import sys
import time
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


class Default(str):
    """An option's default value, told apart from the same value given on the command line
    (``default=Default("all")``; argparse keeps a default of an option without ``type`` as is), so
    a command says "the default" only when it was one."""


def is_default(value: object) -> bool:
    return isinstance(value, Default)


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


PROGRESS_EVERY_S = 30.0  # a progress line this often when stderr is no terminal


class ProgressLines:
    """The bar's stand-in when stderr is no terminal (a CI log, a pipe, ``2> file``): one line
    ``DESC: N of TOTAL UNITs (P %), T s, about R s to go`` on the ``busr`` logger every
    ``every`` seconds, so a long run in a log is never silent."""

    def __init__(self, total: int | None, desc: str, unit: str, every: float | None = None) -> None:
        self.total, self.desc, self.unit = total, desc.removeprefix("busr "), unit  # the logger says busr
        self.every = PROGRESS_EVERY_S if every is None else every
        self.n = 0
        self.start = self.last = time.monotonic()

    def update(self, n: int = 1) -> None:
        self.n += n
        now = time.monotonic()
        if now - self.last >= self.every:
            self.last = now
            log.info(self.line(now - self.start))

    def line(self, elapsed: float) -> str:
        done = f"{self.n:,}" + (f" of {self.total:,}" if self.total else "") + f" {self.unit}s"
        if not self.total or not self.n:
            return f"{self.desc}: {done}, {elapsed:.0f} s"
        rest = elapsed * (self.total - self.n) / self.n
        share = f"{100 * self.n / self.total:.0f} %"
        return f"{self.desc}: {done} ({share}), {elapsed:.0f} s, about {rest:.0f} s to go"

    def clear(self) -> None:
        pass


@contextmanager
def progress(total: int | None, desc: str, unit: str = "step", **kw: Any) -> Iterator[Any]:
    """A tqdm bar on stderr that appears only when the work takes over a second; with -q
    nothing; when stderr is not a terminal, a progress line every 30 s instead (ProgressLines)."""
    if quiet():
        from tqdm import tqdm

        with tqdm(total=total, disable=True) as bar:
            yield bar
        return
    if not _stderr_is_terminal():
        yield ProgressLines(total, desc, unit)
        return
    from tqdm import tqdm

    with tqdm(total=total, desc=desc, unit=unit, delay=1.0, leave=False, **kw) as bar:
        yield bar


def _stderr_is_terminal() -> bool:
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False


def plural(n: int, noun: str, nouns: str | None = None) -> str:
    """``1 run``, ``2 runs``, ``0 mismatches``."""
    if n == 1:
        return f"{n} {noun}"
    return f"{n} {nouns or (noun + 'es' if noun.endswith(('s', 'sh', 'ch', 'x')) else noun + 's')}"
