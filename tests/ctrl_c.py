"""Ctrl-C for the commands a test runs as their own processes, as a terminal gives it.

A process started in the background of a non-interactive shell (``cmd &`` in a script, ``nohup``,
some CI runners) inherits SIGINT ignored, and so would every command a test starts from it: a
``kill -INT`` would then be lost and the test would wait for a command that never stops.  The
commands run here take SIGINT at its default, as the foreground process of a terminal does, and a
command that does not stop in time is killed (with its children, QEMU say) before the test fails.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
from collections.abc import Callable
from pathlib import Path


def default_ctrl_c(then: Callable[[], None] | None = None) -> Callable[[], None]:
    """A ``preexec_fn``: SIGINT at its default in the child (then ``then``, e.g. a priority)."""

    def preexec() -> None:
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        if then is not None:
            then()

    return preexec


def descendants(pid: int) -> list[int]:
    """The processes below ``pid`` (Linux ``/proc``; none elsewhere)."""
    out: list[int] = []
    with contextlib.suppress(OSError):
        for task in Path(f"/proc/{pid}/task").iterdir():
            for child in (task / "children").read_text().split():
                out += [int(child), *descendants(int(child))]
    return out


def stop_with_ctrl_c(proc: subprocess.Popen, timeout: float, *, read: bool = True) -> tuple[str, str]:
    """Ctrl-C to ``proc`` (if it still runs) and, with ``read``, its output once it stopped (without:
    other readers take it); an AssertionError if it did not stop within ``timeout`` s, after killing
    it and everything it started."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    out = err = None
    try:
        if read:
            out, err = proc.communicate(timeout=timeout)
        else:
            proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        for pid in descendants(proc.pid):
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
        proc.kill()
        proc.wait()
        command = " ".join(map(str, proc.args))
        raise AssertionError(f"{command}: still running {timeout:g} s after Ctrl-C") from None
    return out or "", err or ""
