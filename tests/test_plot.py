"""The figures as a reader sees them: one per view, both controllers where the paper compares
them, axes scaled to the steady state with the transient in an inset, legends, resolution."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from shipped_runs import shipped_run

from busr.plot import DPI, FIGURES, make_figures, write_figures
from busr.simulate import SimResult


@pytest.fixture(scope="module")
def runs() -> dict[str, SimResult]:
    return {c: shipped_run("straight", "f64", c, "ideal") for c in ("adrc", "pid")}


@pytest.fixture(scope="module")
def figures(runs):
    return make_figures(runs)


def _legend_texts(fig) -> set[str]:
    legends = list(fig.legends) + [ax.get_legend() for ax in fig.axes if ax.get_legend()]
    return {t.get_text() for lg in legends for t in lg.get_texts()}


def test_one_figure_per_view_with_a_legend(figures) -> None:
    assert list(figures) == list(FIGURES)
    for name, fig in figures.items():
        assert _legend_texts(fig), f"{name} has no legend"


@pytest.mark.parametrize("name", ["tracking_error", "formation_error", "control_inputs"])
def test_both_controllers_are_overlaid(figures, name: str) -> None:
    assert {"VS-C-POV-ADRC", "VS-POP-PID"} <= _legend_texts(figures[name])
    insets = {c for ax in figures[name].axes for c in ax.child_axes}
    main_axes = [ax for ax in figures[name].axes if ax not in insets and ax.get_visible()]
    assert main_axes and all(len(ax.lines) == 2 for ax in main_axes)


def test_tracking_error_axes_are_scaled_to_the_steady_state(runs, figures) -> None:
    steady = runs["adrc"].t >= runs["adrc"].config.metrics_start
    errs = [r.pos[:, 0, 0] - r.ref[:, 0, 0] for r in runs.values()]  # robot 1, X_I
    s_lo = min(e[steady].min() for e in errs)
    s_hi = max(e[steady].max() for e in errs)
    ax = figures["tracking_error"].axes[0]
    lo, hi = ax.get_ylim()
    assert lo <= s_lo and s_hi <= hi
    assert (s_hi - s_lo) >= 0.5 * (hi - lo)  # the steady state fills the panel
    assert any(((e[~steady] < lo) | (e[~steady] > hi)).any() for e in errs)  # the transient is off scale
    (inset,) = ax.child_axes  # ... and at full scale in the inset
    ilo, ihi = inset.get_ylim()
    assert all(ilo <= e[~steady].min() and e[~steady].max() <= ihi for e in errs)
    assert inset.get_xlim()[1] == pytest.approx(runs["adrc"].config.metrics_start, abs=0.05)


def test_thrusts_and_servo_angles_have_their_own_panels(figures) -> None:
    fig = figures["thrusters"]
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert labels.count("thrust (N)") == 1 and labels.count("servo angle (deg)") == 1
    main_axes = [ax for ax in fig.axes if ax not in {c for a in fig.axes for c in a.child_axes}]
    boxes = [tuple(np.round(ax.get_position().bounds, 4)) for ax in main_axes]
    assert len(boxes) == len(set(boxes)) == 2 * 3  # thrust and servo rows x 3 robots, no twin axes


def test_window_shows_only_that_span(runs) -> None:
    figs = make_figures(runs, window=(0.0, 10.0))
    ax = figs["tracking_error"].axes[0]
    assert ax.get_xlim() == (0.0, 10.0) and not ax.child_axes
    r = runs["adrc"]
    sel = r.t <= 10.0
    peak = np.abs(r.pos[sel, 0, 0] - r.ref[sel, 0, 0]).max()
    lo, hi = ax.get_ylim()
    assert lo <= -peak or hi >= peak  # the transient is inside the window, at full scale


def _png_dpi(path: Path) -> float:
    data = path.read_bytes()
    i = data.index(b"pHYs")
    ppm_x, _, unit = struct.unpack(">IIB", data[i + 4 : i + 13])
    assert unit == 1  # metres
    return ppm_x * 0.0254


def test_files_are_png_at_the_stated_resolution_and_pdf(runs, tmp_path: Path) -> None:
    files = write_figures(runs, tmp_path)
    assert len(files) == 2 * len(FIGURES)
    assert DPI >= 150
    for name in FIGURES:
        assert _png_dpi(tmp_path / f"{name}.png") == pytest.approx(DPI, abs=1)
        assert (tmp_path / f"{name}.pdf").stat().st_size > 10_000
