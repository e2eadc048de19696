"""The inter-robot link model of a scenario's ``[comms]`` table (docs/config.md).

Robot j broadcasts on its own period; every robot i that hears j (a slot of i's controller)
receives each message after the link's latency plus a random jitter, unless the message is
lost (independently, or in bursts of a Gilbert-Elliott chain) or the link is down (the
topology schedule switches graphs at given times; outages take links down for intervals).  A
message gets through only if its link is up when it is sent and when it arrives.  Nothing here
depends on a message's payload, so the whole run's deliveries are drawn up front
(``link_table``): per link and step, the send step of the newest message received so far.
Draws come from ``numpy.random.default_rng([seed, i, j])`` per link (i hears j), so a run
gives the same deliveries alone or batched with others.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from busr.errors import ConfigError

METHODS = ("position", "error")
DEFAULT_MAX_AGE = 3.0
"""s: the default ``comms.max_age`` (also the parameter when ``[comms]`` is absent, where every
message is 0 s old)."""
TIME_TOL = 1e-9  # s: a delivery due within this of t_k is delivered at step k

Hears = tuple[tuple[tuple[int, float], ...], ...]


@dataclass(frozen=True)
class Phase:
    """One graph of the topology schedule, in force from ``start`` to the next one's start."""

    start: float
    hears: Hears  # per robot i: (j, a_ij) it hears in this graph


@dataclass(frozen=True)
class Outage:
    """Links down over [start, end): robot ``robot`` hears nobody in ``senders`` (None: any)."""

    start: float
    end: float
    robot: int | None  # receiver, 0-based; None: every robot
    sender: int | None  # 0-based; None: every sender

    def covers(self, i: int, j: int) -> bool:
        return (self.robot is None or self.robot == i) and (self.sender is None or self.sender == j)


@dataclass(frozen=True)
class Comms:
    """A parsed ``[comms]`` table."""

    seed: int
    period: tuple[float, ...]  # per robot, s
    phase: tuple[float, ...]  # per robot, s: first broadcast
    latency: float  # s
    jitter: float  # s: uniform extra latency in [0, jitter]
    loss: float  # mean share of messages lost, per link
    burst_length: float | None  # mean messages per loss burst (Gilbert-Elliott); None: independent
    max_age: float  # s
    method: str  # "position" or "error"
    schedule: tuple[Phase, ...]  # phases[0].start == 0: the [graph] (or the first listed graph)
    outages: tuple[Outage, ...] = ()
    dwell: float | None = None  # s: the leader must reach every robot jointly over each window
    age_discount: float | None = None  # s: eq. 23 weight a_ij T / (T + age); None: no discount

    def graph_at(self, t: float) -> Hears:
        k = max(i for i, p in enumerate(self.schedule) if p.start <= t + TIME_TOL)
        return self.schedule[k].hears

    def segments(self, end: float) -> list[tuple[float, float, Hears]]:
        """(start, end, graph in force with the outages removed) over [0, end), in order."""
        cuts = {0.0, *(p.start for p in self.schedule), *(o.start for o in self.outages),
                *(o.end for o in self.outages)}  # fmt: skip
        times = sorted(t for t in cuts if 0.0 <= t < end)
        out = []
        for a, b in zip(times, [*times[1:], end], strict=True):
            down = [o for o in self.outages if o.start <= a < o.end]
            g = self.graph_at(a)
            out.append((a, b, tuple(tuple((j, w) for j, w in row if not any(o.covers(i, j) for o in down))
                                    for i, row in enumerate(g))))  # fmt: skip
        return out


def union_graph(phases: Sequence[Phase], where: Callable[[int], str]) -> Hears:
    """Every link of any graph (the controller's neighbour slots), j ascending; a link keeps one
    weight in every graph (a_ij is a firmware constant)."""
    n = len(phases[0].hears)
    rows: list[dict[int, float]] = [{} for _ in range(n)]
    for k, ph in enumerate(phases):
        for i, row in enumerate(ph.hears):
            for j, w in row:
                if j in rows[i] and rows[i][j] != w:
                    raise ConfigError(
                        f"{where(k)}: robot {i + 1} hears robot {j + 1} with weight {w:g}, another graph "
                        f"gives {rows[i][j]:g}; a link keeps one weight (a_ij is a firmware constant)"
                    )
                rows[i][j] = w
    return tuple(tuple(sorted(r.items())) for r in rows)


# ----------------------------------------------------------------------------------------
# deliveries


def send_steps(period: float, phase: float, h: float, steps: int) -> np.ndarray:
    """Control steps at which a robot broadcasts: the first step at or after each phase + m period."""
    span = (steps * h - phase) / period  # a phase beyond the run: no message
    if not span >= -1.0:
        return np.zeros(0, dtype=np.int64)
    m = np.arange(int(math.floor(span)) + 2)
    k = np.ceil((phase + m * period) / h - TIME_TOL).astype(np.int64)
    return np.unique(k[(k >= 0) & (k < steps)])


def _lost(rng: np.random.Generator, count: int, loss: float, burst: float | None) -> np.ndarray:
    """Which of ``count`` consecutive messages are lost: independent draws, or a Gilbert-Elliott
    chain (everything lost in the bad state) with mean burst ``burst`` messages and mean rate
    ``loss``, started from its stationary distribution."""
    if loss <= 0.0:
        return np.zeros(count, dtype=bool)
    if burst is None:
        return rng.random(count) < loss
    p_bg = 1.0 / burst
    p_gb = min(1.0, loss * p_bg / (1.0 - loss))
    out = np.zeros(count, dtype=bool)
    bad = bool(rng.random() < loss)
    pos = 0
    while pos < count:
        run = int(rng.geometric(p_bg if bad else p_gb))
        out[pos : pos + run] = bad
        pos += run
        bad = not bad
    return out


def _up(comms: Comms, i: int, j: int, t: np.ndarray) -> np.ndarray:
    """Whether link i <- j is up at times ``t``."""
    starts = np.array([p.start for p in comms.schedule])
    phase = np.searchsorted(starts, t + TIME_TOL, side="right") - 1
    member = np.array([any(k == j for k, _ in p.hears[i]) for p in comms.schedule])
    up = member[np.maximum(phase, 0)]
    for o in comms.outages:
        if o.covers(i, j):
            up &= ~((t >= o.start - TIME_TOL) & (t < o.end - TIME_TOL))
    return up


def link_deliveries(comms: Comms, i: int, j: int, h: float, steps: int) -> np.ndarray:
    """(steps,) int64: per step k, the send step of the newest message from j that robot i has
    received by t_k (-1: none yet).  A message of step s arrives at the first step at or after
    s h + latency + jitter, and at step s + 1 at the earliest when it is the sender's error (the
    controller computes it during step s)."""
    s = send_steps(comms.period[j], comms.phase[j], h, steps)
    rng = np.random.default_rng([comms.seed, i, j])
    lost = _lost(rng, len(s), comms.loss, comms.burst_length)
    delay = comms.latency + (rng.uniform(0.0, comms.jitter, len(s)) if comms.jitter > 0 else 0.0)
    arrive = np.ceil((s * h + delay) / h - TIME_TOL)  # float: a latency beyond the run stays finite
    late = ~(arrive < steps)
    d = np.where(late, steps, arrive).astype(np.int64)
    if comms.method == "error":
        d = np.maximum(d, s + 1)
    ok = ~lost & ~late & _up(comms, i, j, s * h) & _up(comms, i, j, d * h) & (d < steps)
    best = np.full(steps, -1, dtype=np.int64)
    np.maximum.at(best, d[ok], s[ok])
    return np.maximum.accumulate(best)


@dataclass
class LinkTable:
    """Every link of one run: receiver i, its slot, sender j, and per step the message in use."""

    receiver: np.ndarray  # (links,) robot index
    slot: np.ndarray  # (links,)
    sender: np.ndarray  # (links,)
    sent: np.ndarray  # (links, steps) send step of the message in use, -1 none


def link_table(comms: Comms, slots: Hears, h: float, steps: int) -> LinkTable:
    """The deliveries of every link i <- j of the controller's slots."""
    rows = [(i, s, j) for i, row in enumerate(slots) for s, (j, _) in enumerate(row)]
    sent = (
        np.stack([link_deliveries(comms, i, j, h, steps) for i, _, j in rows])
        if rows
        else np.zeros((0, steps))
    )
    cols = np.array(rows, dtype=np.int64).reshape(-1, 3)
    return LinkTable(cols[:, 0], cols[:, 1], cols[:, 2], sent.astype(np.int64))


# ----------------------------------------------------------------------------------------
# reading [comms]


def _per_robot(sec: Any, key: str, n: int, default: float, positive: bool = False) -> tuple[float, ...]:
    return sec.vector(key, n, default, positive=positive, nonneg=not positive)


def parse_comms(
    sec: Any, n: int, hears: Hears, step: float, duration: float,
    read_graph: Callable[[Any, int], Hears],
) -> tuple[Comms, Hears]:  # fmt: skip
    """The ``[comms]`` table (a ``busr.scenario.parse._Section``) and the controller's neighbour slots
    (the union of every graph of the schedule)."""
    seed = sec.raw("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"comms.seed: expected an integer >= 0, got {seed!r}")
    period = _per_robot(sec, "period", n, step, positive=True)
    for i, p in enumerate(period):
        if p < step - TIME_TOL:
            raise ConfigError(
                f"comms.period: robot {i + 1} broadcasts every {p:g} s, faster than the control step "
                f"{step:g} s; use a period >= simulation.step"
            )
    phase = _per_robot(sec, "phase", n, 0.0)
    latency = sec.number("latency", 0.0, nonneg=True)
    jitter = sec.number("jitter", 0.0, nonneg=True)
    loss = sec.number("loss", 0.0, nonneg=True)
    if loss >= 1.0:
        raise ConfigError(f"comms.loss: must be < 1 (a share of messages), got {loss!r}")
    burst = None
    if sec.has("burst_length"):
        burst = sec.number("burst_length", positive=True)
        if burst < 1.0:
            raise ConfigError(f"comms.burst_length: mean messages per burst must be >= 1, got {burst!r}")
        if loss > 0 and loss * (1.0 / burst) / (1.0 - loss) > 1.0:
            raise ConfigError(
                f"comms.burst_length: with loss = {loss:g} a burst must last >= {loss / (1.0 - loss):.3g} "
                "messages on average (the good state cannot be shorter than one message)"
            )
    max_age = sec.number("max_age", DEFAULT_MAX_AGE, positive=True)
    method = sec.string("method", METHODS, "position")
    discount = sec.number("age_discount", positive=True) if sec.has("age_discount") else None
    phases = [Phase(0.0, hears)]
    raw = sec.raw("schedule", [])
    if not isinstance(raw, list):
        raise ConfigError("comms.schedule: expected an array of tables ([[comms.schedule]])")
    for k, entry in enumerate(raw):
        g = sec.section_of(entry, f"comms.schedule[{k}]")
        start = g.number("start", nonneg=True)
        if start <= phases[-1].start and k > 0:
            raise ConfigError(
                f"comms.schedule[{k}].start: graphs must start in increasing order, got {start:g}"
            )
        graph = read_graph(g, n)
        g.done()
        if start == 0.0:
            phases[0] = Phase(0.0, graph)
        else:
            phases.append(Phase(start, graph))
    outages = []
    raw = sec.raw("outages", [])
    if not isinstance(raw, list):
        raise ConfigError("comms.outages: expected an array of tables ([[comms.outages]])")
    for k, entry in enumerate(raw):
        o = sec.section_of(entry, f"comms.outages[{k}]")
        robots = []
        for key in ("robot", "from"):
            r = o.raw(key, None)
            if r is not None and (isinstance(r, bool) or not isinstance(r, int) or not 1 <= r <= n):
                raise ConfigError(f"comms.outages[{k}].{key}: robots are numbered 1..{n}, got {r!r}")
            robots.append(None if r is None else r - 1)
        start, end = o.number("start", nonneg=True), o.number("end", positive=True)
        if end <= start:
            raise ConfigError(f"comms.outages[{k}].end: must be after start = {start:g} s, got {end:g}")
        o.done()
        outages.append(Outage(start, end, robots[0], robots[1]))
    dwell = sec.number("dwell", positive=True) if sec.has("dwell") else None
    sec.done()
    slots = union_graph(phases, lambda k: f"comms.schedule[{k - 1}]" if k else "graph")
    comms = Comms(seed, period, phase, latency, jitter, loss, burst, max_age, method, tuple(phases),
                  tuple(outages), dwell, discount)  # fmt: skip
    return comms, slots
