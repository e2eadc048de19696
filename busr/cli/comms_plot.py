"""Heat maps of a link-model sweep (``busr.analysis.comms_sweep.sweep``): one figure per scenario.

Rows: formation distance error max and mean square tracking error over t >= t0; columns: the
methods; cells: latency (x, to scale: each cell spans halfway to its neighbours) by loss (y), the
value printed in each, a diverged run marked.  The
dashed line is the classical full-delay margin of the consensus loop (``busr.analysis.delay_margin``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from busr.cli.plot import DPI, _plt

ROWS = (
    ("formation_error_max", "formation error max,\nt >= t0 (m)"),
    ("formation_error_max_settled", "formation error max,\nlast 10 s (m)"),
    ("mse_mean", "mean MSE, t >= t0 (m$^2$)"),
)


def _grid(cells: list[dict[str, Any]], method: str, key: str, lat: list, loss: list) -> np.ndarray:
    g = np.full((len(loss), len(lat)), np.nan)
    for c in cells:
        if c["method"] == method and c.get(key) is not None:
            g[loss.index(c["loss"]), lat.index(c["latency"])] = c[key]
    return g


def cell_edges(values: list[float]) -> np.ndarray:
    """Cell boundaries on a true scale: halfway between neighbouring values, the outer cells as wide
    on their outer side as on their inner one (never below 0: a latency)."""
    v = np.asarray(values, dtype=float)
    if v.size == 1:
        return np.array([max(0.0, v[0] - 0.5), v[0] + 0.5])
    mid = 0.5 * (v[1:] + v[:-1])
    lo, hi = v[0] - (mid[0] - v[0]), v[-1] + (v[-1] - mid[-1])
    return np.concatenate([[max(0.0, lo) if v[0] >= 0 else lo], mid, [hi]])


def heatmaps(result: dict[str, Any], out: Path) -> list[Path]:
    """Write ``comms_<scenario>.png`` (and .pdf) into ``out`` (created if missing; its parent was
    checked up front); returns the files."""
    out.mkdir(exist_ok=True)
    plt = _plt()
    from matplotlib.colors import LogNorm

    lat, loss, methods = result["latencies"], result["losses"], result["methods"]
    paths: list[Path] = []
    for name, sc in result["scenarios"].items():
        fig, axes = plt.subplots(len(ROWS), len(methods), figsize=(3.3 * len(methods), 8.2), squeeze=False,
                                 constrained_layout=True)  # fmt: skip
        for r, (key, label) in enumerate(ROWS):
            grids = [_grid(sc["cells"], m, key, lat, loss) for m in methods]
            ideal_value = np.array([sc["ideal"].get(key, np.nan)])
            vals = np.concatenate([g[np.isfinite(g)] for g in grids] + [ideal_value])
            vals = vals[np.isfinite(vals)]
            norm = LogNorm(vmin=max(vals.min(), 1e-9), vmax=vals.max())
            for c, (m, g) in enumerate(zip(methods, grids, strict=True)):
                ax = axes[r][c]
                xe = cell_edges(lat)
                im = ax.pcolormesh(xe, np.arange(len(loss) + 1) - 0.5, g, cmap="viridis", norm=norm)
                ax.grid(False)
                for yi in range(len(loss)):
                    for xi in range(len(lat)):
                        v = g[yi, xi]
                        fmt = "{:.3f}" if key != "mse_mean" else "{:.0e}"
                        text = fmt.format(v) if np.isfinite(v) else "div."
                        light = np.isfinite(v) and norm(v) < 0.6
                        narrow = xe[xi + 1] - xe[xi] < 0.6 * (xe[-1] - xe[0]) / len(lat)
                        ax.text(0.5 * (xe[xi] + xe[xi + 1]), yi, text, ha="center", va="center",
                                fontsize=6.5, rotation=90 if narrow else 0,
                                color="white" if light else "black")  # fmt: skip
                ax.set_xlim(xe[0], xe[-1])
                ax.set_xticks(lat, [f"{x:g}" for x in lat], fontsize=7)
                ax.set_yticks(range(len(loss)), [f"{int(round(100 * x))}" for x in loss])
                margin = sc["margins"].get("full_delay")
                if margin is not None and lat[0] <= margin <= lat[-1]:
                    ax.axvline(margin, color="tab:red", ls="--", lw=1)
                if r == 0:
                    ax.set_title(f"method: {m}")
                if r == len(ROWS) - 1:
                    ax.set_xlabel("latency (s), to scale")
                if c == 0:
                    ax.set_ylabel("loss (%)")
            fig.colorbar(im, ax=list(axes[r]), label=label, shrink=0.9)
        ideal = sc["ideal"]
        bound = sc["margins"].get("full_delay")
        diverged = sum(1 for c in sc["cells"] if c.get("diverged"))
        fig.suptitle(
            f"{name} ({sc['robots']} robots), t0 = {result['t0']:g} s, broadcasts every "
            f"{result['comms'].get('period', 0.2):g} s; ideal links: formation error max "
            f"{ideal['formation_error_max']:.3f} m, mean MSE {ideal['mse_mean']:.1e} m$^2$\n"
            + (f"red dashes: the classical full-delay bound {bound:.2f} s; " if bound is not None else "")
            + f"{diverged} of {len(sc['cells'])} runs diverged",
            fontsize=9,
        )
        for ext in ("png", "pdf"):
            p = out / f"comms_{name}.{ext}"
            fig.savefig(p, dpi=DPI)
            paths.append(p)
        plt.close(fig)
    return paths
