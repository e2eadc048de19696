"""Typed per-robot parameters: every constant of a scenario rounded once to the backend type."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from busr.control import frames
from busr.control.allocation import AllocationParams
from busr.control.consensus import MESSAGE_POSITION, MESSAGES
from busr.control.controller import CONTROLLERS, RobotParams
from busr.errors import ConfigError
from busr.numeric.backends import Backend, Fixed, Value
from busr.numeric.structs import REAL
from busr.scenario import comms as comms_model
from busr.scenario.schema import Config

# RobotParams / AllocationParams field -> the config field it comes from (for error messages)
PARAM_SOURCES = {
    "h": "simulation.step",
    "vertex": "formation.radius",
    "neighbour_vertex": "formation.radius",
    "cos_g0": "formation.yaw",
    "sin_g0": "formation.yaw",
    "alpha": "graph.leader",
    "neighbour_weight": "graph.adjacency",
    "k1": "adrc.k1",
    "td_speed": "adrc.td_speed",
    "l1": "adrc.bandwidth",
    "l2": "adrc.bandwidth",
    "b0": "adrc.b0",
    "beta": "adrc.beta",
    "kp": "pid.kp",
    "ki": "pid.ki",
    "kd": "pid.kd",
    "v_max": "limits.v_max",
    "pos_limit": "limits.position",
    "vel_limit": "limits.velocity",
    "yaw_limit": "limits.yaw",
    "f_x_base": "allocation.f_x_base",
    "f_max": "allocation.f_max",
    "chi_max": "allocation.chi_max_deg",
    "cot_chi_max": "allocation.chi_max_deg",
    "f_x_min": "allocation.f_x_min",
    "servo_step_max": "allocation.servo_rate_deg_s",
    "max_age": "comms.max_age",
    "age_rate": "comms.age_discount",
}


def _fits_as_limit(b: Backend, limit: float) -> bool:
    """An input limit is only a limit if every input beyond the type's range fails ``|x| <= limit``:
    a float limit must stay finite, a fixed-point one must not saturate (inputs saturate to the
    same largest value and would pass)."""
    typed = b.const(limit)
    if b.kind == "fixed":
        return b.bits(typed) != b.bits(b.const(math.inf))
    return math.isfinite(b.to_float(typed))


def format_advice(value: float) -> str:
    """The backends that hold ``|x| = value`` with room above it: ``q21 or fewer fractional
    bits``, or the float ones when no Q format does."""
    for frac in range(28, 3, -1):
        if value < Fixed(frac).max_real:
            return f"q{frac} or fewer fractional bits" if frac < 28 else "any q format"
    return "f32 or f64 (no fixed-point format holds it)"


def check_limits_fit(cfg: Config, b: Backend) -> None:
    """A ConfigError if an input limit does not fit backend ``b`` (see ``_fits_as_limit``)."""
    for name, lim in (
        ("limits.position", cfg.pos_limit),
        ("limits.velocity", cfg.vel_limit),
        ("limits.yaw", cfg.yaw_limit),
    ):
        if not _fits_as_limit(b, lim):
            top = getattr(b, "max_real", None) or float(np.finfo(np.float32).max)
            fix = format_advice(lim) if b.kind == "fixed" else "f64"
            raise ConfigError(
                f"{name}: {lim:g} does not fit {b.name} (|x| < {top:g}), so inputs beyond the type's range "
                f"would pass the input check; lower it or use {fix}"
            )


def typed_values(p: RobotParams) -> list[tuple[str, Value]]:
    """(field name, value) of every real-valued parameter (the struct model's ``REAL`` fields),
    allocation's included."""
    out: list[tuple[str, Value]] = []
    for obj in (p, p.alloc):
        for f in dataclasses.fields(obj):
            if f.metadata.get("c", (None,))[0] != REAL:
                continue
            flat = list(v) if isinstance(v := getattr(obj, f.name), tuple) else [v]
            while any(isinstance(x, tuple) for x in flat):
                flat = [y for x in flat for y in (x if isinstance(x, tuple) else (x,))]
            out.extend((f.name, x) for x in flat)
    return out


def _check_finite(b: Backend, p: RobotParams) -> None:
    for name, v in typed_values(p):
        if not math.isfinite(b.to_float(v)):
            raise ConfigError(
                f"{PARAM_SOURCES.get(name, name)}: the parameter {name} overflows {b.name}; "
                "lower it or use f64"
            )


def robot_params(cfg: Config, b: Backend, i: int, controller: str, actuators: str) -> RobotParams:
    """The typed parameters of robot i: every constant rounded once to the backend type.

    Refuses (ConfigError) input limits that do not fit the type, and parameters a float type
    cannot hold: with them ``controller.step`` could not keep its promise of a fault and the
    safe output for every out-of-range or non-finite input."""
    check_limits_fit(cfg, b)
    p = _robot_params(cfg, b, i, controller, actuators)
    _check_finite(b, p)
    return p


def _robot_params(cfg: Config, b: Backend, i: int, controller: str, actuators: str) -> RobotParams:
    c = b.const
    vec = lambda xs: tuple(c(x) for x in xs)  # noqa: E731
    vertex = lambda j: vec(frames.vertex_offset(cfg.radius, j, cfg.n))  # noqa: E731
    nb = cfg.neighbours(i)
    ad = cfg.adrc
    limited = actuators == "limited"
    alloc = AllocationParams(
        limited=limited,
        auto_base=cfg.f_x_base is None,
        f_x_base=c(cfg.f_x_base or 0.0),
        f_max=c(cfg.f_max),
        chi_max=c(cfg.chi_max),
        cot_chi_max=c(1.0 / math.tan(cfg.chi_max)),
        f_x_min=c(cfg.f_x_min),
        rate_limited=cfg.servo_rate is not None,
        servo_step_max=c((cfg.servo_rate or 0.0) * cfg.step),
    )
    return RobotParams(
        controller=CONTROLLERS[controller],
        h=c(cfg.step),
        vertex=vertex(i),
        cos_g0=c(math.cos(cfg.formation_yaw)),
        sin_g0=c(math.sin(cfg.formation_yaw)),
        alpha=c(cfg.leader[i]),
        n_neighbours=len(nb),
        neighbour_weight=tuple(c(w) for _, w in cfg.hears[i]),
        neighbour_vertex=tuple(vertex(j) for j in nb),
        message=MESSAGES[cfg.comms.method] if cfg.comms else MESSAGE_POSITION,
        max_age=c(cfg.comms.max_age if cfg.comms else comms_model.DEFAULT_MAX_AGE),
        age_rate=c(1.0 / cfg.comms.age_discount if cfg.comms and cfg.comms.age_discount else 0.0),
        k1=vec(ad["k1"]),
        td_speed=vec(ad["td_speed"]),
        l1=vec(2.0 * w for w in ad["bandwidth"]),
        l2=vec(w * w for w in ad["bandwidth"]),
        b0=vec(ad["b0"]),
        beta=vec(ad["beta"]),
        kp=vec(cfg.pid["kp"]),
        ki=vec(cfg.pid["ki"]),
        kd=vec(cfg.pid["kd"]),
        v_max=c(cfg.v_max),
        pos_limit=c(cfg.pos_limit),
        vel_limit=c(cfg.vel_limit),
        yaw_limit=c(cfg.yaw_limit),
        alloc=alloc,
    )
