"""Figures like the paper's Figures 10-19: trajectories with the formation drawn, tracking and
formation errors, control inputs."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from busr.metrics import formation_errors
from busr.simulate import SimResult

PLANES = (("X_I", "Y_I", 0, 1), ("Y_I", "Z_I", 1, 2), ("X_I", "Z_I", 0, 2))


def _formation_instants(r: SimResult, count: int = 5) -> np.ndarray:
    return np.linspace(0, len(r.t) - 1, count).astype(int)


def _draw_formation(ax, pts: np.ndarray, i0: int, i1: int | None = None) -> None:
    """The polygon through the robots (gray dashed), in 3D when i1 is None."""
    loop = np.vstack([pts, pts[:1]])
    if i1 is None:
        ax.plot(loop[:, 0], loop[:, 1], loop[:, 2], "--", color="0.5", lw=0.8)
    else:
        ax.plot(loop[:, i0], loop[:, i1], "--", color="0.5", lw=0.8)


def plot_result(r: SimResult, path: str | Path) -> None:
    """Write the figure for one run to ``path`` (PNG, or any format matplotlib knows)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = r.pos.shape[1]
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    fig = plt.figure(figsize=(16, 13), layout="constrained")
    grid = fig.add_gridspec(4, 4)
    title = f"{r.config.name}: {r.controller}, {r.numeric}, {r.actuators} actuators"
    fig.suptitle(title)

    ax3 = fig.add_subplot(grid[0, 0], projection="3d")
    for i in range(n):
        c = colors[i % len(colors)]
        ax3.plot(*r.pos[:, i].T, color=c, lw=1.0, label=f"robot {i + 1}")
        ax3.plot(*r.ref[:, i].T, ":", color=c, lw=0.8)
    for k in _formation_instants(r):
        _draw_formation(ax3, r.pos[k], 0, None)
    ax3.set_xlabel("X_I (m)")
    ax3.set_ylabel("Y_I (m)")
    ax3.set_zlabel("Z_I (m)")
    ax3.legend(fontsize="small")
    for col, (xl, yl, a, b) in enumerate(PLANES, start=1):
        ax = fig.add_subplot(grid[0, col])
        for i in range(n):
            c = colors[i % len(colors)]
            ax.plot(r.pos[:, i, a], r.pos[:, i, b], color=c, lw=1.0)
            ax.plot(r.ref[:, i, a], r.ref[:, i, b], ":", color=c, lw=0.8)
        for k in _formation_instants(r):
            _draw_formation(ax, r.pos[k], a, b)
        ax.set_xlabel(f"{xl} (m)")
        ax.set_ylabel(f"{yl} (m)")
        ax.set_title(f"{xl}O{yl} (solid: robots, dotted: references)", fontsize="small")

    err = r.pos - r.ref
    for a, name in enumerate(("X_I", "Y_I", "Z_I")):
        ax = fig.add_subplot(grid[1, a])
        for i in range(n):
            ax.plot(r.t, err[:, i, a], color=colors[i % len(colors)], lw=0.8, label=f"robot {i + 1}")
        ax.set_title(f"tracking error along {name}", fontsize="small")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("m")
        ax.axvline(r.config.metrics_start, color="0.7", lw=0.6)
    ax = fig.add_subplot(grid[1, 3])
    fe = formation_errors(r.pos, r.ref)
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    for p, (i, j) in enumerate(pairs):
        ax.plot(r.t, fe[:, p], lw=0.8, label=f"{i + 1}-{j + 1}")
    ax.set_title("formation distance error", fontsize="small")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("m")
    if len(pairs) <= 10:
        ax.legend(fontsize="x-small")

    for a, name in enumerate(("tau_u", "tau_v", "tau_w")):
        ax = fig.add_subplot(grid[2, a])
        for i in range(n):
            ax.plot(r.t, r.tau[:, i, a], color=colors[i % len(colors)], lw=0.8)
        ax.set_title(f"control input {name} (N)", fontsize="small")
        ax.set_xlabel("t (s)")
    ax = fig.add_subplot(grid[2, 3])
    for a, name in enumerate(("u_d", "v_d", "w_d")):
        ax.plot(r.t, r.vel_desired[:, 0, a], lw=0.8, label=name)
    ax.set_title("robot 1 desired velocity (RG, m/s)", fontsize="small")
    ax.legend(fontsize="x-small")
    ax.set_xlabel("t (s)")

    for k in range(4):
        ax = fig.add_subplot(grid[3, k])
        for i in range(n):
            ax.plot(r.t, r.thrust[:, i, k], color=colors[i % len(colors)], lw=0.8)
        ax2 = ax.twinx()
        for i in range(n):
            ax2.plot(r.t, np.degrees(r.servo[:, i, k]), ":", color=colors[i % len(colors)], lw=0.6)
        ax.set_title(f"thruster {k + 1}: F (solid, N), chi (dotted, deg)", fontsize="small")
        ax.set_xlabel("t (s)")
    fig.savefig(path, dpi=90)
    plt.close(fig)
