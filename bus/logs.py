"""CAN log files: writers chosen by suffix, and reading so that every parse failure is one error
naming the file and where.

Log formats are python-can's, chosen by suffix; a format whose package is missing (``.mf4``
needs asammdf) is a one-line error naming the package.

Text logs (``.asc``, ``.csv``, ``.log``, ``.trc``, also gzipped) are read line by line through
python-can's readers; an error, or a line python-can would skip with a warning, names the line.
An ``.asc`` must also look like one: a ``date`` or ``base`` header, then only comments, trigger
blocks and timestamped lines.  ``.blf`` (binary) is first walked object by object (the ``LOGG`` file
header, every ``LOBJ`` object and its size, each log container's decompression and the
objects inside it); an error names the byte offset.  Any other format python-can reads here is
read through python-can with its errors named after the file; formats it cannot read here
(``.mf4`` without asammdf, unknown suffixes) are refused before reading.  Every error is a
``ConfigError`` starting with ``log:``.
"""

from __future__ import annotations

import contextlib
import gzip
import logging
import re
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import IO

import can
from can.io import asc as _asc
from can.io import blf as _blf

from busr.errors import ConfigError

FIELD = "log"

# ---------------------------------------------------------------------------------------- formats


# log formats that need a package python-can does not install by itself
LOG_PACKAGES = {".mf4": "asammdf"}


def _missing_package(path: str | Path, e: Exception) -> ConfigError:
    suffix = Path(path).suffix.lower()
    pkg = LOG_PACKAGES.get(suffix, "the package python-can names")
    return ConfigError(f"log: {suffix} files need the {pkg} package (pip install {pkg}); or use .blf or .asc")


def check_log_package(path: str | Path | None) -> None:
    """A log format whose package is missing (``.mf4`` without asammdf) is a one-line error
    naming the package, before anything runs."""
    import importlib.util

    if path is None:
        return
    pkg = LOG_PACKAGES.get(Path(path).suffix.lower())
    if pkg is not None and importlib.util.find_spec(pkg) is None:
        raise _missing_package(path, ImportError(pkg))


def open_logger(path: str | Path) -> can.io.generic.MessageWriter:
    """A python-can log writer chosen by the file suffix (.blf, .asc, ...)."""
    try:
        return can.Logger(str(path))
    except ValueError as e:
        raise ConfigError(f"log: {e} (use .blf or .asc)") from None
    except (ImportError, NotImplementedError) as e:
        raise _missing_package(path, e) from None
    except OSError as e:
        raise ConfigError(f"log: cannot write {path}: {e.strerror}") from None


def writable_suffixes() -> list[str]:
    """Log suffixes python-can can write on this machine (``.mf4`` only with asammdf)."""
    import importlib.util

    from can.io.logger import MESSAGE_WRITERS

    return sorted(s for s in MESSAGE_WRITERS if s != ".mf4" or importlib.util.find_spec("asammdf"))



def readable_suffixes() -> list[str]:
    """Log suffixes python-can can read on this machine (``.mf4`` only with asammdf)."""
    import importlib.util

    from can.io.player import MESSAGE_READERS

    out = []
    for suffix in MESSAGE_READERS:
        if suffix == ".mf4" and importlib.util.find_spec("asammdf") is None:
            continue
        out.append(suffix)
    return sorted(out)


def _suffix(p: Path) -> str:
    suffixes = [s.lower() for s in p.suffixes]
    return (
        suffixes[-2] if len(suffixes) >= 2 and suffixes[-1] == ".gz" else (suffixes[-1] if suffixes else "")
    )


def check_readable(path: str | Path) -> Path:
    """The log file, or a ConfigError: missing, a folder, unreadable, or a format python-can
    cannot read here."""
    try:
        return _check_readable(Path(path))
    except OSError as e:
        raise ConfigError(f"{FIELD}: cannot use {path} ({e.strerror}); give another file") from None


def _check_readable(p: Path) -> Path:
    if not p.exists():
        raise ConfigError(f"{FIELD}: no file {p}")
    if p.is_dir():
        raise ConfigError(f"{FIELD}: {p} is a folder; give a log file")
    suffix = _suffix(p)
    check_log_package(p)
    if suffix not in readable_suffixes():
        raise ConfigError(
            f"{FIELD}: cannot read {p.name}; the formats read here are {', '.join(readable_suffixes())}"
        )
    try:
        with p.open("rb"):
            pass
    except OSError as e:
        raise ConfigError(f"{FIELD}: cannot read {p} ({e.strerror})") from None
    return p


TEXT_READERS = {
    ".asc": can.ASCReader,
    ".csv": can.CSVReader,
    ".log": can.CanutilsLogReader,
    ".trc": can.TRCReader,
}


def read_log(path: str | Path) -> Iterator[can.Message]:
    """The frames of a CAN log; a ConfigError naming the file and the line or offset on any
    parse failure (raised before the first frame for the structure of a .blf, while reading
    otherwise)."""
    p = check_readable(path)
    suffix = _suffix(p)
    compressed = p.suffix.lower() == ".gz"
    if suffix == ".blf" and not compressed:
        check_blf(p)
    if suffix in TEXT_READERS:
        yield from _read_text(p, suffix, compressed)
    else:
        yield from _read_with_python_can(p)


class _Warnings(logging.Handler):
    """Collects what python-can's readers log at WARNING or above (a line they could not parse,
    an unknown compression method) instead of letting it reach stderr: a parse failure too."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.first: str | None = None
        self.where: int | None = None
        self.lines: _Lines | None = None

    def emit(self, record: logging.LogRecord) -> None:
        if self.first is None:
            self.first = record.getMessage()
            self.where = self.lines.line if self.lines is not None else None


@contextlib.contextmanager
def _captured_warnings() -> Iterator[_Warnings]:
    logger = logging.getLogger("can")
    handler = _Warnings()
    old = logger.propagate
    logger.addHandler(handler)
    logger.propagate = False
    try:
        yield handler
    finally:
        logger.removeHandler(handler)
        logger.propagate = old


def _read_with_python_can(p: Path) -> Iterator[can.Message]:
    n = 0
    with _captured_warnings() as warned:
        try:
            for msg in can.LogReader(str(p)):
                if warned.first is not None:
                    break
                yield msg
                n += 1
        except (NotImplementedError, ImportError) as e:
            raise ConfigError(f"{FIELD}: python-can cannot read {p.name} here: {e}") from None
        except Exception as e:  # noqa: BLE001 - whatever a reader raises on a bad file is a parse failure
            raise ConfigError(f"{FIELD}: {p.name} is not a valid log (after frame {n}): {_text(e)}") from None
    if warned.first is not None:
        raise ConfigError(f"{FIELD}: {p.name} is not a valid log (after frame {n}): {warned.first}")


def _text(e: BaseException) -> str:
    return str(e) or type(e).__name__


# ---------------------------------------------------------------------------------------- text logs

_ASC_HEADER = re.compile(r"^(date\s|base\s+(hex|dec)\b)", re.IGNORECASE)
_ASC_KNOWN = re.compile(
    r"^(//|date\s|base\s|(no\s+)?internal\s+events\s+logged|begin\s+triggerblock|end\s+triggerblock)",
    re.IGNORECASE,
)
_ASC_TIMESTAMPED = re.compile(r"^\d+(\.\d+)?\s")


class _Lines:
    """The lines of a text log for python-can's reader, counted (and for .asc checked) as they
    are read, so that an error can name its line."""

    def __init__(self, p: Path, raw: IO[bytes], asc: bool) -> None:
        self.p = p
        self.raw = raw
        self.asc = asc
        self.line = 0
        self.header = False  # .asc: a date or base line was seen
        self.frames: list[int] = []  # .asc: lines that python-can must turn into a frame

    def __iter__(self) -> _Lines:
        return self

    def __next__(self) -> str:
        data = self.raw.readline()
        if not data:
            raise StopIteration
        self.line += 1
        if b"\x00" in data:
            raise self.error("binary data, not text")
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError:
            text = data.decode("latin-1")  # Vector tools write comments in the local code page
        if self.asc:
            self._check_asc(text.strip())
        return text

    def _check_asc(self, s: str) -> None:
        if not s:
            return
        if _ASC_HEADER.match(s):
            self.header = True
        elif _ASC_TIMESTAMPED.match(s):
            if not self.header:
                raise self.error("a timestamped line before the ASC header (a 'date' or 'base' line)")
            if _asc.ASC_MESSAGE_REGEX.match(s):
                self.frames.append(self.line)
        elif not _ASC_KNOWN.match(s):
            raise self.error(f"not an ASC line: {s[:40]!r}")

    def error(self, what: str, line: int | None = None) -> ConfigError:
        return ConfigError(f"{FIELD}: {self.p.name} line {line or self.line}: {what}")

    def check_frames(self, upto: int) -> None:
        """Every frame line before line ``upto`` gave a frame (python-can drops some silently:
        the first line after the header when neither 'internal events logged' nor 'Begin
        Triggerblock' follows it)."""
        while self.frames and self.frames[0] < upto:
            line = self.frames.pop(0)
            raise self.error("a CAN frame python-can skips (is a 'Begin Triggerblock' line missing?)", line)
        if self.frames and self.frames[0] == upto:
            self.frames.pop(0)

    def close(self) -> None:
        """python-can closes its file when done; the raw file is closed by its owner."""


def _read_text(p: Path, suffix: str, compressed: bool) -> Iterator[can.Message]:
    opener = gzip.open if compressed else open
    with opener(p, "rb") as raw, _captured_warnings() as warned:
        lines = _Lines(p, raw, asc=suffix == ".asc")
        warned.lines = lines
        try:
            options = {"relative_timestamp": False} if suffix == ".asc" else {}  # absolute, as BLF
            for msg in TEXT_READERS[suffix](lines, **options):
                if warned.first is not None:
                    break
                lines.check_frames(lines.line)
                yield msg
            lines.check_frames(lines.line + 1)
        except ConfigError:
            raise
        except (OSError, EOFError) as e:
            what = "is not a valid gzip file" if compressed else "cannot be read"
            raise ConfigError(f"{FIELD}: {p.name} {what} ({_text(e)})") from None
        except Exception as e:  # noqa: BLE001 - a malformed line: python-can's ValueError and kin
            raise lines.error(f"cannot parse ({_text(e)})") from None
        if warned.first is not None:
            raise ConfigError(f"{FIELD}: {p.name} line {warned.where}: {warned.first}")
        if lines.asc and not lines.header:
            what = "empty" if lines.line == 0 else "no ASC header (a 'date' or 'base' line)"
            raise ConfigError(f"{FIELD}: {p.name}: {what}; not an ASC log")


# ---------------------------------------------------------------------------------------- BLF

_FILE_HEADER = _blf.FILE_HEADER_STRUCT
_OBJ = _blf.OBJ_HEADER_BASE_STRUCT
_CONTAINER = _blf.LOG_CONTAINER_STRUCT


def _blf_error(p: Path, offset: int, what: str) -> ConfigError:
    return ConfigError(f"{FIELD}: {p.name} offset {offset}: {what}")


def check_blf(path: str | Path) -> int:
    """Walk a .blf file's structure; returns the number of objects inside its containers, or
    raises a ConfigError naming the byte offset of the first thing that is wrong."""
    p = Path(path)
    data = p.read_bytes()
    size = len(data)
    if size < _FILE_HEADER.size:
        raise _blf_error(p, 0, f"{size} bytes, too short for a BLF file header ({_FILE_HEADER.size})")
    header = _FILE_HEADER.unpack_from(data, 0)
    if header[0] != b"LOGG":
        raise _blf_error(p, 0, f"no BLF signature (LOGG), found {header[0]!r}")
    header_size, file_size, declared_objects = header[1], header[10], header[12]
    if not _blf.FILE_HEADER_SIZE <= header_size <= size:
        raise _blf_error(p, 4, f"file header size {header_size} outside {_blf.FILE_HEADER_SIZE}..{size}")
    if file_size not in (0, header_size, size):  # header_size: a writer that never finished
        raise _blf_error(p, 16, f"the header gives a file size of {file_size} bytes, the file has {size}")
    inner = bytearray()
    pos = header_size
    while pos < size:
        if size - pos < _OBJ.size:
            if any(data[pos:]):
                raise _blf_error(p, pos, f"{size - pos} stray bytes after the last object")
            break
        signature, _, _, obj_size, obj_type = _OBJ.unpack_from(data, pos)
        if signature != b"LOBJ":
            raise _blf_error(p, pos, f"expected a BLF object (LOBJ), found {bytes(signature)!r}")
        if obj_size < _OBJ.size or pos + obj_size > size:
            raise _blf_error(
                p, pos, f"object of {obj_size} bytes does not fit the file ({size - pos} left): truncated?"
            )
        if obj_type == _blf.LOG_CONTAINER:
            inner += _container(p, pos, data[pos + _OBJ.size : pos + obj_size])
        pos += obj_size + obj_size % 4
    found = _inner_objects(p, bytes(inner))
    if declared_objects and found < declared_objects:
        raise _blf_error(
            p, 0, f"the header counts {declared_objects} objects, the file holds {found}: truncated?"
        )
    return found


def _container(p: Path, pos: int, body: bytes) -> bytes:
    if len(body) < _CONTAINER.size:
        raise _blf_error(p, pos, "log container too short for its header")
    method, uncompressed = _CONTAINER.unpack_from(body, 0)
    payload = body[_CONTAINER.size :]
    if method == _blf.NO_COMPRESSION:
        out = payload
    elif method == _blf.ZLIB_DEFLATE:
        try:
            out = zlib.decompress(payload)
        except zlib.error as e:
            raise _blf_error(p, pos, f"log container does not decompress ({e})") from None
    else:
        raise _blf_error(p, pos, f"log container with unknown compression method {method}")
    if uncompressed and len(out) != uncompressed:
        raise _blf_error(p, pos, f"log container holds {len(out)} bytes, its header says {uncompressed}")
    return out


def _inner_error(p: Path, offset: int, what: str) -> ConfigError:
    return ConfigError(f"{FIELD}: {p.name} log-container data offset {offset}: {what}")


def _inner_objects(p: Path, stream: bytes) -> int:
    """Objects in the concatenated container data (an object may span two containers); each
    starts with LOBJ within 4 padding bytes of the previous one, as python-can reads them."""
    pos = count = 0
    while pos < len(stream):
        found = stream.find(b"LOBJ", pos, pos + 8)
        if found < 0:
            if any(stream[pos:]):
                raise _inner_error(p, pos, "no BLF object (LOBJ) where the next one should start")
            break
        if len(stream) - found < _OBJ.size:
            raise _inner_error(p, found, "object header cut off: truncated?")
        _, header_size, _, obj_size, _ = _OBJ.unpack_from(stream, found)
        if obj_size < max(_OBJ.size, header_size) or found + obj_size > len(stream):
            raise _inner_error(p, found, f"object of {obj_size} bytes does not fit: truncated?")
        count += 1
        pos = found + obj_size
    return count
