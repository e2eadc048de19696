"""The two ways a command ends in error, and their exit codes.

``ConfigError``: something the user gave cannot work (an option, a path, a config field); the
message starts with the name of the option or field and says the fix.  Exit code 2.
``DivergenceError``: a run left the limits it was configured with (the plant blew up, a robot
left ``limits.position``); the message names the robot, the step and the value.  Exit code 1.
Both are printed by the CLI as one line on stderr.
"""

from __future__ import annotations

EXIT_CONFIG = 2
EXIT_DIVERGED = 1


class ConfigError(ValueError):
    """A configuration that cannot work; the message names the field."""


class DivergenceError(RuntimeError):
    """A run whose state left its limits; the message names the first robot, step and value."""


def one_line(message: object) -> str:
    """``message`` as a single line (newlines and runs of blanks become one space)."""
    return " ".join(str(message).split())
