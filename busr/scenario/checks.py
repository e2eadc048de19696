"""Cross-field checks of a scenario: the things no single key can say is wrong.

``parse_config`` calls these once every key has been read on its own: the time grid has a
sample in the metrics window and a step count the 32-bit step counters hold; the robots start,
and the virtual structure stays, inside ``limits.position`` and ``limits.velocity`` for the
whole run; the plant is open-loop stable for every velocity the controller accepts, also as
integrated (RK4 with the control step); disturbances stay finite.  Each failure is a
``ConfigError`` naming the field and the fix (docs/config.md).
"""

from __future__ import annotations

import math

from busr.control import frames
from busr.errors import ConfigError
from busr.numeric.backends import F64
from busr.scenario.graph import unreachable
from busr.scenario.schema import Config
from busr.scenario.trajectory import leader_state

MAX_STEPS = 2**32 - 1  # the step counter of the PIL link (and of the C harnesses) is 32 bits
RK4_REAL_STABILITY = 2.78  # classical RK4 is stable for real h*lambda in (-2.785, 0]
PLANT_AXES = ("surge", "sway", "heave", "yaw")
METRICS_TOLERANCE = 1e-9  # busr.sim.metrics counts samples with t >= metrics_start - this


def check_time_grid(duration: float, step: float, metrics_start: float) -> int:
    """The number of control steps; a ConfigError if the grid cannot give the metrics."""
    if duration < step:
        raise ConfigError(f"simulation.duration: {duration:g} s is shorter than one step ({step:g} s)")
    ratio = duration / step
    if not ratio <= MAX_STEPS:
        raise ConfigError(
            f"simulation.step: duration / step = {ratio:.3g} steps, more than the {MAX_STEPS} a 32-bit "
            "step counter holds; lengthen simulation.step or shorten simulation.duration"
        )
    steps = int(round(ratio))
    last = (steps - 1) * step
    if last < metrics_start - METRICS_TOLERANCE:
        raise ConfigError(
            f"simulation.metrics_start: no sample in the metrics window: the last step is at t = {last:g} s, "
            f"before metrics_start = {metrics_start:g} s; lower metrics_start or lengthen simulation.duration"
        )
    return steps


def check(cfg: Config) -> None:
    """Every cross-field check of a parsed scenario."""
    _robots_within_limits(cfg)
    _formation_within_limits(cfg)
    _plant_stable(cfg)
    _disturbances_finite(cfg)
    _topology(cfg)


def _robots_within_limits(cfg: Config) -> None:
    for i, r in enumerate(cfg.robots):
        if max(abs(x) for x in r.position) > cfg.pos_limit:
            raise ConfigError(
                f"robots[{i}].position: {list(r.position)} is outside limits.position = {cfg.pos_limit:g} m; "
                "move the robot or raise limits.position"
            )
        if max(abs(x) for x in r.velocity) > cfg.vel_limit:
            raise ConfigError(
                f"robots[{i}].velocity: {list(r.velocity)} is outside limits.velocity = "
                f"{cfg.vel_limit:g} m/s; slow the robot or raise limits.velocity"
            )


def _candidate_times(cfg: Config) -> list[float]:
    """Times at which every coordinate of the leader (and of each vertex, a constant offset from
    it) reaches its extremes over the run: the ends, and the quarter periods of the helix and the
    rectangle (where cos/sin peak, or a corner is turned)."""
    end = (cfg.steps - 1) * cfg.step
    times = [0.0, end]
    period = cfg.trajectory.values.get("period")
    if period is not None:
        times += [k * period / 4.0 for k in range(1, 5) if k * period / 4.0 < end]
    return times


def _formation_within_limits(cfg: Config) -> None:
    if cfg.radius >= cfg.pos_limit:
        raise ConfigError(
            f"formation.radius: {cfg.radius:g} m does not fit inside limits.position = {cfg.pos_limit:g} m; "
            "shrink the formation or raise limits.position"
        )
    b = F64()
    c, s = math.cos(cfg.formation_yaw), math.sin(cfg.formation_yaw)
    vertices = [frames.vertex_offset(cfg.radius, i, cfg.n) for i in range(cfg.n)]
    for t in _candidate_times(cfg):
        try:
            pos, vel = leader_state(cfg.trajectory, t)
            points = [pos, *(frames.vs_reference(b, c, s, v, pos) for v in vertices)]
        except (ValueError, OverflowError):
            points, vel = [[math.inf] * 3], [math.inf] * 3
        if not all(math.isfinite(x) for p in points for x in p) or not all(math.isfinite(v) for v in vel):
            raise ConfigError(
                f"trajectory: the leader is not finite at t = {t:g} s; check trajectory.period and the "
                "trajectory's sizes"
            )
        for p in points:
            for axis, x in zip("xyz", p, strict=True):
                if abs(x) > cfg.pos_limit:
                    raise ConfigError(
                        f"trajectory: the formation reaches {axis} = {x:.6g} m at t = {t:g} s, beyond "
                        f"limits.position = {cfg.pos_limit:g} m; move or shorten the trajectory, shrink the "
                        "formation or raise limits.position"
                    )
        for axis, v in zip("xyz", vel, strict=True):
            if abs(v) > cfg.vel_limit:
                raise ConfigError(
                    f"trajectory: the leader moves at {v:.6g} m/s along {axis} at t = {t:g} s, beyond "
                    f"limits.velocity = {cfg.vel_limit:g} m/s; slow the trajectory or raise limits.velocity"
                )


def _plant_stable(cfg: Config) -> None:
    """du/dt = a1 u + a2 u^2 + b tau per axis: with tau = 0 it must pull every |u| <= limits.velocity
    back to 0 (a1 < 0 and |a2| limits.velocity < |a1|), and RK4 with the control step must be
    stable on its linearisation there (h (|a1| + 2 |a2| limits.velocity) < 2.78)."""
    vmax = cfg.vel_limit
    for a, axis in enumerate(PLANT_AXES):
        a1, a2 = cfg.plant_a1[a], cfg.plant_a2[a]
        if a1 >= 0:
            raise ConfigError(
                f"plant.a1: the {axis} coefficient must be < 0 for an open-loop stable model, got {a1:g}"
            )
        if abs(a2) * vmax >= -a1:
            raise ConfigError(
                f"plant.a2: the {axis} coefficient {a2:g} makes the model unstable beyond "
                f"|a1 / a2| = {-a1 / abs(a2):.4g} (m/s or rad/s), inside limits.velocity = {vmax:g}; "
                f"use |a2| < |a1| / limits.velocity = {-a1 / vmax:.4g} or lower limits.velocity"
            )
        rate = -a1 + 2.0 * abs(a2) * vmax
        if rate * cfg.step >= RK4_REAL_STABILITY:
            raise ConfigError(
                f"simulation.step: RK4 with h = {cfg.step:g} s is unstable on the {axis} plant "
                f"(|a1| + 2 |a2| limits.velocity = {rate:.4g} 1/s needs h < "
                f"{RK4_REAL_STABILITY / rate:.3g} s); shorten simulation.step or check plant.a1 and plant.a2"
            )


def _disturbances_finite(cfg: Config) -> None:
    end = cfg.duration
    for i, r in enumerate(cfg.robots):
        for axis, terms in r.disturbance.items():
            where = f"robots[{i}].disturbance.{axis}"
            peak = sum(abs(s.amplitude) + abs(s.offset) for s in terms)
            if not math.isfinite(peak):
                raise ConfigError(
                    f"{where}: the terms add up to more than a float holds; lower the amplitudes"
                )
            for k, s in enumerate(terms):
                if not math.isfinite(2.0 * math.pi * end / s.period):
                    raise ConfigError(
                        f"{where}[{k}].period: {s.period:g} s is too short to evaluate over {end:g} s; "
                        "lengthen it"
                    )


def _topology(cfg: Config) -> None:
    """Every graph of ``[comms]`` (the schedule's, with its outages removed) reaches every robot
    from the leader, or, with ``comms.dwell``, the graphs in force over every window of that
    length do so together; a robot that no graph of the run reaches is refused either way."""
    comms = cfg.comms
    if comms is None:
        return
    segments = comms.segments(cfg.duration)
    never = set(range(cfg.n))
    for _, _, g in segments:
        never &= set(unreachable(g, cfg.leader))
    if never:
        r = min(never) + 1
        raise ConfigError(
            f"comms.schedule: robot {r} is never reachable from the leader: no graph of the schedule "
            "(outages removed) gives it a directed path; add a link to it or pin it (graph.leader)"
        )
    for k, (a, _, _) in enumerate(segments):
        end = cfg.duration if comms.dwell is None else min(a + comms.dwell, cfg.duration)
        union = [list(row) for row in segments[k][2]]
        for b_start, _, g in segments[k + 1 :]:
            if b_start >= end - METRICS_TOLERANCE or comms.dwell is None:
                break
            for i, row in enumerate(g):
                union[i].extend(row)
        lost = unreachable(union, cfg.leader)
        if not lost:
            continue
        seg_end = segments[k][1]
        if comms.dwell is None:
            raise ConfigError(
                f"comms.schedule: robot {lost[0] + 1} has no path from the leader over [{a:g}, {seg_end:g}) "
                "s (the graph in force there, outages removed); fix the schedule or give comms.dwell, the "
                "time over which the graphs together must reach every robot"
            )
        raise ConfigError(
            f"comms.dwell: robot {lost[0] + 1} has no path from the leader in the graphs of "
            f"[{a:g}, {end:g}) s taken together (dwell = {comms.dwell:g} s); lengthen comms.dwell or fix "
            "the schedule"
        )
