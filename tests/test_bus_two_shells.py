"""Two shells on one machine: the README's ``busr bus monitor`` line in one process, its ``busr bus
send`` line in another, on the documented cross-process set-up (python-can's ``udp_multicast``;
``vcan0`` when it exists): the monitor prints the pair that was sent.

The send's exit status is not asserted: what the user checks here is what the monitor shows (a
send that waits for a node's confirmation finds none on this bus)."""

from __future__ import annotations

import os
import queue
import re
import shutil
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from ctrl_c import default_ctrl_c, stop_with_ctrl_c

ROOT = Path(__file__).resolve().parent.parent
LISTENING = "monitor: listening on"


def sh_blocks(markdown: Path) -> list[list[str]]:
    return [b.strip("\n").splitlines() for b in re.findall(r"```sh\n(.*?)```", markdown.read_text(), re.S)]


def documented_pair() -> tuple[str, str]:
    """The README's monitor and send lines of the ``udp_multicast`` block."""
    block = next(b for b in sh_blocks(ROOT / "README.md") if any("udp_multicast" in line for line in b))
    monitor = next(line for line in block if line.startswith("busr bus monitor "))
    send = next(line for line in block if line.startswith("busr bus send "))
    return monitor, send


def loopback_lines() -> list[str]:
    """The README's lines that give a machine without a default route its multicast route."""
    block = next(b for b in sh_blocks(ROOT / "README.md") if any("route add 239." in line for line in b))
    return [line.removeprefix("sudo ") for line in block]


def _lines(stream, q: queue.Queue) -> None:
    for line in stream:
        q.put(line)


def _wait_for(q: queue.Queue, seen: list[str], pattern: str, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while not any(re.search(pattern, line) for line in seen):
        try:
            seen.append(q.get(timeout=max(0.0, end - time.monotonic())))
        except queue.Empty:
            return False
    return True


def two_shells(monitor_line: str, send_line: str, prefix: list[str]) -> None:
    """Run the monitor line, then (once it listens) the send line, each as its own process."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    monitor = subprocess.Popen(
        [*prefix, "bash", "-c", f"exec {monitor_line}"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, preexec_fn=default_ctrl_c(),
    )  # fmt: skip
    out_q: queue.Queue = queue.Queue()
    err_q: queue.Queue = queue.Queue()
    for stream, q in ((monitor.stdout, out_q), (monitor.stderr, err_q)):
        threading.Thread(target=_lines, args=(stream, q), daemon=True).start()
    out: list[str] = []
    err: list[str] = []
    try:
        if not _wait_for(err_q, err, LISTENING, 120):
            monitor.kill()
            pytest.fail(f"the monitor did not start: {''.join(err)}")
        sent = subprocess.run(
            [*prefix, "bash", "-c", send_line], capture_output=True, text=True, env=env, timeout=120
        )
        ok = _wait_for(out_q, out, r"SERVO_CMD robot 1 .* servo_4=0\.0000 rad", 30)
        assert ok, f"monitor printed {out}; send printed {sent.stdout}{sent.stderr} (exit {sent.returncode})"
        thrust = [line for line in out if re.search(r"THRUST_CMD robot 1 .*crc ok", line)]
        assert thrust and all(f"thrust_{i}=1.0000 N" in thrust[0] for i in range(1, 5)), out
    finally:
        stop_with_ctrl_c(monitor, 30, read=False)  # Ctrl-C in shell 1 (the reader threads take its output)
        rc = monitor.returncode
    assert rc == 130, f"monitor exit {rc}: {''.join(err)}"  # interrupted, no traceback
    _wait_for(err_q, err, "busr: interrupted", 5)
    assert not any("Traceback" in line for line in err), err


@pytest.fixture
def namespace() -> Iterator[list[str]]:
    """A network namespace of its own (nothing but a loopback device, down): the prefix that runs
    a command in it.  Needs root and util-linux's unshare / nsenter."""
    if os.geteuid() != 0 or not (shutil.which("unshare") and shutil.which("nsenter") and shutil.which("ip")):
        pytest.skip("a network namespace needs root, unshare, nsenter and ip (util-linux, iproute2)")
    holder = subprocess.Popen(["unshare", "-n", "sleep", "600"])
    prefix = ["nsenter", "-t", str(holder.pid), "-n", "--"]
    try:
        end = time.monotonic() + 10
        while subprocess.run([*prefix, "true"], capture_output=True).returncode != 0:  # unshare done
            assert time.monotonic() < end, "unshare gave no namespace"
            time.sleep(0.05)
        yield prefix
    finally:
        holder.kill()
        holder.wait()


def test_the_loopback_route_lines_make_it_work_without_a_default_route(namespace: list[str]) -> None:
    """No default route, so no multicast route: the README's two lines give one on lo."""
    monitor, send = documented_pair()
    subprocess.run([*namespace, "ip", "link", "set", "lo", "up"], check=True)  # a new namespace's lo is down
    for line in loopback_lines():
        subprocess.run([*namespace, "bash", "-c", line], check=True)
    two_shells(monitor, send, namespace)


def test_the_same_two_shells_on_vcan0_when_it_exists() -> None:
    if not Path("/sys/class/net/vcan0").exists():
        pytest.skip(
            "no vcan0 (the README's three `ip link` lines make one; they need root and the vcan module)"
        )
    monitor, send = (
        line.replace(
            "--interface udp_multicast --channel 239.74.163.2", "--interface socketcan --channel vcan0"
        )
        for line in documented_pair()
    )
    two_shells(monitor, send, [])
