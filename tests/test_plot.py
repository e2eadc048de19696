"""The figures as a reader sees them: one per view, both controllers where the paper compares
them, axes scaled to the steady state with the transient in an inset, legends, resolution."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from shipped_runs import shipped_run

from busr.cli.plot import DPI, FIGURES, make_figures, write_figures
from busr.sim.simulate import SimResult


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


def _main_axes(fig) -> list:
    insets = {c for ax in fig.axes for c in ax.child_axes}
    return [ax for ax in fig.axes if ax not in insets and ax.get_visible()]


@pytest.mark.parametrize("name", ["tracking_error", "formation_error", "control_inputs"])
def test_both_controllers_are_in_the_figure(figures, name: str) -> None:
    assert {"VS-C-POV-ADRC", "VS-POP-PID"} <= _legend_texts(figures[name])
    main_axes = _main_axes(figures[name])
    per_panel = 1 if name == "tracking_error" else 2  # tracking: each controller on its own panels
    assert main_axes and all(len(ax.lines) == per_panel for ax in main_axes)


def test_tracking_error_gives_each_controller_its_own_scale(runs, figures) -> None:
    """Rows: X_I ADRC, X_I PID, Y_I ADRC, ...; the ADRC's centimetre ripple fills its panel, not
    a flat line on the PID's decimetre scale."""
    axes = _main_axes(figures["tracking_error"])
    n = runs["adrc"].pos.shape[1]
    assert len(axes) == 3 * 2 * n
    steady = runs["adrc"].t >= runs["adrc"].config.metrics_start
    for row, c in enumerate(("adrc", "pid")):
        ax = axes[row * n]  # robot 1, X_I
        assert ax.get_ylabel() == f"$X_I$ error (m)\n{c.upper()}"
        e = runs[c].pos[:, 0, 0] - runs[c].ref[:, 0, 0]
        lo, hi = ax.get_ylim()
        assert lo <= e[steady].min() and e[steady].max() <= hi
        assert np.ptp(e[steady]) >= 0.5 * (hi - lo)  # the steady state fills the panel
        assert any((e[~steady] < lo) | (e[~steady] > hi))  # the transient is off scale
        (inset,) = ax.child_axes  # ... and at full scale in the inset
        ilo, ihi = inset.get_ylim()
        assert ilo <= e[~steady].min() and e[~steady].max() <= ihi
        assert inset.get_xlim()[1] == pytest.approx(runs["adrc"].config.metrics_start, abs=0.05)
    adrc, pid = (np.diff(axes[row * n].get_ylim())[0] for row in (0, 1))
    assert adrc < 0.2 * pid  # what a shared axis would have flattened


def test_every_axis_label_is_typeset(figures) -> None:
    """No literal ``X_I`` or ``t``-style names: a subscript or symbol is in math text."""
    import re

    for name, fig in figures.items():
        for ax in fig.axes:
            for text in (ax.get_xlabel(), ax.get_ylabel(), getattr(ax, "get_zlabel", lambda: "")()):
                plain = re.sub(r"\$[^$]*\$", "", text)
                assert "_" not in plain and not re.match(r"t \(s\)", text), (name, text)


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
