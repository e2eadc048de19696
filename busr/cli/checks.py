"""What every command checks before it starts work: options, output paths, input files.

Each check raises ``ConfigError`` whose message starts with the option (``json: ...`` for
``--json``) and says the fix; ``busr.cli`` prints it as one line on stderr, exit code 2.
``OneLineParser`` gives argparse's own errors (unknown option, missing or malformed value) the
same shape.
``write_json`` writes strict JSON (no NaN or infinity) to a file or, for ``-``, to stdout.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import math
import os
import sys
import tempfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import IO, Any, NoReturn, TypeVar

from busr.errors import EXIT_CONFIG, ConfigError, DivergenceError, one_line

STDOUT = "-"


def comma_list(text: str, what: str = "") -> list[str]:
    """The stripped entries of a comma-separated list; ``ValueError`` (``ConfigError`` when
    ``what`` names the option) on an empty entry such as ``0.5,`` or ``a,,b``."""
    items = [x.strip() for x in text.split(",")]
    if text.strip() and not all(items):
        msg = f"an empty entry in {text!r}; give comma-separated values without empty ones"
        raise ConfigError(f"{what}: {msg}") if what else ValueError(msg)
    return [x for x in items if x]


class OneLineParser(argparse.ArgumentParser):
    """argparse with errors on one line (``busr sim: error: argument --steps: ...``), exit 2, and
    no empty values: ``--config ""`` is refused instead of read as "no config" (no option of
    busr means anything by an empty or blank string)."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_CONFIG, f"{self.prog}: error: {one_line(message)} (see {self.prog} --help)\n")

    def parse_known_args(self, args=None, namespace=None):  # noqa: ANN001, ANN201 - argparse's signature
        ns, extras = super().parse_known_args(args, namespace)
        for action in self._actions:
            value = getattr(ns, action.dest, None)
            if value is action.default or isinstance(action, argparse._SubParsersAction):
                continue
            values = value if isinstance(value, list | tuple) else [value]
            if any(isinstance(v, str) and not v.strip() for v in values):
                name = "/".join(action.option_strings) or action.metavar or action.dest
                self.error(f"argument {name}: empty value; give one or leave the option out")
        return ns, extras


# ---------------------------------------------------------------------------------------- numbers


def check_int(value: int | None, option: str, lo: int, hi: int | None = None) -> None:
    """``lo <= value (<= hi)``, or nothing given."""
    if value is None:
        return
    if value < lo or (hi is not None and value > hi):
        span = f"{lo}..{hi}" if hi is not None else f">= {lo}"
        raise ConfigError(f"{option}: must be {span}, got {value}")


def check_float(value: float | None, option: str, *, positive: bool = False, lo: float | None = None) -> None:
    """A finite number (``> 0`` if ``positive``, ``>= lo`` if given), or nothing given."""
    if value is None:
        return
    if not math.isfinite(value):
        raise ConfigError(f"{option}: must be a finite number, got {value}")
    if positive and value <= 0:
        raise ConfigError(f"{option}: must be > 0, got {value:g}")
    if lo is not None and value < lo:
        raise ConfigError(f"{option}: must be >= {lo:g}, got {value:g}")


# ---------------------------------------------------------------------------------------- paths

_Check = TypeVar("_Check", bound=Callable[..., None])


def _os_errors_named(check: _Check) -> _Check:
    """A path check ``check(path, option, ...)`` whose OS errors (a name too long, a loop of
    links, no permission to look) become ConfigErrors naming the option."""

    @functools.wraps(check)
    def wrapped(path: str | None, option: str, *args: Any, **kwargs: Any) -> None:
        try:
            check(path, option, *args, **kwargs)
        except OSError as e:
            raise ConfigError(f"{option}: cannot use {path} ({e.strerror}); give another path") from None

    return wrapped  # type: ignore[return-value]


def _writable_folder(folder: Path, option: str, what: str) -> None:
    """``folder`` exists, is a folder and a file can be created in it (tried, then removed)."""
    if not folder.exists():
        raise ConfigError(f"{option}: folder {folder} does not exist; create it or {what}")
    if not folder.is_dir():
        raise ConfigError(f"{option}: {folder} is not a folder; {what}")
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as e:
        raise ConfigError(f"{option}: cannot write in {folder} ({e.strerror}); {what}") from None


@_os_errors_named
def output_file(
    path: str | None, option: str, *, stdout: bool = False, suffixes: Iterable[str] | None = None
) -> None:
    """A file the command will write: not a folder, in a writable folder, with one of
    ``suffixes`` (when given); ``-`` (stdout) only where ``stdout`` is allowed."""
    if path is None:
        return
    if path == STDOUT:
        if stdout:
            return
        raise ConfigError(f"{option}: '-' (stdout) is not possible here; give a file name")
    if not path.strip():
        raise ConfigError(f"{option}: empty file name")
    p = Path(path)
    if suffixes is not None:
        allowed = sorted({s.lower() for s in suffixes})
        if p.suffix.lower() not in allowed:
            raise ConfigError(f"{option}: cannot write {p.name}: give a name ending in {', '.join(allowed)}")
    if p.is_dir():
        raise ConfigError(f"{option}: {p} is a folder; give a file name")
    if p.exists() and not os.access(p, os.W_OK):
        raise ConfigError(f"{option}: cannot overwrite {p} (not writable); give another file name")
    _writable_folder(p.parent, option, "give another file name")


@_os_errors_named
def output_dir(path: str | None, option: str, *, parents: bool = False) -> None:
    """A folder the command writes into: an existing folder one can write in, or a new one (the
    command creates it) inside an existing, writable folder.  Missing parents are an error, not
    created: a mistyped path costs a second, not a tree of folders somewhere.  ``parents``: the
    command creates missing parents too (build folders such as ``build/f32``); the nearest
    existing ancestor must then be a writable folder."""
    if path is None:
        return
    if not path.strip() or path == STDOUT:
        raise ConfigError(f"{option}: give a folder name")
    p = Path(path)
    if p.exists():
        if not p.is_dir():
            raise ConfigError(
                f"{option}: {p} is a file, not a folder; give a folder (it is created if needed)"
            )
        _writable_folder(p, option, "give another folder")
        return
    parent = p.absolute().parent
    if parents:
        while not parent.exists() and parent != parent.parent:
            parent = parent.parent
    if parent.exists() and not parent.is_dir():
        raise ConfigError(f"{option}: {parent} is a file, so {p} cannot be created; give another folder")
    _writable_folder(parent, option, "give another folder")


@_os_errors_named
def input_file(path: str | None, option: str, *, suffixes: Iterable[str] | None = None) -> None:
    """A file the command will read: exists, is a file, can be opened (and has a suffix the
    command reads, when ``suffixes`` is given)."""
    if path is None:
        return
    p = Path(path)
    if not p.exists():
        raise ConfigError(f"{option}: no file {p}")
    if p.is_dir():
        raise ConfigError(f"{option}: {p} is a folder; give a file")
    if suffixes is not None:
        allowed = sorted({s.lower() for s in suffixes})
        if p.suffix.lower() not in allowed:
            raise ConfigError(
                f"{option}: cannot read {p.name}: the readable formats are {', '.join(allowed)}"
            )
    try:
        with p.open("rb"):
            pass
    except OSError as e:
        raise ConfigError(f"{option}: cannot read {p} ({e.strerror})") from None


@_os_errors_named
def input_dir(path: str | None, option: str) -> None:
    """A folder the command will read from."""
    if path is None:
        return
    p = Path(path)
    if not p.is_dir():
        what = "is a file" if p.exists() else "does not exist"
        raise ConfigError(f"{option}: {p} {what}; give a folder")


# ---------------------------------------------------------------------------------------- JSON


@contextlib.contextmanager
def json_on_stdout(path: str | None) -> Iterator[IO[str]]:
    """With ``--json -`` the JSON owns stdout: whatever the command prints meanwhile goes to
    stderr.  Yields the stream ``write_json`` writes ``-`` to."""
    real = sys.stdout
    if path != STDOUT:
        yield real
        return
    with contextlib.redirect_stdout(sys.stderr):
        yield real


def non_finite_path(obj: Any, where: str = "") -> str | None:
    """The path (``mse[0][2]``) of the first NaN or infinity in a JSON-like object, or None."""
    if isinstance(obj, float):
        return None if math.isfinite(obj) else where or "(top)"
    if isinstance(obj, dict):
        items: Iterable[tuple[str, Any]] = ((f"{where}.{k}" if where else str(k), v) for k, v in obj.items())
    elif isinstance(obj, list | tuple):
        items = ((f"{where}[{i}]", v) for i, v in enumerate(obj))
    else:
        return None
    for w, v in items:
        found = non_finite_path(v, w)
        if found is not None:
            return found
    return None


def write_json(path: str, data: Any, option: str = "json", stdout: IO[str] | None = None) -> None:
    """Strict JSON (``allow_nan=False``) to ``path``, or to ``stdout`` for ``-``."""
    bad = non_finite_path(data)
    if bad is not None:
        raise DivergenceError(
            f"{option}: the report holds a non-finite value at {bad} (the run diverged); nothing was written"
        )
    text = json.dumps(data, indent=2, allow_nan=False) + "\n"
    if path == STDOUT:
        out = stdout or sys.stdout
        out.write(text)
        out.flush()
        return
    try:
        Path(path).write_text(text, encoding="utf-8")
    except OSError as e:
        raise ConfigError(f"{option}: cannot write {path} ({e.strerror})") from None
