"""Reading a scenario TOML file into a ``Config``, validating every field.

Every config error is a ``ConfigError`` whose message starts with the dotted name of the field
at fault; the CLI prints it on one line and exits with code 2.  The schema is documented in
docs/config.md.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from busr.control.controller import CONTROLLERS
from busr.errors import ConfigError
from busr.scenario import checks
from busr.scenario import comms as comms_model
from busr.scenario.faults import parse_faults
from busr.scenario.graph import hurwitz_margin, unreachable
from busr.scenario.schema import (
    ACTUATOR_MODES,
    AXES,
    TABLE2_A1,
    TABLE2_A2,
    TABLE2_B,
    Config,
    RobotConfig,
    Sinusoid,
    Trajectory,
)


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
    checks.check_time_grid(duration, step, metrics_start)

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
    lost = unreachable(hears, leader)
    if lost:
        raise ConfigError(f"graph: robot {lost[0] + 1} has no path to the leader (-(L + Q) is not Hurwitz)")
    if n <= HURWITZ_CHECK_MAX and hurwitz_margin(_dense(hears, n), leader) <= 0:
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
    checks.check(cfg)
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


