"""Whether a ``bus stream`` delivered: every pair sent was applied, and no node rejected a frame.

On CAN the nodes are in this process, so the count is exact.  Over serial the plant follows the
line's local model (what a correct node decodes from the bytes written); the device's own word is
its status frames: its reject counters (saturating at 255), its fault flags (a pair dropped), its
watchdog.  The device cannot report how many pairs it applied, so a device that rejected N frames
has not applied up to N of its pairs, and one whose watchdog never went ACTIVE applied none.
"""

from __future__ import annotations

from bus.stream import StreamReport
from busr.cli.util import plural
from busr.protocol.spec import WD_ACTIVE


def problems(report: StreamReport) -> list[str]:
    """One line per robot whose pairs were not all applied (empty: the stream delivered)."""
    c = report.counts
    out = []
    for robot, rc in sorted(c.robots.items()):
        if not rc.pairs_sent:
            continue
        where = "the line's local model" if report.link is not None else "its node"
        if rc.pairs_applied < rc.pairs_sent or rc.rejected:
            rej = f": rejected {_reasons(rc.rejected)}" if rc.rejected else ""
            out.append(
                f"robot {robot}: {rc.pairs_sent - rc.pairs_applied} of {rc.pairs_sent} pairs not applied "
                f"by {where}{rej}"
            )
        if report.link is not None:
            out += _device(robot, rc.pairs_sent, rc.line, report.link["devices"].get(str(robot)))
    return out


def _device(robot: int, sent: int, port: str | None, d: dict | None) -> list[str]:
    """What robot's node on ``port`` said about the stream, when it is not 'every pair applied'."""
    if d is None:
        return [f"robot {robot}: no status frame from its node on {port}: nothing confirms its {sent} pairs"]
    if d["accepted_everything"]:
        return []
    said = []
    rejects = {k.removeprefix("rej_"): v for k, v in d["rejects_during_stream"].items() if v}
    if rejects:
        total = sum(rejects.values())
        at_least = "at least " if d["saturated_counters"] else ""
        full = ", counters saturated" if at_least else ""
        said.append(
            f"rejected {at_least}{plural(total, 'frame')} ({_reasons(rejects)}{full}): "
            f"up to {sent if at_least else min(total, sent)} of its {sent} pairs not applied"
        )
    if "DROPPED" in d["flags_during_stream"] and not rejects:  # a rejected servo frame drops its thrust
        said.append("dropped thrust frames unpaired (its DROPPED flag; the node does not say how many)")
    if d["expired_during_stream"]:
        said.append(f"its watchdog expired {d['expired_during_stream']} times mid-stream")
    if not d["active_during_stream"]:
        said.append(f"its watchdog never went ACTIVE: none of its {sent} pairs applied")
    elif d["last_during_stream"] is not None and d["last_during_stream"]["wd_state"] != WD_ACTIVE:
        said.append("its watchdog was not ACTIVE at the end of the stream")
    if not said:
        said.append("rejected frames (its REJECTED flag)")
    return [f"robot {robot}: its node on {port} " + "; ".join(said)]


def _reasons(by_reason: dict[str, int]) -> str:
    return ", ".join(f"{k} {v}" for k, v in by_reason.items())
