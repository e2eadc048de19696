"""Scenario configuration: the TOML schema, its validation, and typed per-robot parameters.

Every config error is a ``ConfigError`` whose message starts with the dotted name of the field
at fault; the CLI prints it on one line and exits with code 2.  The schema is documented in
docs/config.md.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from busr import comms as comms_model
from busr import config_checks, consensus, frames
from busr.allocation import AllocationParams
from busr.controller import CONTROLLERS, MESSAGE_POSITION, MESSAGES, RobotParams
from busr.errors import ConfigError
from busr.faults import InputFault, parse_faults
from busr.numeric import Backend, Value
from busr.structs import REAL

# Table 2, per axis surge, sway, heave, yaw: du/dt = a1 u + a2 u^2 + b (tau + Omega)  (eq. 9/19)
TABLE2_A1 = (-11.4387, -11.4506, -11.5714, -0.583)
TABLE2_A2 = (0.0196, 0.0199, 0.0204, 0.001557)
TABLE2_B = (2.3742, 2.3742, 2.4272, 4.7619)

ACTUATOR_MODES = ("ideal", "limited")
AXES = ("u", "v", "w")


@dataclass(frozen=True)
class Sinusoid:
    """amplitude * sin(2 pi t / period + phase) + offset (N)."""

    amplitude: float
    period: float
    phase: float = 0.0
    offset: float = 0.0

    def at(self, t: float | np.ndarray) -> float | np.ndarray:
        return self.amplitude * np.sin(2.0 * math.pi * t / self.period + self.phase) + self.offset


@dataclass(frozen=True)
class RobotConfig:
    position: tuple[float, float, float]
    yaw: float = 0.0
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    disturbance: dict[str, tuple[Sinusoid, ...]] = field(default_factory=dict)  # axis -> terms


@dataclass(frozen=True)
class Trajectory:
    type: str  # "line", "helix" or "rectangle"
    values: dict[str, Any]


@dataclass(frozen=True)
class Config:
    name: str
    description: str
    duration: float
    step: float
    metrics_start: float
    controller: str
    actuators: str
    radius: float
    formation_yaw: float
    hears: tuple[tuple[tuple[int, float], ...], ...]  # per robot i: (j, a_ij > 0), j ascending
    leader: tuple[float, ...]
    trajectory: Trajectory
    adrc: dict[str, tuple[float, float, float]]
    pid: dict[str, tuple[float, float, float]]
    f_max: float
    chi_max: float
    f_x_base: float | None  # None: auto
    f_x_min: float  # auto base: floor of each thruster's horizontal force
    servo_rate: float | None  # limited actuators: servo slew limit (rad/s), None: off
    v_max: float
    pos_limit: float
    vel_limit: float
    yaw_limit: float
    plant_a1: tuple[float, ...]
    plant_a2: tuple[float, ...]
    plant_b: tuple[float, ...]
    robots: tuple[RobotConfig, ...]
    source: str = ""
    faults: tuple[InputFault, ...] = ()  # injected input faults ([[faults]], busr.faults)
    comms: comms_model.Comms | None = None  # the link model ([comms]); None: ideal links

    @property
    def n(self) -> int:
        return len(self.robots)

    @property
    def steps(self) -> int:
        return int(round(self.duration / self.step))

    def neighbours(self, i: int) -> list[int]:
        """Robots j that robot i hears (a_ij > 0), ascending."""
        return [j for j, _ in self.hears[i]]

    def weight(self, i: int, j: int) -> float:
        """a_ij: the weight with which robot i hears robot j (0 if it does not)."""
        return next((w for k, w in self.hears[i] if k == j), 0.0)

    @property
    def adjacency(self) -> np.ndarray:
        """The n x n weights a_ij."""
        a = np.zeros((self.n, self.n))
        for i, row in enumerate(self.hears):
            for j, w in row:
                a[i, j] = w
        return a

    @property
    def max_neighbours(self) -> int:
        return max(1, max(len(row) for row in self.hears))


# ----------------------------------------------------------------------------------------
# reading and validation


def _show(v: Any) -> str:
    """A TOML value as the user wrote it (``true``, ``"text"``, a table, an array)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, dict):
        return "a table"
    if isinstance(v, list):
        return "an array"
    if isinstance(v, str):
        return f'"{v}"'
    return repr(v)


def _is_number(v: Any) -> bool:
    """A finite TOML integer or float (booleans are not numbers)."""
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


class _Section:
    """Reads one TOML table, tracking which keys were used so unknown keys are errors."""

    def __init__(self, data: Any, path: str) -> None:
        if not isinstance(data, dict):
            raise ConfigError(f"{path}: expected a table")
        self.data = data
        self.path = path
        self.used: set[str] = set()

    def _name(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = ...) -> Any:
        self.used.add(key)
        if key not in self.data:
            if default is ...:
                near = difflib.get_close_matches(key, [str(k) for k in self.data], n=1)
                hint = f" (found unknown key {near[0]!r})" if near else ""
                raise ConfigError(f"{self._name(key)}: missing{hint}")
            return default
        return self.data[key]

    def number(self, key: str, default: Any = ..., positive: bool = False, nonneg: bool = False) -> float:
        v = self.raw(key, default)
        if not _is_number(v):
            raise ConfigError(f"{self._name(key)}: expected a finite number, got {_show(v)}")
        if positive and v <= 0:
            raise ConfigError(f"{self._name(key)}: must be > 0, got {v!r}")
        if nonneg and v < 0:
            raise ConfigError(f"{self._name(key)}: must be >= 0, got {v!r}")
        return float(v)

    def string(self, key: str, choices: tuple[str, ...], default: Any = ...) -> str:
        v = self.raw(key, default)
        if v not in choices:
            raise ConfigError(f"{self._name(key)}: expected one of {', '.join(choices)}, got {_show(v)}")
        return str(v)

    def vector(
        self, key: str, length: int, default: Any = ..., positive: bool = False, nonneg: bool = False
    ) -> tuple[float, ...]:
        v = self.raw(key, default)
        if isinstance(v, int | float) and not isinstance(v, bool):
            v = [v] * length
        if not isinstance(v, list | tuple) or len(v) != length:
            raise ConfigError(f"{self._name(key)}: expected a number or a list of {length} numbers")
        out = []
        for x in v:
            if not _is_number(x):
                raise ConfigError(f"{self._name(key)}: expected finite numbers, got {_show(x)}")
            if positive and x <= 0:
                raise ConfigError(f"{self._name(key)}: must be > 0, got {x!r}")
            if nonneg and x < 0:
                raise ConfigError(f"{self._name(key)}: must be >= 0, got {x!r}")
            out.append(float(x))
        return tuple(out)

    def text(self, key: str, default: str) -> str:
        v = self.raw(key, default)
        if not isinstance(v, str):
            raise ConfigError(f"{self._name(key)}: expected a string, got {_show(v)}")
        return v

    def section(self, key: str, required: bool = True) -> _Section:
        return _Section(self.raw(key, ... if required else {}), self._name(key))

    @staticmethod
    def section_of(data: Any, path: str) -> _Section:
        """A table found inside this one (an element of an array of tables)."""
        return _Section(data, path)

    def done(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise ConfigError(f"{self._name(unknown[0])}: unknown key")


def _sinusoids(value: Any, path: str) -> tuple[Sinusoid, ...]:
    terms = value if isinstance(value, list) else [value]
    out = []
    for k, term in enumerate(terms):
        s = _Section(term, f"{path}[{k}]")
        out.append(
            Sinusoid(
                s.number("amplitude"),
                s.number("period", positive=True),
                s.number("phase", 0.0),
                s.number("offset", 0.0),
            )
        )
        s.done()
    return tuple(out)


def _trajectory(sec: _Section) -> Trajectory:
    kind = sec.string("type", ("line", "helix", "rectangle"))
    if kind == "line":
        values = {"start": sec.vector("start", 3), "velocity": sec.vector("velocity", 3)}
    elif kind == "helix":
        values = {
            "center": sec.vector("center", 2, (0.0, 0.0)),
            "radius": sec.number("radius", positive=True),
            "period": sec.number("period", positive=True),
            "z0": sec.number("z0", 0.0),
            "climb_rate": sec.number("climb_rate", 0.0),
        }
    else:
        values = {
            "center": sec.vector("center", 2, (0.0, 0.0)),
            "side": sec.number("side", positive=True),
            "period": sec.number("period", positive=True),
            "z": sec.number("z", 0.0),
        }
    sec.done()
    return Trajectory(kind, values)


HURWITZ_CHECK_MAX = 256
"""Above this many robots the eigenvalues of L + Q are not computed: with every robot reached from
the leader (checked for every graph) L + Q is a nonsingular M-matrix, so -(L + Q) is Hurwitz."""


def _dense(hears: tuple[tuple[tuple[int, float], ...], ...], n: int) -> np.ndarray:
    a = np.zeros((n, n))
    for i, row in enumerate(hears):
        for j, w in row:
            a[i, j] = w
    return a


def _graph(graph: _Section, n: int) -> tuple[tuple[tuple[int, float], ...], ...]:
    """``adjacency`` (n x n weights) or ``edges`` ([i, j] or [i, j, w], robots numbered from 1:
    robot i hears robot j with weight w, default 1): per robot, (j, a_ij) for every a_ij > 0."""
    at = graph.path
    if graph.has("edges") or not graph.has("adjacency"):
        if graph.has("adjacency"):
            raise ConfigError(f"{at}.edges: give either {at}.adjacency or {at}.edges, not both")
        return _edges(graph.raw("edges"), n, at)
    adj_raw = graph.raw("adjacency")
    if (
        not isinstance(adj_raw, list)
        or len(adj_raw) != n
        or any(not isinstance(row, list) or len(row) != n for row in adj_raw)
    ):
        raise ConfigError(f"{at}.adjacency: expected {n} rows of {n} weights (one per robot)")
    for i, row in enumerate(adj_raw):
        for j, w in enumerate(row):
            if not _is_number(w) or w < 0:
                raise ConfigError(
                    f"{at}.adjacency: the weight with which robot {i + 1} hears robot {j + 1} must be a "
                    f"finite number >= 0, got {_show(w)}"
                )
    if any(adj_raw[i][i] != 0 for i in range(n)):
        raise ConfigError(f"{at}.adjacency: a robot cannot hear itself (diagonal must be 0)")
    return tuple(tuple((j, float(w)) for j, w in enumerate(row) if w > 0) for row in adj_raw)


def _edges(raw: Any, n: int, at: str = "graph") -> tuple[tuple[tuple[int, float], ...], ...]:
    if not isinstance(raw, list):
        raise ConfigError(f"{at}.edges: expected a list of [i, j] or [i, j, weight] (robot i hears robot j)")
    rows: list[dict[int, float]] = [{} for _ in range(n)]
    for k, e in enumerate(raw):
        where = f"{at}.edges[{k}]"
        if not isinstance(e, list) or len(e) not in (2, 3):
            raise ConfigError(f"{where}: expected [i, j] or [i, j, weight], got {_show(e)}")
        i, j = e[0], e[1]
        for r in (i, j):
            if isinstance(r, bool) or not isinstance(r, int) or not 1 <= r <= n:
                raise ConfigError(f"{where}: robots are numbered 1..{n}, got {_show(r)}")
        w = e[2] if len(e) == 3 else 1.0
        if not _is_number(w) or w <= 0:
            raise ConfigError(f"{where}: the weight must be a finite number > 0, got {_show(w)}")
        if i == j:
            raise ConfigError(f"{where}: robot {i} cannot hear itself")
        if j - 1 in rows[i - 1]:
            raise ConfigError(f"{where}: robot {i} already hears robot {j}")
        rows[i - 1][j - 1] = float(w)
    return tuple(tuple(sorted(r.items())) for r in rows)


def parse_config(data: dict[str, Any], source: str = "") -> Config:
    """Validate a parsed TOML document and return the Config it describes."""
    top = _Section(data, "")
    name = top.text("name", Path(source).stem if source else "custom")
    description = top.text("description", "")

    sim = top.section("simulation")
    step = sim.number("step", positive=True)
    duration = sim.number("duration", positive=True)
    metrics_start = sim.number("metrics_start", 5.0, nonneg=True)
    controller = sim.string("controller", tuple(CONTROLLERS), "adrc")
    actuators = sim.string("actuators", ACTUATOR_MODES, "ideal")
    sim.done()
    config_checks.check_time_grid(duration, step, metrics_start)

    robots_raw = top.raw("robots")
    if not isinstance(robots_raw, list):
        raise ConfigError("robots: expected an array of tables ([[robots]])")
    if len(robots_raw) < 2:
        raise ConfigError(f"robots: a formation needs n >= 2 robots, got {len(robots_raw)}")
    robots = []
    for i, r in enumerate(robots_raw):
        rs = _Section(r, f"robots[{i}]")
        dist: dict[str, tuple[Sinusoid, ...]] = {}
        if rs.has("disturbance"):
            ds = rs.section("disturbance")
            for axis in AXES:
                if ds.has(axis):
                    dist[axis] = _sinusoids(ds.raw(axis), f"{ds.path}.{axis}")
            ds.done()
        robots.append(
            RobotConfig(
                rs.vector("position", 3),
                rs.number("yaw", 0.0),
                rs.vector("velocity", 3, (0.0, 0.0, 0.0)),
                dist,
            )
        )
        rs.done()
    n = len(robots)

    form = top.section("formation")
    radius = form.number("radius", positive=True)
    formation_yaw = form.number("yaw", 0.0)
    form.done()

    graph = top.section("graph")
    hears = _graph(graph, n)
    leader = graph.vector("leader", n, nonneg=True)
    graph.done()
    lost = consensus.unreachable(hears, leader)
    if lost:
        raise ConfigError(f"graph: robot {lost[0] + 1} has no path to the leader (-(L + Q) is not Hurwitz)")
    if n <= HURWITZ_CHECK_MAX and consensus.hurwitz_margin(_dense(hears, n), leader) <= 0:
        raise ConfigError("graph: -(L + Q) is not Hurwitz")

    comms = None
    if top.has("comms"):
        comms, hears = comms_model.parse_comms(top.section("comms"), n, hears, step, duration, _graph)

    trajectory = _trajectory(top.section("trajectory"))

    ad = top.section("adrc")
    adrc_gains = {k: ad.vector(k, 3, positive=True) for k in ("k1", "td_speed", "bandwidth", "b0", "beta")}
    ad.done()
    ps = top.section("pid", required=False)
    pid_gains = {
        "kp": ps.vector("kp", 3, 10.0, positive=True),
        "ki": ps.vector("ki", 3, 4.0, nonneg=True),
        "kd": ps.vector("kd", 3, 1.0, nonneg=True),
    }
    ps.done()

    al = top.section("allocation", required=False)
    f_max = al.number("f_max", 3.8, positive=True)
    chi_max_deg = al.number("chi_max_deg", 30.0, positive=True)
    if chi_max_deg >= 90.0:
        raise ConfigError(f"allocation.chi_max_deg: must be < 90, got {chi_max_deg!r}")
    base_raw = al.raw("f_x_base", "auto")
    if base_raw != "auto" and not _is_number(base_raw):
        raise ConfigError(f'allocation.f_x_base: expected "auto" or a number >= 0, got {_show(base_raw)}')
    f_x_base = None if base_raw == "auto" else al.number("f_x_base", nonneg=True)
    f_x_min = al.number("f_x_min", 0.1, nonneg=True)
    rate_raw = al.raw("servo_rate_deg_s", "off")
    servo_rate = None if rate_raw == "off" else math.radians(al.number("servo_rate_deg_s", positive=True))
    al.done()

    lim = top.section("limits", required=False)
    v_max = lim.number("v_max", 0.5, positive=True)
    pos_limit = lim.number("position", 1000.0, positive=True)
    vel_limit = lim.number("velocity", 50.0, positive=True)
    yaw_limit = lim.number("yaw", 4.0, positive=True)
    lim.done()
    if yaw_limit < math.pi:
        raise ConfigError("limits.yaw: must be >= pi (yaw arrives wrapped to [-pi, pi])")

    pl = top.section("plant", required=False)
    a1 = pl.vector("a1", 4, TABLE2_A1)
    a2 = pl.vector("a2", 4, TABLE2_A2)
    bb = pl.vector("b", 4, TABLE2_B, positive=True)
    pl.done()
    faults = parse_faults(top.raw("faults", []), n, [len(row) for row in hears])
    top.done()

    cfg = Config(
        name=name,
        description=description,
        duration=duration,
        step=step,
        metrics_start=metrics_start,
        controller=controller,
        actuators=actuators,
        radius=radius,
        formation_yaw=formation_yaw,
        hears=hears,
        leader=leader,
        trajectory=trajectory,
        adrc=adrc_gains,
        pid=pid_gains,
        f_max=f_max,
        chi_max=math.radians(chi_max_deg),
        f_x_base=f_x_base,
        f_x_min=f_x_min,
        servo_rate=servo_rate,
        v_max=v_max,
        pos_limit=pos_limit,
        vel_limit=vel_limit,
        yaw_limit=yaw_limit,
        plant_a1=a1,
        plant_a2=a2,
        plant_b=bb,
        robots=tuple(robots),
        source=source,
        faults=faults,
        comms=comms,
    )
    config_checks.check(cfg)
    return cfg


def load_config(path: str | Path) -> Config:
    """Read and validate a scenario TOML file."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise ConfigError(f"config: cannot read {p}: {e.strerror}") from None
    try:
        text = raw.decode("utf-8-sig")  # a byte-order mark, as some editors write, is fine
    except UnicodeDecodeError as e:
        raise ConfigError(
            f"config: {p.name} is not UTF-8 text (byte 0x{raw[e.start]:02x} at offset {e.start}); "
            "save it as UTF-8"
        ) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"config: {p.name} is not valid TOML: {e}") from None
    except RecursionError:
        raise ConfigError(f"config: {p.name} nests arrays or tables too deeply to read") from None
    return parse_config(data, str(p))


# ----------------------------------------------------------------------------------------
# typed parameters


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
    from busr.numeric import Fixed  # local: the Q formats only matter here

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
