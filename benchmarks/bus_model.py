"""STOP delivery and command loss on a busy CAN bus, for 1..15 authenticated robots, with and
without a lowest-priority flood, on the firmware's receive path and on the one it replaced
(bus.rx_model: the discrete-event bus at 500 kbit/s, the receive path's C code per node).

    python benchmarks/bus_model.py [--robots 15] [--flood 0.3] [--seconds 4] [--stops 20] [--seed 1]
                                   [--json FILE]

Deterministic: the seed is printed, and the same arguments print the same table.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bus.rx_model import FRAME_TIME_US, ISR_LATENCY_US, Result, Scenario, ring_size, run  # noqa: E402


def row(new: Result, old: Result) -> str:
    sc = new.scenario
    return (
        f"| {sc.robots:>2} | {100 * sc.flood:>3.0f} % | {100 * new.bus_load:>4.0f} % "
        f"| {new.latency_max:>5.0f} | {new.stops_missed:>3} | {new.own_lost:>3} of {new.own_sent:>5} "
        f"| {new.ring_peak:>2} "
        f"| {old.stops_missed_by_any:>2} of {len(old.stop_starts):>2} | {old.latency_max / 1000:>5.1f} "
        f"| {100 * old.own_lost / max(old.own_sent, 1):>5.1f} % | {100 * old.steps_lost_max:>5.1f} % |"
    )


HEADER = (
    "| robots | flood | bus load | STOP latency max (us) | (STOP, node) missed | own commands lost "
    "| ring peak | old: STOPs missed by a node | old: latency max (ms) | old: commands lost "
    "| old: worst node's steps lost |\n"
    "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", type=int, default=15, help="1..N robots (default 15)")
    ap.add_argument("--flood", type=float, default=0.3, help="flood share of the bus bits (default 0.3)")
    ap.add_argument("--seconds", type=float, default=4.0, help="model time per run (default 4)")
    ap.add_argument("--stops", type=int, default=20, help="broadcast STOPs per run (default 20)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", metavar="FILE")
    args = ap.parse_args()
    if not 1 <= args.robots <= 15 or not 0 <= args.flood < 1 or args.seconds <= 0 or args.stops < 1:
        print("bus_model: --robots 1..15, --flood in [0, 1), --seconds > 0, --stops >= 1", file=sys.stderr)
        return 2
    print(
        f"seed {args.seed}, {args.seconds:g} s per run, {args.stops} STOPs per run at random times; "
        f"one frame time {FRAME_TIME_US:.0f} us, interrupt latency {ISR_LATENCY_US:.0f} us; "
        f"ring {ring_size()} frames (old path: 16, accept-all)\n"
    )
    print(HEADER)
    rows = []
    for flood in (0.0, args.flood):
        for n in range(1, args.robots + 1):
            kw = dict(robots=n, flood=flood, seconds=args.seconds, stops=args.stops, seed=args.seed)
            new, old = run(Scenario(**kw, path="new")), run(Scenario(**kw, path="old"))
            print(row(new, old), flush=True)
            rows.append({"new": asdict(new), "old": asdict(old)})
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
