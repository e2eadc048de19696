"""``busr firmware run --qemu``: the STM32F407 command node (``busr-fw.elf``, built as ``busr
firmware build`` builds it, or given with ``--elf``) on QEMU's netduinoplus2 with USART1 on a
pseudo-terminal, as a node to try ``busr bus send | estop | stream | monitor --serial PTY``
against, until Ctrl-C (or ``--duration``)."""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from busr.cli.checks import check_float, input_file, output_dir
from busr.cli.util import log, progress
from busr.errors import ConfigError
from busr.numeric.backends import Backend
from codegen.config_file import ConfigFile, read_config_file
from codegen.targets import Target, resolve
from pil.build import MAX_ROBOTS, FirmwareBuild, build_firmware
from pil.elf import check_node_image
from pil.qemu_node import QemuNode
from pil.size_report import Image

TARGET = "stm32f407"
POLL_S = 0.2


def check(args: argparse.Namespace) -> tuple[Target, Backend, ConfigFile | None]:
    """Every option, before anything is built or started: the target, the backend and the config
    (read), resolved once for the build."""
    target, backend = resolve(TARGET, args.numeric)
    if not 1 <= args.robot <= 15:
        raise ConfigError(f"robot: id {args.robot} outside 1..15")
    check_float(args.duration, "duration", positive=True)
    input_file(args.config, "config")
    config = read_config_file(args.config) if args.config else None
    if config is not None and config.cfg.n > MAX_ROBOTS:
        raise ConfigError(f"config: the firmware holds {MAX_ROBOTS} robots")
    input_file(args.key, "key")
    output_dir(args.out, "out", parents=True)
    if args.elf:

        input_file(args.elf, "elf")
        check_node_image(Path(args.elf))
        if args.key or args.plain or args.out or args.config:
            raise ConfigError(
                "elf: an image given with --elf is run as it is (no --key, --plain, --out, --config)"
            )
    elif not (args.key or args.plain):
        raise ConfigError(
            f"key: give --key FILE with robot {args.robot}'s key (busr keys new --robot {args.robot} --out "
            "FILE; the host then passes --auth FILE), or --plain for a node without authentication"
        )
    return target, backend, config


def node_build(
    args: argparse.Namespace, tmp: Path, target: Target, backend: Backend, config: ConfigFile | None
) -> FirmwareBuild:
    """The image to run: ``--elf`` as given, else built as ``busr firmware build`` builds it."""
    if args.elf:
        image = Image(str(Path(args.elf).resolve()), 0, 0)
        return FirmwareBuild(
            TARGET, args.numeric, "", [], None, MAX_ROBOTS, 0, {"fw": image}, robot_id=args.robot
        )
    out = Path(args.out) if args.out else tmp / "build"
    with progress(None, f"build {TARGET} {args.numeric}", unit="file") as bar:
        return build_firmware(
            target, backend, out, config, board=args.board,
            robot_id=args.robot, key_file=Path(args.key) if args.key else None, plain=args.plain,
            bench_weak_nonce=not args.plain,  # QEMU models no RNG: a default build starts no session
            progress=lambda name: bar.update(1),
        )  # fmt: skip


def run_main(args: argparse.Namespace) -> int:

    target, backend, config = check(args)
    with tempfile.TemporaryDirectory(prefix="busr-run-") as tmp:
        fw = node_build(args, Path(tmp), target, backend, config)
        auth = (
            f"authenticated, key from {fw.key_file}" if fw.authenticated else "plain E2E, no authentication"
        )
        what = args.elf or f"{fw.image('fw')} ({auth})"
        with QemuNode(fw, Path(tmp)) as q:
            print(f"node on {q.pty}: use --serial {q.pty}", flush=True)
            log.info(
                f"firmware run: robot {args.robot}, {what}, on qemu-system-arm -M netduinoplus2; Ctrl-C stops"
            )
            end = time.monotonic() + args.duration if args.duration else None
            try:
                while q.running() and (end is None or time.monotonic() < end):
                    time.sleep(POLL_S)
            except KeyboardInterrupt:
                pass
            if not q.running():
                tail = q.log.read_text(errors="replace").strip().splitlines()[-1:]
                raise RuntimeError(f"QEMU stopped by itself ({q.proc.returncode}): {' '.join(tail)}")
    print("node stopped", flush=True)
    return 0
