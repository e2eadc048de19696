"""Robot keys of the authenticated mode: one AES-128 key per robot, in a key file or an
environment variable, never in the repository and never printed.

Key file (TOML, written by ``busr keys new`` with mode 0600; a file that others can read is
refused, as ssh refuses a loose private key)::

    [keys]
    1 = "00112233445566778899aabbccddeeff"

Environment variable (``--auth env:NAME``): ``NAME="1=0011...eeff,2=..."``.
"""

from __future__ import annotations

import os
import secrets
import stat
import tempfile
import tomllib
from pathlib import Path

from busr.errors import ConfigError
from busr.protocol.secoc import KEY_BYTES
from busr.protocol.spec import MAX_ROBOT

ENV_PREFIX = "env:"
HEADER = (
    "# busr robot keys: AES-128 keys of the authenticated thruster commands (docs/protocol.md).\n"
    "# Secret: keep this file mode 0600, out of repositories, logs and backups you do not control.\n"
)


class Keys(dict[int, bytes]):
    """robot -> 16-byte key; its repr never shows a key."""

    source: str = ""

    def __repr__(self) -> str:
        return f"Keys(robots={sorted(self)}, source={self.source!r})"

    __str__ = __repr__

    def for_robot(self, robot: int) -> bytes:
        if robot not in self:
            raise ConfigError(
                f"auth: no key for robot {robot} in {self.source} (add one: busr keys new --robot {robot} "
                f"--out FILE)"
            )
        return self[robot]


def _robot(text: str, where: str) -> int:
    try:
        r = int(text)
    except ValueError:
        raise ConfigError(f"auth: {where}: robot {text!r} is not a number") from None
    if not 1 <= r <= MAX_ROBOT:
        raise ConfigError(f"auth: {where}: robot {r} outside 1..{MAX_ROBOT}")
    return r


def _key(text: object, robot: int, where: str) -> bytes:
    try:
        k = bytes.fromhex(str(text))
    except ValueError:
        k = b""
    if len(k) != KEY_BYTES:
        raise ConfigError(f"auth: {where}: the key of robot {robot} is not {2 * KEY_BYTES} hex digits")
    return k


def _add(keys: Keys, robot: int, hex_key: object, where: str) -> None:
    """One robot's key; a robot named twice (``1`` and ``01``) is refused, not overwritten."""
    if robot in keys:
        raise ConfigError(f"auth: {where}: robot {robot} is given twice (keep one key per robot)")
    keys[robot] = _key(hex_key, robot, where)


def load_keys(source: str) -> Keys:
    """The keys of a key file path or of ``env:NAME``; one-line ConfigErrors otherwise."""
    keys = Keys()
    if source.startswith(ENV_PREFIX):
        name = source[len(ENV_PREFIX) :]
        text = os.environ.get(name)
        if not text:
            raise ConfigError(f"auth: environment variable {name} is not set")
        for item in text.replace(",", " ").split():
            robot_text, _, hex_key = item.partition("=")
            _add(keys, _robot(robot_text, name), hex_key, name)
    else:
        p = Path(source)
        if not p.is_file():
            raise ConfigError(f"auth: no key file {p} (make one: busr keys new --robot N --out {p})")
        if os.name == "posix" and p.stat().st_mode & (stat.S_IRWXG | stat.S_IRWXO):
            raise ConfigError(f"auth: {p} can be read by others: chmod 600 {p}")
        try:
            table = tomllib.loads(p.read_text(encoding="utf-8")).get("keys", {})
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
            raise ConfigError(f"auth: {p} is not a key file: {e}") from None
        if not isinstance(table, dict):
            raise ConfigError(
                f"auth: {p} is not a key file: [keys] must be a table of robot = \"hex key\", "
                f"got {type(table).__name__}"
            )
        for robot_text, hex_key in table.items():
            _add(keys, _robot(robot_text, str(p)), hex_key, str(p))
    if not keys:
        raise ConfigError(f"auth: no keys in {source}")
    keys.source = source
    return keys


def new_keys(path: Path, robots: list[int], replace: bool = False) -> list[int]:
    """Add fresh random keys for ``robots`` to the key file ``path`` (created with mode 0600);
    an existing robot's key is kept unless ``replace``.  Returns the robots given a new key."""
    existing: dict[int, bytes] = dict(load_keys(str(path))) if path.exists() else {}
    for r in robots:
        _robot(str(r), "--robot")
    taken = [r for r in robots if r in existing]
    if taken and not replace:
        raise ConfigError(
            f"robot: {path} already holds a key for robot {', '.join(map(str, taken))} "
            "(--replace makes a new one; that robot's firmware must then be rebuilt)"
        )
    for r in robots:
        existing[r] = secrets.token_bytes(KEY_BYTES)
    text = HEADER + "[keys]\n" + "".join(f'{r} = "{existing[r].hex()}"\n' for r in sorted(existing))
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".keys.", dir=path.parent)  # mkstemp: mode 0600
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.chmod(tmp, 0o600)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return list(robots)
