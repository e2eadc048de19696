"""What authentication costs: instructions per verified command step on the Cortex-M4F (the
STM32F407 command node, busr-fw.elf, under QEMU) with and without authentication, and the CAN bus
load per robot at 50 Hz on 500 kbit/s, counted bit for bit on the frames a stream sends.

Instructions: QEMU with ``-singlestep -d exec,nochain`` logs every instruction executed; logging
is switched on through its monitor after boot, then steps go to the node over its serial link
(each written at once, the next after the node's next status frame, authenticated after its
next two, with the freshness explained above ``measure``), and every instruction
between the firmware's ``rx_mark_begin`` and ``rx_mark_end`` around ``busr_rx_frame`` (outside
the caller) is counted: a step is its THRUST_CMD + SERVO_CMD (+ AUTH_CMD) frames.

Bus load: each frame of a short authenticated stream of straight is laid out as on the wire
(SOF, 11-bit id, RTR, IDE, r0, DLC, data, CRC-15, then CRC delimiter, ACK, EOF and the 3-bit
intermission), with the stuff bits its content really needs (ISO 11898-1: after five equal bits,
from SOF to the end of the CRC), and the bits per robot per second are summed at 50 Hz.

    python benchmarks/auth_cost.py [--steps N] [--json FILE]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from target_cost import _PC, monitor_logging, symbols  # noqa: E402

from bus.can_bus import BusOptions  # noqa: E402
from bus.can_timing import WORST_FRAME_BITS, frame_bits  # noqa: E402
from bus.stream import run_stream  # noqa: E402
from busr.numeric.backends import make_backend  # noqa: E402
from busr.protocol import codec, secoc, spec  # noqa: E402
from busr.protocol.keys import load_keys, new_keys  # noqa: E402
from busr.protocol.serial import SER_FRAME, Deframer, frame_packet  # noqa: E402
from busr.scenario.files import load_scenario  # noqa: E402
from codegen.targets import resolve  # noqa: E402
from pil.build import build_firmware  # noqa: E402
from pil.link import SocketStream  # noqa: E402
from pil.runner import free_port, qemu_command  # noqa: E402
from pil.toolchain import ToolchainMissingError  # noqa: E402

BITRATE = spec.CAN_BITRATE
ROBOT = 1
VERIFY_MIN = 10_000  # instructions: a frame above ran the AES-CMAC (plain frames take a few hundred)


# ------------------------------------------------------------------------------------ bus load


def bus_load(seconds: float = 2.0) -> dict:
    """Bits per robot per second of an authenticated and a plain stream of straight."""
    cfg = dataclasses.replace(load_scenario("straight"), duration=seconds, metrics_start=0.0)
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        kf = Path(tmp) / "k.keys"
        new_keys(kf, list(range(1, cfg.n + 1)))
        for mode, keys in (("authenticated", load_keys(str(kf))), ("plain", None)):
            frames: list[tuple[int, bytes]] = []

            def keep(k, msgs, frames=frames):
                frames.extend((m.arbitration_id, bytes(m.data)) for m in msgs)
                return msgs

            run_stream(
                cfg, lambda: make_backend("f64"), "adrc", "limited", BusOptions("virtual", f"load-{mode}"),
                keys=keys, compare=False, tamper=keep,
            )  # fmt: skip
            bits = [frame_bits(i, d) for i, d in frames]
            per_robot = sum(bits) / cfg.n / seconds
            out[mode] = {
                "frames_per_step": len(frames) / cfg.steps / cfg.n,
                "bits_per_frame_mean": statistics.fmean(bits),
                "bits_per_frame_max": max(bits),
                "bits_per_robot_per_s": per_robot,
                "share_of_bus_per_robot": per_robot / BITRATE,
            }
        report = (spec.STATUS, spec.SEC_STATUS, spec.SEC_TICK, spec.SEC_MAC)  # the status report, 10 Hz
        out["mcu_status_bits_per_robot_per_s"] = sum(10 * frame_bits(m.can_id(1), bytes(8)) for m in report)
        out["worst_case_frame_bits"] = WORST_FRAME_BITS
    return out


# ------------------------------------------------------------------------------------ instructions


def count_frames(log: Path, elf: Path) -> list[int]:
    """Instructions inside busr_rx_frame per received frame, from an exec log: every logged
    instruction from ``rx_mark_begin`` to ``rx_mark_end``, the caller's own left out."""
    syms = symbols(elf)
    begin, end = syms["rx_mark_begin"][0], syms["rx_mark_end"][0]
    lo, size = syms.get("handle_frame") or syms["main"]  # the caller, inlined into main or not
    with log.open("rb") as f:
        pcs = [int(m.group(1), 16) for m in map(_PC.search, f) if m]
    starts = [i for i, pc in enumerate(pcs) if pc == begin]
    counts = []
    for s in starts:
        stop = next((j for j in range(s + 1, len(pcs)) if pcs[j] == end), None)
        if stop is not None:
            counts.append(sum(1 for pc in pcs[s + 1 : stop] if not lo <= pc < lo + size))
    return counts


def _statuses(stream: SocketStream, d: Deframer, seconds: float) -> list[tuple[int, bytes]]:
    out, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            chunk = stream.recv(max(0.005, end - time.monotonic()))
        except TimeoutError:
            break
        for b in chunk:
            if d.feed(b) == SER_FRAME:
                out.append((d.can_id, d.data))
    return out


# The freshness of the benchmark's steps.  Under -singlestep with the instruction log the node
# sends its status report long after it made it (the UART under the log is slow), so a report's
# tick is far behind on arrival; but the node's emulated clock is the host's (no -icount) and its
# tick counts from its SysTick start, so the periods since QEMU started bound it from above, less
# the boot (a few ms, within the receiver's early margin of 3 ticks).  Each step names that bound.


def measure(plain: bool, steps: int, tmp: Path) -> dict:
    name = "plain" if plain else "authenticated"
    target, backend = resolve("stm32f407", "f32")
    fw = build_firmware(target, backend, tmp / name, plain=plain, bench_weak_nonce=not plain)  # no RNG
    key = None if plain else load_keys(fw.key_file).for_robot(ROBOT)
    log, sock = tmp / f"exec-{name}.log", tmp / f"monitor-{name}.sock"
    port = free_port()
    extra = ("-singlestep", "-D", str(log), "-monitor", f"unix:{sock},server=on,wait=off")
    started = time.monotonic()  # the node's emulated clock is the host's, from here
    proc = subprocess.Popen(
        qemu_command(fw, port, extra, image="fw"), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        stream, d = SocketStream(port, 30.0), Deframer()
        sec_id = spec.SEC_STATUS.can_id(ROBOT)
        seen = _statuses(stream, d, 0.5)
        end = time.monotonic() + 30.0  # a slow start (-singlestep on a loaded host): wait for a SEC_STATUS
        while key is not None and not any(i == sec_id for i, _ in seen) and time.monotonic() < end:
            seen += _statuses(stream, d, 0.2)
        host = None
        if key is not None:
            host = secoc.HostSession(key, ROBOT)
            sec = [codec.decode(spec.SEC_STATUS, x) for i, x in seen if i == sec_id]
            if not sec:
                raise RuntimeError("the authenticated node sent no SEC_STATUS within 30 s")
            host.adopt(int(sec[-1]["nonce"]))
        if host:  # the node's tick is at most the periods since QEMU started (see EARLY_S)
            host.clock(0, started)
        with monitor_logging(sock):
            for k in range(1, steps + 1):
                now = time.monotonic()
                c = host.counter_of_next(now) if host else k % 16
                t = codec.encode(
                    spec.THRUST, {f"thrust_{i + 1}": 1.0 + 0.1 * i for i in range(4)}, ROBOT, c
                ).data
                s = codec.encode(spec.SERVO, {f"servo_{i + 1}": 0.05 * i for i in range(4)}, ROBOT, c).data
                wire = frame_packet(spec.THRUST.can_id(ROBOT), t) + frame_packet(spec.SERVO.can_id(ROBOT), s)
                if host:
                    wire += frame_packet(spec.AUTH.can_id(ROBOT), host.auth(t, s, now))
                stream.send(wire)
                end = time.monotonic() + 1.0
                heard = 0  # two status frames (200 ms) before the next step: its alive counter, the
                while True:  # tick's low bits, may then jump any amount (the watchdog expired)
                    got = _statuses(stream, d, 0.01)
                    heard += sum(1 for i, _ in got if i == spec.STATUS.can_id(ROBOT))
                    if heard >= (2 if host else 1) or time.monotonic() > end:
                        break
        stream.close()
    finally:
        proc.kill()
        proc.wait()
    counts = count_frames(log, fw.image("fw"))
    log.unlink()
    if plain:  # frames alternate thrust, servo
        step = [counts[i] + counts[i + 1] for i in range(0, len(counts) - 1, 2)]
        frames = [statistics.fmean(counts[0::2]), statistics.fmean(counts[1::2])]
    else:  # a verified step ends with the frame that ran the CMAC (tens of thousands of instructions)
        ends = [j for j in range(2, len(counts)) if counts[j] > VERIFY_MIN]
        step = [counts[j - 2] + counts[j - 1] + counts[j] for j in ends]
        frames = [statistics.fmean(counts[j - k] for j in ends) for k in (2, 1, 0)]
    out = {
        "image": name,
        "steps_sent": steps,
        "steps": len(step),
        "instructions_per_step": {"mean": statistics.fmean(step), "min": min(step), "max": max(step)},
        "instructions_per_frame": frames,
        "flash_bytes": fw.images["fw"].flash,
        "ram_bytes": fw.images["fw"].ram,
        "stack_bytes": fw.images["fw"].stack,
    }
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=20, help="command steps to log")
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args()
    try:
        with tempfile.TemporaryDirectory(prefix="busr-auth-") as tmp:
            rows = [measure(plain, args.steps, Path(tmp)) for plain in (True, False)]
    except ToolchainMissingError as e:
        print(f"auth_cost: {e}", file=sys.stderr)
        return 3
    load = bus_load()
    plain, auth = rows
    print("Cortex-M4F (STM32F407 command node on QEMU netduinoplus2), instructions per command step:")
    for r in rows:
        i = r["instructions_per_step"]
        frames = " + ".join(f"{x:.0f}" for x in r["instructions_per_frame"])
        print(
            f"  {r['image']:<13} {i['mean']:>8.0f} ({i['min']}..{i['max']})  frames {frames}  "
            f"flash {r['flash_bytes']} B, RAM {r['ram_bytes']} B, stack {r['stack_bytes']} B, "
            f"{r['steps']} of {r['steps_sent']} steps"
        )
    extra = auth["instructions_per_step"]["mean"] - plain["instructions_per_step"]["mean"]
    us = extra / 168e6 * 1e6
    print(f"  verification: {extra:.0f} more instructions per step ({us:.0f} us at 168 MHz, one cycle each)")
    print(f"CAN bus load per robot at 50 Hz on {BITRATE // 1000} kbit/s (frames of a straight stream):")
    for mode in ("plain", "authenticated"):
        m = load[mode]
        print(
            f"  {mode:<13} {m['frames_per_step']:.0f} frames/step, {m['bits_per_frame_mean']:.1f} bits/frame "
            f"(max {m['bits_per_frame_max']}), {m['bits_per_robot_per_s']:.0f} bit/s = "
            f"{100 * m['share_of_bus_per_robot']:.2f} % of the bus"
        )
    s = load["mcu_status_bits_per_robot_per_s"]
    print(
        f"  + the MCU's status report (STATUS, SEC_STATUS, SEC_TICK, SEC_MAC) at 10 Hz: {s} bit/s = "
        f"{100 * s / BITRATE:.2f} %"
    )
    if args.json:
        Path(args.json).write_text(json.dumps({"steps": rows, "bus_load": load}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
