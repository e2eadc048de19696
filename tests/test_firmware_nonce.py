"""Cold boots of the authenticated command node (busr-fw.elf) under deterministic emulation
(``qemu-system-arm -icount``, no RNG modelled): the default build reports WEAK_NONCE and starts no
session, so a recorded AUTH_SYNC and a recorded authenticated session are refused on every boot;
the bench build (``--bench-weak-nonce``) starts sessions, says WEAK_NONCE, and its nonces are as
unique as QEMU keeps the boot counter (it does not: every -icount boot draws the same nonce)."""

from __future__ import annotations

import subprocess
import time
from contextlib import contextmanager
from pathlib import Path

import pytest
from pil_support import firmware
from test_firmware_node import ROBOT, Node, booted

from busr.protocol import secoc, spec
from busr.protocol.keys import load_keys
from busr.protocol.serial import frame_packet
from pil.link import SocketStream
from pil.runner import free_port, qemu_command

BOOTS = 25
ICOUNT = ("-icount", "shift=4,align=off,sleep=off")  # instruction-counted clock: every boot the same


@contextmanager
def cold_boot(fw, tmp: Path, name: str):
    port = free_port()
    with (tmp / f"qemu-{name}.log").open("wb") as log:
        proc = subprocess.Popen(
            qemu_command(fw, port, ICOUNT, image="fw"), stdin=subprocess.DEVNULL, stdout=log, stderr=log
        )
        try:
            stream = SocketStream(port, 30.0)
            yield Node(stream)
            stream.close()
        finally:
            proc.kill()
            proc.wait()


def _first_sec(node: Node, timeout: float = 10.0) -> dict:
    end = time.monotonic() + timeout
    while not node.sec and time.monotonic() < end:
        node.listen(0.05)
    assert node.sec, "no SEC_STATUS"
    return node.sec[0]


def _record(fw, tmp: Path) -> tuple[bytes, bytes, int]:
    """On a bench boot: an AUTH_SYNC and then 10 authenticated steps that the node applied.  The
    boot follows the host's clock (no -icount): under -icount with sleep=off the node's clock runs
    at its own pace, and a step must arrive within 2 ticks (40 ms) of the tick it names."""
    key = load_keys(fw.key_file).for_robot(ROBOT)
    with booted(fw, tmp, "record") as node:
        first = _first_sec(node)
        host = secoc.HostSession(key, ROBOT)
        host.adopt(first["nonce"])
        sync = host.sync()
        node.send(spec.SYNC.can_id(ROBOT), sync)
        end = time.monotonic() + 10
        while node.sec[-1]["nonce"] in (0, first["nonce"]) and time.monotonic() < end:
            node.listen(0.05)
        host.adopt(node.sec[-1]["nonce"])
        seen = len(node.status)
        steps = node.steps(host, 10)
        node.listen(0.2)
        assert any(s["wd_state"] == spec.WD_ACTIVE for s in node.status[seen:]), "steps not applied"
    return frame_packet(spec.SYNC.can_id(ROBOT), sync), steps, first["nonce"]


@pytest.fixture(scope="module")
def builds(tmp_path_factory: pytest.TempPathFactory):
    root = tmp_path_factory.mktemp("nonce")
    return firmware("stm32f407", "f32", root), firmware("stm32f407", "f32", root, bench=True)


def test_default_build_refuses_authenticated_commands_on_every_cold_boot(builds, tmp_path) -> None:
    default, bench = builds
    assert default.authenticated and not default.bench_weak_nonce
    sync, session, recorded_nonce = _record(bench, tmp_path)  # a session the bench build applied
    for boot in range(BOOTS):
        with cold_boot(default, tmp_path, f"default-{boot}") as node:
            sec = _first_sec(node)
            assert sec["flags"] & spec.SEC_WEAK_NONCE and sec["flags"] & spec.SEC_NO_SESSION, sec
            assert sec["nonce"] == 0
            node.stream.send(sync + session)  # the recorded AUTH_SYNC, then the recorded steps
            node.listen(0.3)
            assert node.status and all(s["wd_state"] == spec.WD_WAITING for s in node.status), boot
            assert node.sec[-1]["flags"] & spec.SEC_NO_SESSION and node.sec[-1]["nonce"] == 0
    print(f"\n{BOOTS} cold boots of the default build: WEAK_NONCE + NO_SESSION, recorded traffic refused")


def test_bench_build_says_weak_nonce_and_what_it_repeats(builds, tmp_path) -> None:
    _, bench = builds
    nonces = []
    for boot in range(BOOTS):
        with cold_boot(bench, tmp_path, f"bench-{boot}") as node:
            sec = _first_sec(node)
            assert sec["flags"] & spec.SEC_WEAK_NONCE and not sec["flags"] & spec.SEC_NO_SESSION
            nonces.append(sec["nonce"])
    # QEMU's flash is read-only to the guest and -kernel reloads it: the boot counter is not kept,
    # and with no RNG and an instruction-counted clock every boot computes the same nonce
    assert len(set(nonces)) == 1
    print(f"\n{BOOTS} cold boots of the bench build under -icount: {len(set(nonces))} distinct nonce(s)")
