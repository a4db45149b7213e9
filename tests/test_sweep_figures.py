"""The sweep figures read correctly: a legend names only the attribute sets drawn, a heat
map has a panel only for a set with data and no label over its neighbour, and its colour
scale covers the data (values below 0.5 apart). On committed sweeps' rows (real scores; no
rendering, no scoring), cut down to the paper's classifier and sets, and to fewer sets to
make a sweep that scored some sets only."""
from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from matplotlib.figure import Figure

from bodyx_eval.ablation import PAPER_SETS, subset_label
from bodyx_sweep.report import CLASSIFIER, heat_figure, line_figure, point_results, read_rows, write_figures
from bodyx_sweep.spec import load_spec
from tests.conftest import ROOT

FULL = subset_label(PAPER_SETS[-1])
PAPER = [subset_label(s) for s in PAPER_SETS]


def results(name: str, sets: list[str], classifiers: tuple[str, ...] = (CLASSIFIER,)):
    spec = load_spec(ROOT / "sweeps" / f"{name}.toml")
    rows = read_rows(ROOT / "reports" / "sweeps" / name / "sweep.csv")
    rows = rows[rows["attributes"].isin(sets) & rows["classifier"].isin(classifiers)].reset_index(drop=True)
    return spec, point_results(spec, rows)


@pytest.fixture(scope="module")
def coarse():
    return results("coarse-block", PAPER)


@pytest.fixture(scope="module")
def world_without_full_set():
    """Two generator axes and the failure policy; every paper set but D+L+C+E scored."""
    return results("world-change", [s for s in PAPER if s != FULL])


@pytest.fixture(autouse=True)
def close_figures():
    yield
    plt.close("all")


def legend_texts(fig: Figure) -> list[str]:
    return [t.get_text() for legend in fig.legends for t in legend.get_texts()]


def panels(fig: Figure) -> list:
    """The heat map's panels (the colourbar's axes holds no image)."""
    return [ax for ax in fig.axes if ax.images]


def drawn_extent(fig: Figure, artist):
    fig.canvas.draw()
    return artist.get_window_extent(fig.canvas.get_renderer())


def overlaps(a, b) -> bool:
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


# ------------------------------------------------------------------ legends
def test_line_legend_names_every_set_with_data(coarse):
    spec, res = coarse
    fig = line_figure(spec, res, spec.swept[0])
    assert legend_texts(fig) == ["D", "L", "D+L", "D+L+C+E"]


def test_line_legend_leaves_out_a_set_without_data(world_without_full_set):
    spec, res = world_without_full_set
    for axis in spec.swept:
        fig = line_figure(spec, res, axis)
        assert legend_texts(fig) == ["D", "L", "D+L"], axis.name
        drawn = {line.get_label() for ax in fig.axes for line in ax.get_lines()}
        assert drawn == {"D", "L", "D+L"}, axis.name


def test_line_row_labels_stay_within_their_rows(world_without_full_set):
    """Six rows labelled by two axes each: no label runs into the next row's."""
    spec, res = world_without_full_set
    fig = line_figure(spec, res, spec.swept[0])
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    labels = [ax.yaxis.label for ax in fig.axes if ax.get_ylabel()]
    assert len(labels) == 6
    boxes = [label.get_window_extent(renderer) for label in labels]
    for i, a in enumerate(boxes):
        for b in boxes[i + 1:]:
            assert not overlaps(a, b)


def test_no_figure_for_a_sweep_without_the_figures_classifier(tmp_path):
    spec, res = results("stand-in-width", PAPER, classifiers=("chance",))
    assert res and write_figures(spec, res, tmp_path) == []
    assert not (tmp_path / "figures").exists()


# ------------------------------------------------------------------ heat maps
def heat(spec, res, rest=None) -> Figure:
    x_axis, y_axis = spec.swept[0], spec.swept[1]
    return heat_figure(spec, res, x_axis, y_axis, rest or {})


def test_heat_map_has_a_panel_per_set_with_data_only(coarse, world_without_full_set):
    spec, res = coarse
    assert [ax.get_title() for ax in panels(heat(spec, res))] == ["D", "L", "D+L", "D+L+C+E"]
    spec, res = world_without_full_set
    fig = heat(spec, res, {"failure_policy": "zero"})
    assert [ax.get_title() for ax in panels(fig)] == ["D", "L", "D+L"]
    assert len(fig.axes) == 3 + 1   # the panels and the colourbar: no empty axes left
    for ax in panels(fig):
        assert np.isfinite(ax.images[0].get_array()).all()


def test_heat_map_labels_do_not_overlap_a_neighbouring_panel(coarse):
    """The y tick labels ("random", "exclude") sit left of the first panel only."""
    spec, res = coarse
    fig = heat(spec, res)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    axes = panels(fig)
    frames = [ax.get_window_extent(renderer) for ax in axes]
    for ax in axes:
        texts = [t for t in ax.get_yticklabels() + ax.get_xticklabels() + [ax.yaxis.label, ax.xaxis.label, ax.title]
                 if t.get_visible() and t.get_text()]
        for text in texts:
            box = text.get_window_extent(renderer)
            for other, frame in zip(axes, frames):
                if other is not ax:
                    assert not overlaps(box, frame), (ax.get_title(), text.get_text(), other.get_title())
    shown = [[t.get_text() for t in ax.get_yticklabels() if t.get_visible() and t.get_text()] for ax in axes]
    assert shown == [["zero", "exclude", "random"], [], [], []]


def test_heat_map_colour_scale_covers_the_data(coarse):
    """coarse-block's D under `zero` goes from 0.38 to 0.49: below 0.5, still told apart."""
    spec, res = coarse
    fig = heat(spec, res)
    values = np.concatenate([np.asarray(ax.images[0].get_array()).ravel() for ax in panels(fig)])
    assert values.min() < 0.45
    for ax in panels(fig):
        norm = ax.images[0].norm
        assert norm.vmin <= values.min() and norm.vmax >= values.max()
    image = panels(fig)[0].images[0]
    low, high = (np.array(image.cmap(image.norm(v))[:3]) for v in (0.38, 0.45))
    assert np.linalg.norm(low - high) > 0.05
    label = fig.axes[-1].get_ylabel()
    assert "0–1" in label, label   # the fixed range is stated where the colours are read
