"""``busr firmware run --qemu``: builds the command node, runs it on QEMU, prints the pseudo-terminal
it opened; ``busr bus send --serial PTY`` drives it (its status frames go from WAITING, no pair
yet, to EXPIRED with TIMEOUT seen: pairs were applied, then stopped) and Ctrl-C stops node and
QEMU cleanly.  The send's own exit status is not asserted (what the node reports is)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

from ctrl_c import default_ctrl_c, descendants, stop_with_ctrl_c
from pil_support import need_toolchain

ROOT = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
BUSR = [sys.executable, "-m", "busr"]


def busr(*argv: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([*BUSR, *argv], capture_output=True, text=True, env=ENV, timeout=timeout)


def last_status(pty: str, robot: int) -> str:
    """The last STATUS line of the robot that ``busr bus monitor --serial`` prints in 1.5 s."""
    mon = busr("bus", "monitor", "--serial", pty, "--duration", "1.5")
    assert mon.returncode == 0, mon.stderr
    lines = [line for line in mon.stdout.splitlines() if re.search(rf"\bSTATUS robot {robot} .*crc ok", line)]
    assert lines, f"no status frames from the node: {mon.stdout}"
    return lines[-1]


def test_the_node_runs_on_qemu_takes_a_pair_and_stops_on_ctrl_c(tmp_path: Path) -> None:
    need_toolchain("stm32f407")
    out_dir = str(tmp_path / "build" / "node")  # its parent is new: created
    run = subprocess.Popen(
        [*BUSR, "firmware", "run", "--qemu", "--plain", "--robot", "3", "--out", out_dir],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV, preexec_fn=default_ctrl_c(),
    )  # fmt: skip
    try:
        assert run.stdout is not None
        first = run.stdout.readline()  # blocks while it builds and boots
        m = re.fullmatch(r"node on (\S+): use --serial \1\n", first)
        assert m, f"{first!r} {run.stderr.read() if run.poll() is not None else ''}"
        pty = m.group(1)
        assert (tmp_path / "build" / "node" / "busr-fw.elf").is_file()  # built as busr firmware build does
        assert "wd_state=WAITING" in last_status(pty, 3)  # booted, no pair yet
        sent = busr(
            "bus", "send", "--serial", pty, "--robot", "3", "--thrust", "1", "1", "1", "1",
            "--servo", "0", "0", "0", "0", "--repeat", "10",
        )  # fmt: skip
        status = last_status(pty, 3)
        assert "wd_state=EXPIRED" in status and "TIMEOUT" in status, (status, sent.stdout, sent.stderr)
        assert all(f"rej_{k}=0" in status for k in ("length", "crc", "counter", "range", "pair")), status
        qemu = [c for c in descendants(run.pid) if "qemu" in Path(f"/proc/{c}/cmdline").read_text()]
        assert len(qemu) == 1, qemu
    finally:
        out, err = stop_with_ctrl_c(run, 60)
    assert run.returncode == 0, err
    assert out.strip().endswith("node stopped") and "Traceback" not in err, (out, err)
    end = time.monotonic() + 5
    while Path(f"/proc/{qemu[0]}").exists():  # QEMU went with it
        assert time.monotonic() < end, "QEMU still runs"
        time.sleep(0.05)
    # the image built before runs again with --elf; the PIL image of the same build is refused
    again = busr(
        "firmware", "run", "--qemu", "--elf", f"{out_dir}/busr-fw.elf", "--duration", "2", timeout=180
    )
    assert again.returncode == 0 and again.stdout.startswith("node on /dev/"), again.stderr
    pil = busr("firmware", "run", "--qemu", "--elf", f"{out_dir}/busr-pil.elf")
    assert pil.returncode == 2 and "is a PIL image" in pil.stderr and pil.stderr.count("\n") == 1, pil.stderr


def test_a_node_without_key_or_plain_is_a_one_line_error() -> None:
    r = busr("firmware", "run", "--qemu", "--robot", "2")
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "--key FILE" in r.stderr and "busr keys new --robot 2" in r.stderr
