"""The paper's figures, redrawn from the measured cells with the ground truth added.

- `hist-<attribute>.png` (Figs. 5a, 6a, 8a, 9a): histogram of the normalized log observing
  variance over the posture cells, stacked by the true class, with the two components
  of the mixture the `paper` classifier fits on that attribute and its threshold g = 0;
  for an attribute that can fail, one per failure policy (`hist-<attribute>-<policy>.png`);
- `scatter-disparity-luminance.png` (Fig. 7): z of disparity against luminance, the
  fitted mixture's density and the discriminant line g = 0;
- `correction-image.png` (Fig. 4a): the mean centre patch of every posture cell laid out
  on the quantizer grid;
- `truth.png` (Fig. 4b): the true body cells on that mosaic, by texture of their part;
- `extracted-<attributes>.png` (Figs. 5c, 6c, 7c, 10): the cells `paper` judges body on
  each of the paper's attribute sets, true and false positives marked.

Mosaic layout: the first varying joint runs horizontally (cell index increasing to the
right), the second vertically (index increasing downwards). The evaluator is not told
which joint is pan or tilt; for the paper preset the two varying joints are the head's
pan (joint 0) and tilt (joint 1; the generator's tilt is positive looking down) while
the arm is held still, so the mosaic is the paper's pan × tilt layout with looking up
at the top, and left/right possibly mirrored by the pan joint's sign convention. A mosaic needs the grid
quantizer and one or two varying joints; otherwise those figures are skipped.
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle
from scipy.stats import norm
from threadpoolctl import threadpool_limits

from bodyx.contract import mask_colour
from bodyx_eval.ablation import PAPER_SETS, AblationResult, dataset_label, subset_label
from bodyx_eval.cells import CellTable
from bodyx_eval.classifiers import make_classifier
from bodyx_eval.classifiers.protocol import score_cells
from bodyx_eval.colours import FALSE_ALARM, FOUND, MISSED, hex_colour
from bodyx_eval.metrics import texture_of_cells
from bodyx_eval.report.io import save_figure

# A part's colour is the masks' and the viewer's (bodyx.contract.mask_colour of the part
# that carries the texture: 1 fine, 2 coarse, 3 plain, as docs/DATASET.md has them).
CLASS_COLOURS = {"world": "#9e9e9e", **{f"body: {texture}": "#%02x%02x%02x" % mask_colour(label)
                                        for label, texture in ((1, "fine"), (2, "coarse"), (3, "plain"))}}
TP, FP, FN = (hex_colour(c) for c in (FOUND, FALSE_ALARM, MISSED))
EMPTY_CELL = 200  # grey level of a grid cell with no kept visits


def truth_classes(table: CellTable) -> np.ndarray:
    """'world' or 'body: <texture>' per cell."""
    texture = texture_of_cells(table.dominant_part, table.parts)
    return np.array([f"body: {t or 'plain'}" if b else "world" for b, t in zip(table.is_body, texture)])


# ------------------------------------------------------------------------ histograms
def histogram_figure(table: CellTable, attribute: str, seed: int = 0, failure_policy: str = "zero") -> Figure:
    z = table.subset([attribute], failure_policy, seed=seed)
    has = ~np.isnan(z[:, 0])   # `exclude`: cells with too few valid visits have no value
    z, classes = z[has], truth_classes(table)[has]
    bins = np.linspace(0.0, 1.0, 21)
    width = bins[1] - bins[0]
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    names = [c for c in CLASS_COLOURS if (classes == c).any()]
    counts, _, _ = ax.hist([z[classes == c, 0] for c in names], bins=bins, stacked=True,
            color=[CLASS_COLOURS[c] for c in names], label=[f"{c} (truth)" for c in names],
            edgecolor="white", linewidth=0.5)
    clf = make_classifier("paper", random_state=seed)
    clf.fit(z)
    if clf.degenerate_ is None:
        x = np.linspace(0.0, 1.0, 400)
        m = clf.mixture_
        total = np.zeros_like(x)
        for k, label, style in ((clf.body_component_, "body component", "-"),
                                (clf.world_component_, "world component", "--")):
            curve = m.weights_[k] * norm.pdf(x, m.means_[k, 0], np.sqrt(m.covariances_[k, 0, 0]))
            curve *= table.q * width
            total += curve
            ax.plot(x, curve, style, color="black", linewidth=1.2, label=f"fitted {label}")
        ax.plot(x, total, ":", color="black", linewidth=1.0, label="fitted mixture")
        if clf.coef_[0] != 0:
            ax.axvline(-clf.intercept_ / clf.coef_[0], color="#d73027", linewidth=1.5,
                       label="g = 0 (paper's threshold)")
    else:
        ax.text(0.5, 0.9, "identical variances: no mixture", transform=ax.transAxes, ha="center")
    ax.set_xlim(0, 1)
    # the histogram sets the scale: a component fitted to a few identical cells is a spike
    ax.set_ylim(0, 1.25 * float(np.max(counts)))
    ax.set_xlabel(f"normalized log observing variance of {attribute}")
    ax.set_ylabel("number of posture cells")
    policy = f", failures: {failure_policy}" if attribute in table.failing else ""
    missing = f", {int((~has).sum())} without a value" if not has.all() else ""
    ax.set_title(f"{attribute}: {dataset_label(table)} ({int(has.sum())} cells{missing}{policy})", fontsize=10)
    ax.legend(fontsize=8, frameon=False)
    return fig


def scatter_figure(table: CellTable, seed: int = 0) -> Figure | None:
    if not {"disparity", "luminance"} <= set(table.attributes):
        return None
    z = table.subset(["disparity", "luminance"])
    classes = truth_classes(table)
    fig, ax = plt.subplots(figsize=(5.6, 5.0))
    for c, colour in CLASS_COLOURS.items():
        sel = classes == c
        if sel.any():
            ax.scatter(z[sel, 0], z[sel, 1], s=18, color=colour, label=f"{c} (truth)",
                       edgecolor="white", linewidth=0.3)
    clf = make_classifier("paper", random_state=seed).fit(z)
    if clf.degenerate_ is None:
        g = np.linspace(-0.05, 1.05, 221)
        gx, gy = np.meshgrid(g, g)
        grid = np.column_stack([gx.ravel(), gy.ravel()])
        m = clf.mixture_
        for k in (clf.body_component_, clf.world_component_):   # 1σ and 2σ ellipses
            d = grid - m.means_[k]
            mahalanobis = np.einsum("ni,ij,nj->n", d, np.linalg.inv(m.covariances_[k]), d)
            ax.contour(gx, gy, mahalanobis.reshape(gx.shape), levels=[1.0, 4.0], colors="black",
                       linewidths=0.7, linestyles=["-", ":"])
        ax.contour(gx, gy, clf.decision_function(grid).reshape(gx.shape), levels=[0.0],
                   colors="#d73027", linewidths=1.8)
        for k, marker in ((clf.body_component_, "P"), (clf.world_component_, "X")):
            ax.plot(*clf.mixture_.means_[k], marker=marker, color="black", markersize=10, linestyle="")
    handles, _ = ax.get_legend_handles_labels()
    handles += [Line2D([], [], color="#d73027", linewidth=1.8, label="g = 0 (paper)"),
                Line2D([], [], color="black", linewidth=0.7, label="fitted components (1σ, 2σ)"),
                Line2D([], [], color="black", marker="P", linestyle="", label="body mean"),
                Line2D([], [], color="black", marker="X", linestyle="", label="world mean")]
    ax.legend(handles=handles, fontsize=8, frameon=False, loc="upper left")
    ax.set_xlim(-0.05, 1.05)
    ax.set_ylim(-0.05, 1.05)
    ax.set_xlabel("normalized log observing variance of disparity")
    ax.set_ylabel("normalized log observing variance of luminance")
    ax.set_title(f"disparity vs luminance: {dataset_label(table)}")
    return fig


# --------------------------------------------------------------------------- mosaics
def mosaic_layout(table: CellTable) -> tuple[int, int] | None:
    """(columns, rows) of the mosaic grid, or None when the cells have no 1-D/2-D grid."""
    shape = table.grid_shape
    if shape is None or len(shape) not in (1, 2) or table.cell_coords.shape[1] != len(shape):
        return None
    return (int(shape[0]), int(shape[1]) if len(shape) == 2 else 1)


def cell_origins(table: CellTable) -> np.ndarray:
    """(q, 2) top-left pixel (x, y) of every cell's patch in the mosaic."""
    h, w = table.mean_patch.shape[1:3]
    col = table.cell_coords[:, 0]
    row = table.cell_coords[:, 1] if table.cell_coords.shape[1] > 1 else np.zeros_like(col)
    return np.column_stack([col * w, row * h])


def mosaic(table: CellTable) -> np.ndarray | None:
    """The correction image: (rows·h, columns·w, 3) uint8, empty grid cells grey."""
    layout = mosaic_layout(table)
    if layout is None:
        return None
    h, w = table.mean_patch.shape[1:3]
    image = np.full((layout[1] * h, layout[0] * w, 3), EMPTY_CELL, dtype=np.uint8)
    for (x, y), patch in zip(cell_origins(table), table.mean_patch):
        image[y:y + h, x:x + w] = patch
    return image


def _mosaic_axes(table: CellTable, image: np.ndarray) -> tuple[Figure, plt.Axes]:
    layout = mosaic_layout(table)
    h, w = table.mean_patch.shape[1:3]
    fig, ax = plt.subplots(figsize=(min(11.0, 0.5 * layout[0] + 1.5), min(8.0, 0.5 * layout[1] + 1.2)))
    ax.imshow(image, interpolation="nearest")
    joints = table.varying_joints
    ax.set_xticks(np.arange(layout[0]) * w + (w - 1) / 2, [str(i) for i in range(layout[0])], fontsize=7)
    ax.set_yticks(np.arange(layout[1]) * h + (h - 1) / 2, [str(i) for i in range(layout[1])], fontsize=7)
    ax.set_xlabel(f"cell index of varying joint {joints[0] if joints else '?'} →")
    if len(joints) > 1:
        ax.set_ylabel(f"cell index of varying joint {joints[1]} ↓")
    return fig, ax


def correction_figure(table: CellTable) -> Figure | None:
    image = mosaic(table)
    if image is None:
        return None
    fig, ax = _mosaic_axes(table, image)
    ax.set_title(f"correction image: mean centre patch per posture cell, {dataset_label(table)}")
    return fig


def _dimmed(table: CellTable, image: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """The mosaic with the cells not in `keep` faded towards white."""
    out = image.astype(np.float64)
    h, w = table.mean_patch.shape[1:3]
    for (x, y), k in zip(cell_origins(table), keep):
        if not k:
            out[y:y + h, x:x + w] = 255 - 0.3 * (255 - out[y:y + h, x:x + w])
    return out.astype(np.uint8)


def _outline(ax: plt.Axes, table: CellTable, cells: np.ndarray, colour: str, style: str = "-") -> None:
    h, w = table.mean_patch.shape[1:3]
    for x, y in cell_origins(table)[cells]:
        ax.add_patch(Rectangle((x - 0.5 + 0.6, y - 0.5 + 0.6), w - 1.2, h - 1.2, fill=False,
                               edgecolor=colour, linewidth=1.6, linestyle=style))


def truth_figure(table: CellTable) -> Figure | None:
    image = mosaic(table)
    if image is None:
        return None
    fig, ax = _mosaic_axes(table, _dimmed(table, image, table.is_body))
    classes = truth_classes(table)
    handles = []
    for c, colour in CLASS_COLOURS.items():
        if c != "world" and (classes == c).any():
            _outline(ax, table, classes == c, colour)
            handles.append(Patch(fill=False, edgecolor=colour, label=c))
    ax.legend(handles=handles, fontsize=8, frameon=False, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    ax.set_title(f"true body cells (ground truth): {int(table.is_body.sum())} of {table.q}")
    return fig


def extraction_figure(table: CellTable, predicted: np.ndarray, label: str) -> Figure | None:
    image = mosaic(table)
    if image is None:
        return None
    truth = table.is_body
    fig, ax = _mosaic_axes(table, _dimmed(table, image, predicted))
    counts = {}
    for name, cells, colour, style in (("true positive", predicted & truth, TP, "-"),
                                       ("false positive", predicted & ~truth, FP, "-"),
                                       ("missed body cell", ~predicted & truth, FN, "--")):
        _outline(ax, table, cells, colour, style)
        counts[name] = int(cells.sum())
    # filled swatches with a dark edge: a yellow or cyan outline alone hardly shows on white
    ax.legend(handles=[Patch(facecolor=c, edgecolor="0.25", linestyle=s, label=f"{n} ({counts[n]})")
                       for n, c, s in (("true positive", TP, "-"), ("false positive", FP, "-"),
                                       ("missed body cell", FN, "--"))],
              fontsize=8, frameon=False, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    ax.set_title(f"extracted by `paper` on {label}")
    return fig


# ------------------------------------------------------------------------- all of it
def write_figures(result: AblationResult, tables: Sequence[CellTable], out: Path) -> dict[str, list[Path]]:
    """Every figure for every dataset, under out/figures/<dataset>/; returns the paths."""
    with threadpool_limits(limits=1):   # tiny fits: threads only cost (see classifiers.protocol)
        return _write_figures(result, tables, out)


def _write_figures(result: AblationResult, tables: Sequence[CellTable], out: Path) -> dict[str, list[Path]]:
    seed = result.settings.seed
    written: dict[str, list[Path]] = {}
    for table in tables:
        folder = out / "figures" / dataset_label(table)
        figures: list[tuple[str, Figure | None]] = [
            (f"hist-{a}-{policy}" if a in table.failing else f"hist-{a}", histogram_figure(table, a, seed, policy))
            for a in table.attributes
            for policy in (result.settings.failure_policies if a in table.failing else ("zero",))]
        figures += [("scatter-disparity-luminance", scatter_figure(table, seed)),
                    ("correction-image", correction_figure(table)),
                    ("truth", truth_figure(table))]
        if "paper" in result.settings.classifiers:
            for subset in PAPER_SETS:
                if set(subset) <= set(table.attributes):
                    scores = score_cells("paper", table.subset(subset), table.is_body,
                                         table.cell_coords, random_state=seed)
                    label = subset_label(subset)
                    figures.append((f"extracted-{label}", extraction_figure(table, scores.predicted, label)))
        paths = []
        for name, fig in figures:
            if fig is not None:
                paths.append(save_figure(fig, folder / f"{name}.png"))
                plt.close(fig)
        written[dataset_label(table)] = paths
    return written
