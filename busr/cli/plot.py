"""Figures like the paper's Figures 10-14 (straight) and 15-19 (spiral), one file per view.

``write_figures`` takes the runs of one scenario keyed by controller (the first is the one the
trajectories show; VS-C-POV-ADRC and VS-POP-PID are overlaid where the paper compares them) and
writes, each as PNG (200 dpi) and PDF:

| file | paper | content |
|---|---|---|
| ``trajectory_3d`` | Fig. 10 / 15 | 3D trajectories, references, formation polygons (gray dashed) |
| ``trajectory_planes`` | Fig. 11 / 16 | the same in the X-Y, Y-Z and X-Z planes |
| ``tracking_error`` | Fig. 12 / 17 | position error per robot and inertial axis, both controllers |
| ``formation_error`` | Fig. 13 / 18 | distance error of every pair of robots, both controllers |
| ``control_inputs`` | Fig. 14 / 19 | tau_u, tau_v, tau_w per robot, both controllers |
| ``thrusters`` | - | thrusts F_1..F_4 and servo angles chi_1..chi_4 per robot, separate panels |

Time axes show the whole run with the y axis scaled to the steady state (t >= the scenario's
``metrics_start``), the transient shaded and drawn at full scale in an inset; with ``window``
(T0, T1) they show only that span, scaled to it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from busr.sim.metrics import formation_errors
from busr.sim.simulate import SimResult

FIGURES = (
    "trajectory_3d",
    "trajectory_planes",
    "tracking_error",
    "formation_error",
    "control_inputs",
    "thrusters",
)
FORMATS = ("png", "pdf")
DPI = 200
CONTROLLER_LABELS = {"adrc": "VS-C-POV-ADRC", "pid": "VS-POP-PID"}
# one colour and line style per controller, the same in every figure
CONTROLLER_STYLES = {
    "adrc": {"color": "#1f4e9c", "lw": 1.1, "ls": "-"},
    "pid": {"color": "#d1495b", "lw": 0.9, "ls": "--"},
}
AXES = ("X_I", "Y_I", "Z_I")
AXIS_TEX = ("$X_I$", "$Y_I$", "$Z_I$")  # typeset, as every axis label
PLANES = ((0, 1, "(a) $X_I O Y_I$"), (1, 2, "(b) $Y_I O Z_I$"), (0, 2, "(c) $X_I O Z_I$"))
TAUS = (r"$\tau_u$", r"$\tau_v$", r"$\tau_w$")
Window = tuple[float, float] | None
INSET_BOTTOM = 0.62  # axes fraction: steady-state data below, the transient inset above


def label(controller: str) -> str:
    return CONTROLLER_LABELS.get(controller, controller)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update(
        {
            "font.size": 9,
            "axes.titlesize": 9,
            "axes.labelsize": 9,
            "legend.fontsize": 8,
            "xtick.labelsize": 8,
            "ytick.labelsize": 8,
            "axes.grid": True,
            "grid.color": "0.88",
            "grid.linewidth": 0.6,
        }
    )
    return plt


def _save(fig, out: Path, name: str) -> list[Path]:
    paths = []
    for ext in FORMATS:
        p = out / f"{name}.{ext}"
        fig.savefig(p, dpi=DPI)
        paths.append(p)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return paths


# ------------------------------------------------------------------------------ time series


def _limits(values: Sequence[np.ndarray], floor: float) -> tuple[float, float]:
    """y limits around the values, never narrower than ``floor``, including 0 when near it."""
    v = np.concatenate([np.ravel(x) for x in values])
    v = v[np.isfinite(v)]
    lo, hi = (float(v.min()), float(v.max())) if v.size else (0.0, 0.0)
    if lo > 0 and lo < 0.5 * hi:
        lo = 0.0
    if hi < 0 and hi > 0.5 * lo:
        hi = 0.0
    span = max(hi - lo, floor)
    mid = 0.5 * (lo + hi)
    lo, hi = min(lo, mid - span / 2), max(hi, mid + span / 2)
    pad = 0.08 * (hi - lo)
    return lo - pad, hi + pad


def _series(
    ax,
    t: np.ndarray,
    curves: Sequence[tuple[np.ndarray, dict]],
    steady_from: float,
    window: Window,
    floor: float,
    inset: bool = True,
) -> None:
    """Curves over t; y scaled to the steady state (or the window); transient in an inset."""
    for y, style in curves:
        ax.plot(t, y, **style)
    ys = [y for y, _ in curves]
    if window is not None:
        sel = (t >= window[0]) & (t <= window[1])
        ax.set_xlim(*window)
        ax.set_ylim(*_limits([y[sel] for y in ys], floor))
        return
    steady = t >= steady_from - 1e-9
    lo, hi = _limits([y[steady] for y in ys], floor)
    ax.set_xlim(t[0], t[-1])
    ax.axvspan(t[0], steady_from, color="0.94", zorder=0, lw=0)
    transient = ~steady
    off_scale = any(np.any((y[transient] < lo) | (y[transient] > hi)) for y in ys)
    if not (inset and off_scale):
        ax.set_ylim(lo, hi)
        return
    # the steady state fills the lower 62 % of the panel, the inset the headroom above it
    ax.set_ylim(lo, lo + (hi - lo) / INSET_BOTTOM)
    ins = ax.inset_axes((0.62, INSET_BOTTOM + 0.02, 0.36, 0.98 - INSET_BOTTOM - 0.1))
    end = int(np.searchsorted(t, steady_from)) + 1
    for y, style in curves:
        ins.plot(t[:end], y[:end], **{**style, "lw": 0.8})
    ins.set_xlim(t[0], t[end - 1])
    ins.set_ylim(*_limits([y[:end] for y in ys], floor))
    ins.tick_params(labelsize=6, length=2, pad=1)
    ins.grid(False)
    ins.set_title(f"transient, 0-{steady_from:g} s", fontsize=6, pad=2, loc="right")


def _note(fig, window: Window, steady_from: float) -> str:
    if window is not None:
        return f"t = {window[0]:g} to {window[1]:g} s"
    return f"y scaled to the steady state t >= {steady_from:g} s; the transient (shaded) in the insets"


def _controller_curves(runs: dict[str, SimResult], pick) -> list[tuple[np.ndarray, dict]]:
    return [(pick(r), {**CONTROLLER_STYLES.get(c, {}), "label": label(c)}) for c, r in runs.items()]


def _legend(fig, axes) -> None:
    handles, labels = axes.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=max(1, len(labels)), frameon=False)


def _moving_axes(runs: dict[str, SimResult]) -> list[int]:
    """The inertial axes along which something moves (a planar run: X and Y only)."""
    span = sum(
        np.ptp(r.pos.reshape(-1, 3), axis=0) + np.ptp(r.ref.reshape(-1, 3), axis=0) for r in runs.values()
    )
    return [a for a in range(3) if span[a] > 1e-9] or [0]


def _tracking_error(runs: dict[str, SimResult], window: Window):
    """One row of panels per inertial axis and controller, each on its own y scale: the PID's
    decimetre errors would flatten the ADRC's millimetre ones on a shared axis."""
    plt = _plt()
    first = next(iter(runs.values()))
    n, t, ss = first.pos.shape[1], first.t, first.config.metrics_start
    axes = _moving_axes(runs)
    rows = [(a, c) for a in axes for c in runs]
    fig, axs = plt.subplots(
        len(rows), n, figsize=(3.4 * n, (2.4 if len(runs) == 1 else 1.9) * len(rows) + 0.6), sharex=True,
        squeeze=False, layout="constrained",
    )  # fmt: skip
    for row, (a, c) in enumerate(rows):
        r = runs[c]
        for i in range(n):
            ax = axs[row, i]
            style = {**CONTROLLER_STYLES.get(c, {}), "label": label(c)}
            _series(ax, t, [(r.pos[:, i, a] - r.ref[:, i, a], style)], ss, window, floor=0.002)
            if row == 0:
                ax.set_title(f"robot {i + 1}")
            if i == 0:
                ax.set_ylabel(f"{AXIS_TEX[a]} error (m)" + (f"\n{c.upper()}" if len(runs) > 1 else ""))
            if row == len(rows) - 1:
                ax.set_xlabel("$t$ (s)")
    handles = [axs[k, 0].get_legend_handles_labels() for k in range(len(runs))]
    fig.legend(
        [h for hs, _ in handles for h in hs], [lb for _, ls in handles for lb in ls],
        loc="outside lower center", ncols=len(runs), frameon=False,
    )  # fmt: skip
    fig.suptitle(
        f"{first.config.name}: tracking error per robot and axis (position - virtual-structure reference)"
        + ("; each controller on its own scale" if len(runs) > 1 else "")
        + "\n"
        + _note(fig, window, ss),
        fontsize=9,
    )
    return fig


def _formation_error(runs: dict[str, SimResult], window: Window):
    plt = _plt()
    first = next(iter(runs.values()))
    n, t, ss = first.pos.shape[1], first.t, first.config.metrics_start
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    errs = {c: formation_errors(r.pos, r.ref) for c, r in runs.items()}
    cols = min(3, len(pairs))
    rows = -(-len(pairs) // cols)
    fig, axs = plt.subplots(
        rows, cols, figsize=(max(7.2, 3.6 * cols), 2.9 * rows + 0.9), sharex=True, squeeze=False,
        layout="constrained",
    )  # fmt: skip
    for p, (i, j) in enumerate(pairs):
        ax = axs[p // cols, p % cols]
        curves = [(errs[c][:, p], {**CONTROLLER_STYLES.get(c, {}), "label": label(c)}) for c in runs]
        _series(ax, t, curves, ss, window, floor=0.01)
        ax.set_title(f"robots {i + 1} and {j + 1}")
        ax.set_xlabel("$t$ (s)")
        if p % cols == 0:
            ax.set_ylabel("distance error (m)")
    for p in range(len(pairs), rows * cols):
        axs[p // cols, p % cols].set_visible(False)
    _legend(fig, axs[0, 0])
    fig.suptitle(
        f"{first.config.name}: formation distance error "
        r"$\left|\, \|p_i - p_j\| - \|r_i - r_j\| \,\right|$"
        "\n(p: positions, r: references)"
        "\n" + _note(fig, window, ss),
        fontsize=9,
    )
    return fig


def _control_inputs(runs: dict[str, SimResult], window: Window):
    plt = _plt()
    first = next(iter(runs.values()))
    n, t, ss = first.pos.shape[1], first.t, first.config.metrics_start
    cols = _moving_axes(runs)  # a planar run has no heave input
    fig, axs = plt.subplots(
        n, len(cols), figsize=(3.4 * len(cols), 2.4 * n + 0.7), sharex=True, squeeze=False,
        layout="constrained",
    )  # fmt: skip
    for i in range(n):
        for col, a in enumerate(cols):
            ax = axs[i, col]
            _series(
                ax, t, _controller_curves(runs, lambda r, i=i, a=a: r.tau[:, i, a]), ss, window, floor=0.1
            )
            if i == 0:
                ax.set_title(f"{TAUS[a]} (N)")
            if col == 0:
                ax.set_ylabel(f"({chr(97 + i)}) robot {i + 1}")
            if i == n - 1:
                ax.set_xlabel("$t$ (s)")
    _legend(fig, axs[0, 0])
    fig.suptitle(
        f"{first.config.name}: control inputs (force demands of the inner loop)\n" + _note(fig, window, ss),
        fontsize=9,
    )
    return fig


def _thrusters(r: SimResult, window: Window):
    plt = _plt()
    n, t, ss = r.pos.shape[1], r.t, r.config.metrics_start
    fig, axs = plt.subplots(2, n, figsize=(3.6 * n, 5.6), sharex=True, squeeze=False, layout="constrained")
    colors = ("#1b9e77", "#d95f02", "#7570b3", "#e7298a")
    for i in range(n):
        thrust = [
            (r.thrust[:, i, k], {"color": colors[k], "lw": 0.9, "label": f"$F_{k + 1}$"}) for k in range(4)
        ]
        servo = [
            (np.degrees(r.servo[:, i, k]), {"color": colors[k], "lw": 0.9, "label": rf"$\chi_{k + 1}$"})
            for k in range(4)
        ]
        _series(axs[0, i], t, thrust, ss, window, floor=0.05)
        _series(axs[1, i], t, servo, ss, window, floor=1.0)
        axs[0, i].set_title(f"robot {i + 1}")
        axs[1, i].set_xlabel("$t$ (s)")
    axs[0, 0].set_ylabel("thrust (N)")
    axs[1, 0].set_ylabel("servo angle (deg)")
    handles = [plt.Line2D([], [], color=colors[k], lw=1.2) for k in range(4)]
    names = [rf"thruster {k + 1} ($F_{k + 1}$, $\chi_{k + 1}$)" for k in range(4)]
    fig.legend(handles, names, loc="outside lower center", ncols=4, frameon=False)
    fig.suptitle(
        f"{r.config.name}: thruster commands of {label(r.controller)}, {r.actuators} actuators\n"
        + _note(fig, window, ss),
        fontsize=9,
    )
    return fig


# ------------------------------------------------------------------------------ trajectories


def _robot_colors(n: int) -> list[str]:
    base = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#17becf")
    return [base[i % len(base)] for i in range(n)]


def _selected(r: SimResult, window: Window) -> np.ndarray:
    if window is None:
        return np.ones(len(r.t), dtype=bool)
    return (r.t >= window[0]) & (r.t <= window[1])


def _trajectory_3d(r: SimResult, window: Window):
    plt = _plt()
    n = r.pos.shape[1]
    sel = _selected(r, window)
    colors = _robot_colors(n)
    fig = plt.figure(figsize=(6.8, 5.6), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    for i in range(n):
        p, q = r.pos[sel, i], r.ref[sel, i]
        ax.plot(*q.T, color=colors[i], lw=4.0, alpha=0.25, label=f"reference {i + 1}")
        ax.plot(*p.T, color=colors[i], lw=1.1, label=f"robot {i + 1}")
        ax.scatter(*p[0], color=colors[i], s=14, marker="o")
    for k, idx in enumerate(np.flatnonzero(sel)[_formation_instants_idx(sel)]):
        loop = np.vstack([r.pos[idx], r.pos[idx][:1]])
        ax.plot(*loop.T, "--", color="0.45", lw=0.8, label="formation" if k == 0 else None)
    ax.set_xlabel("$X_I$ (m)")
    ax.set_ylabel("$Y_I$ (m)")
    ax.set_zlabel("$Z_I$ (m)")
    span = np.ptp(r.pos[sel].reshape(-1, 3), axis=0)
    ax.set_box_aspect(np.maximum(span, 0.55 * span.max()))
    ax.legend(loc="upper left", ncols=2, fontsize=7)
    ax.set_title(
        f"{r.config.name}: formation tracking ({label(r.controller)}), 3D\n"
        "dots: initial positions; dashed: the formation at evenly spaced instants",
        fontsize=9,
    )
    return fig


def _formation_instants_idx(sel: np.ndarray, count: int = 6) -> np.ndarray:
    m = int(np.count_nonzero(sel))
    return np.linspace(0, m - 1, min(count, m)).astype(int)


def _planes(r: SimResult) -> list[tuple[int, int, str]]:
    """The plane views with extent: a planar run (z constant) keeps only X-Y."""
    span = np.ptp(r.pos.reshape(-1, 3), axis=0) + np.ptp(r.ref.reshape(-1, 3), axis=0)
    flat = span < 1e-9
    return [(a, b, title) for a, b, title in PLANES if not (flat[a] or flat[b])] or [PLANES[0]]


def _trajectory_planes(r: SimResult, window: Window):
    plt = _plt()
    n = r.pos.shape[1]
    sel = _selected(r, window)
    colors = _robot_colors(n)
    planes = _planes(r)
    fig, axs = plt.subplots(
        1, len(planes), figsize=(4.0 * len(planes) + 2.0 * (len(planes) == 1), 4.6), squeeze=False,
        layout="constrained",
    )  # fmt: skip
    instants = np.flatnonzero(sel)[_formation_instants_idx(sel)]
    for ax, (a, b, title) in zip(axs[0], planes, strict=True):
        for i in range(n):
            p, q = r.pos[sel, i], r.ref[sel, i]
            ax.plot(q[:, a], q[:, b], color=colors[i], lw=4.0, alpha=0.25, label=f"reference {i + 1}")
            ax.plot(p[:, a], p[:, b], color=colors[i], lw=1.1, label=f"robot {i + 1}")
            ax.plot(p[0, a], p[0, b], "o", color=colors[i], ms=3.5)
        for k, idx in enumerate(instants):
            loop = np.vstack([r.pos[idx], r.pos[idx][:1]])
            ax.plot(loop[:, a], loop[:, b], "--", color="0.45", lw=0.8, label="formation" if k == 0 else None)
        ax.set_xlabel(f"{AXIS_TEX[a]} (m)")
        ax.set_ylabel(f"{AXIS_TEX[b]} (m)")
        ax.set_title(title if len(planes) > 1 else title[4:] + " (the run is planar)")
        ax.set_aspect("equal", adjustable="box")
    handles, labels = axs[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=min(2 * n + 1, 7), frameon=False)
    fig.suptitle(
        f"{r.config.name}: formation tracking ({label(r.controller)}), plane views\n"
        "dots: initial positions; dashed: the formation at evenly spaced instants",
        fontsize=9,
    )
    return fig


# ------------------------------------------------------------------------------ entry points


def make_figures(runs: dict[str, SimResult], window: Window = None) -> dict[str, object]:
    """Every figure of ``runs`` (controller -> result of one scenario), as matplotlib Figures
    keyed by file name (``FIGURES``); the first run is the one trajectories and thrusters show."""
    if not runs:
        raise ValueError("no runs to plot")
    if window is not None and not window[0] < window[1]:
        raise ValueError(f"window: T0 = {window[0]:g} must be before T1 = {window[1]:g}")
    primary = next(iter(runs.values()))
    makers = {
        "trajectory_3d": lambda: _trajectory_3d(primary, window),
        "trajectory_planes": lambda: _trajectory_planes(primary, window),
        "tracking_error": lambda: _tracking_error(runs, window),
        "formation_error": lambda: _formation_error(runs, window),
        "control_inputs": lambda: _control_inputs(runs, window),
        "thrusters": lambda: _thrusters(primary, window),
    }
    return {name: makers[name]() for name in FIGURES}


def write_figures(runs: dict[str, SimResult], out: str | Path, window: Window = None) -> list[Path]:
    """Write every figure of ``runs`` into folder ``out`` as PNG and PDF; returns the files."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for name, fig in make_figures(runs, window).items():
        written += _save(fig, out, name)
    return written
