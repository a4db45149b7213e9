"""An ablation report's results for one dataset, as rerun entities beside its frames.

Read from a report directory written by `bodyx-eval ablate` (`run.json` names each
dataset's cached `CellTable`); the `paper` classifier is re-fitted on the cached table
with the run's seed, exactly as the report's figures do, so the recording shows the
same judgement as `figures/<dataset>/extracted-*.png`. Entities (all static):

    evaluation/variance/<attribute>    per-cell observing variance z over the posture grid: a
                                       scalar image (DepthImage, viridis over 0..1, NaN where
                                       the grid has no cell) with a colour bar under it and,
                                       if some grid positions have no cell, `no_cell` over it
    evaluation/correction_mosaic       the mean centre patch of every cell (paper Fig. 4a)
    evaluation/truth                   true body cells by the texture of their part
    evaluation/extracted/<set>         `paper` on each of the paper's attribute sets (a-b-c):
                                       found / false alarm / missed / world, per cell
    evaluation/mixture/<a>-<b>         z of a two-attribute set, coloured by truth, with
                                       the fitted mixture's means, 2σ ellipses and g = 0;
                                       a legend right of the plot and captions under it
    evaluation/summary                 the paper classifier's rows of ablation.csv

Grid layout as in the report's mosaics: the first varying joint runs left to right,
the second top to bottom (the quantizer's grid indices).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import rerun as rr

from bodyx_eval.ablation import PAPER_ATTRIBUTES, PAPER_SETS, subset_label
from bodyx_eval.cells import CellTable
from bodyx_eval.classifiers import make_classifier
from bodyx_eval.classifiers.protocol import score_cells
from bodyx_eval.dataset import Dataset
from bodyx_eval.errors import BodyxError
from bodyx_eval.metrics import texture_of_cells
from bodyx_eval.report.figures import mosaic, mosaic_layout
from bodyx_eval.view.legend import log_legend
from bodyx_eval.view.match import match_entry

ROOT = "evaluation"
SCATTER_SCALE = 100.0  # z in [0, 1] -> 2D view units; y is flipped so larger variance is up
# What the mixture view must show: the unit square, the captions under it, the legend right of it.
MIXTURE_BOUNDS = ((-14.0, 150.0), (-6.0, 122.0))
LEGEND_X, LEGEND_TOP, LEGEND_STEP = 125.0, 4.0, 10.0
VARIANCE_COLORMAP = "viridis"  # as the report's variance figures
VARIANCE_RANGE = (0.0, 1.0)  # z is min-max normalised (the defaults)
COLOUR_BAR_STEPS = 64
# Short names for attributes in view titles, so a title fits a small view.
ABBREVIATIONS = {"disparity": "disp", "luminance": "lum", "match_failure": "fail"}
SUMMARY_METRICS = ("recall_fine", "recall_coarse", "precision", "recall", "iou", "balanced_accuracy")

# One annotation context for every evaluation image: class id -> (label, colour).
NO_CELL, WORLD = 0, 1
TRUTH = {"fine": 2, "coarse": 3, "plain": 4}
FOUND, FALSE_ALARM, MISSED, WORLD_JUDGED_WORLD = 5, 6, 7, 8
NO_VALUE = 9  # drawn over a variance map where the grid has no cell
CLASSES = {
    NO_CELL: ("no cell (too few visits)", (0, 0, 0, 0)),
    WORLD: ("world", (158, 158, 158, 255)),
    TRUTH["fine"]: ("body: fine texture", (31, 119, 180, 255)),
    TRUTH["coarse"]: ("body: coarse texture", (255, 127, 14, 255)),
    TRUTH["plain"]: ("body: plain", (44, 160, 44, 255)),
    FOUND: ("body, found", (26, 152, 80, 255)),
    FALSE_ALARM: ("world judged body", (215, 48, 39, 255)),
    MISSED: ("body missed", (253, 174, 97, 255)),
    WORLD_JUDGED_WORLD: ("world judged world", (224, 224, 224, 255)),
    NO_VALUE: ("no cell (too few visits)", (128, 128, 128, 255)),
}


@dataclass
class Report:
    """What a recording shows of one dataset's evaluation."""

    root: Path
    table: CellTable
    seed: int
    extracted: dict[str, np.ndarray]  # attribute-set label -> (q,) bool, `paper` says body
    summary: str
    scatter_sets: list[tuple[str, str]] = field(default_factory=list)

    @property
    def has_grid(self) -> bool:
        return mosaic_layout(self.table) is not None

    def panels(self) -> list[tuple[str, list[tuple[str, str]]]]:
        """(tab title, [(entity, view name)]) in the order a reader goes through them."""
        panels = []
        if self.has_grid:
            panels.append(("observing variance z", [(variance_entity(a), a) for a in self.table.attributes]))
            panels.append(("correction mosaic", [(f"{ROOT}/correction_mosaic", "mean centre patch per cell"),
                                                 (f"{ROOT}/truth", "true body cells")]))
            panels.append(("extracted cells (paper)", [(f"{ROOT}/truth", "truth")]
                           + [(extracted_entity(label), short_name(label)) for label in self.extracted]))
        if self.scatter_sets:
            panels.append(("mixture", [(mixture_entity(pair), f"z: {pair[0]} vs {pair[1]}") for pair in self.scatter_sets]))
        return panels


def short_name(label: str) -> str:
    """A view title for an attribute-set label: "disparity", "disp+lum", "all four"."""
    attributes = label.split("+")
    if len(attributes) == 1:
        return label
    if tuple(attributes) == tuple(PAPER_ATTRIBUTES):
        return "all four"
    return "+".join(ABBREVIATIONS.get(a, a) for a in attributes)


def variance_entity(attribute: str) -> str:
    return f"{ROOT}/variance/{_part(attribute)}"


def extracted_entity(label: str) -> str:
    return f"{ROOT}/extracted/{_part(label)}"


def mixture_entity(pair: tuple[str, str]) -> str:
    return f"{ROOT}/mixture/{_part(subset_label(pair))}"


def _part(label: str) -> str:
    """An entity-path part for an attribute (set) label: `+` joins become `-`, as in the
    report's figure names, so the path needs no escaping."""
    return rr.escape_entity_path_part(label.replace("+", "-"))


# ------------------------------------------------------------------------------ load
def load_report(root: Path, dataset: Dataset) -> Report:
    """The report's cell table of `dataset`, with `paper`'s judgement on each paper set."""
    root = Path(root)
    if not root.is_dir():
        raise BodyxError(f"{root}: results folder missing (expected a report directory written by `bodyx-eval ablate`)")
    run_file = root / "run.json"
    if not run_file.is_file():
        raise BodyxError(f"{run_file}: missing; {root} is not a finished `bodyx-eval ablate` report")
    try:
        run = json.loads(run_file.read_text(encoding="utf-8"))
        entries = {str(d["name"]): str(d["table"]) for d in run["datasets"]}
        seed = int(run["settings"]["seed"])
    except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError, ValueError) as exc:
        raise BodyxError(f"{run_file}: not a bodyx report record ({type(exc).__name__}: {exc})") from None
    name = match_entry(run_file, run["datasets"], dataset).name   # by identity, not by folder name
    table_file = root / entries[name]
    if not table_file.is_file():
        raise BodyxError(f"{table_file}: missing (the cell table run.json lists for '{name}')")
    table = CellTable.load(table_file)
    extracted = {}
    for subset in PAPER_SETS:
        if set(subset) <= set(table.attributes):
            scores = score_cells("paper", table.subset(subset), table.is_body, table.cell_coords, random_state=seed)
            extracted[subset_label(subset)] = scores.predicted
    pairs = [s for s in PAPER_SETS if len(s) == 2 and set(s) <= set(table.attributes)]
    return Report(
        root=root,
        table=table,
        seed=seed,
        extracted=extracted,
        summary=_summary(root, name, table),
        scatter_sets=[(a, b) for a, b in pairs],
    )


def _summary(root: Path, name: str, table: CellTable) -> str:
    """Markdown: the cells, then `paper`'s rows for the paper's sets from ablation.csv."""
    lines = [f"# {name}: evaluation", "",
             f"{table.q} posture cells kept ({table.excluded_cells} with too few visits dropped), "
             f"{int(table.is_body.sum())} of them body by ground truth; {table.n_frames} frames.", ""]
    csv = root / "ablation.csv"
    if not csv.is_file():
        return "\n".join(lines + [f"(no {csv.name} in {root})"])
    try:
        rows = pd.read_csv(csv, low_memory=False)   # mixed-type columns: one dtype per column, no DtypeWarning
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise BodyxError(f"{csv}: not a readable CSV table ({exc})") from None
    need = {"dataset", "attributes", "classifier"}
    if not need <= set(rows.columns):
        raise BodyxError(f"{csv}: missing column(s) {sorted(need - set(rows.columns))}")
    labels = [subset_label(s) for s in PAPER_SETS]
    mine = rows[(rows["dataset"] == name) & (rows["classifier"] == "paper") & rows["attributes"].isin(labels)]
    metrics = [m for m in SUMMARY_METRICS if m in rows.columns]
    lines += ["`paper` classifier on the paper's attribute sets (from ablation.csv):", "",
              "| attributes | " + " | ".join(metrics) + " |", "|---" * (len(metrics) + 1) + "|"]
    for _, row in mine.iterrows():
        lines.append(f"| {row['attributes']} | " + " | ".join(_fmt(row[m]) for m in metrics) + " |")
    return "\n".join(lines)


def _fmt(value: Any) -> str:
    return "–" if pd.isna(value) else f"{float(value):.2f}"


# ------------------------------------------------------------------------------- log
def log_report(rec: rr.RecordingStream, report: Report) -> int:
    """Log every evaluation entity (static); returns how many entities were logged."""
    table = report.table
    logged = [f"{ROOT}/summary"]
    rec.log(ROOT, rr.AnnotationContext([rr.AnnotationInfo(id=k, label=l, color=c) for k, (l, c) in CLASSES.items()]),
            static=True)
    rec.log(f"{ROOT}/summary", rr.TextDocument(report.summary, media_type=rr.MediaType.MARKDOWN), static=True)
    if report.has_grid:
        z = table.normalized()   # the defaults: failures as 0 px, min-max (the paper's)
        for i, attribute in enumerate(table.attributes):
            log_variance_map(rec, variance_entity(attribute), grid_image(table, z[:, i]))
            logged.append(variance_entity(attribute))
        rec.log(f"{ROOT}/correction_mosaic", rr.Image(mosaic(table)), static=True)
        rec.log(f"{ROOT}/truth", rr.SegmentationImage(grid_image(table, truth_classes(table), fill=NO_CELL)), static=True)
        logged += [f"{ROOT}/correction_mosaic", f"{ROOT}/truth"]
        for label, predicted in report.extracted.items():
            classes = extraction_classes(table.is_body, predicted)
            rec.log(extracted_entity(label), rr.SegmentationImage(grid_image(table, classes, fill=NO_CELL)), static=True)
            logged.append(extracted_entity(label))
    for pair in report.scatter_sets:
        _log_mixture(rec, mixture_entity(pair), table, pair, report.seed)
        logged.append(mixture_entity(pair))
    return len(logged)


def grid_image(table: CellTable, values: np.ndarray, fill: float = np.nan) -> np.ndarray:
    """(rows, columns) array of per-cell values on the quantizer grid; `fill` where no cell."""
    columns, rows = mosaic_layout(table)
    dtype = np.float64 if np.isnan(fill) else np.uint8
    image = np.full((rows, columns), fill, dtype=dtype)
    coords = table.cell_coords
    row = coords[:, 1] if coords.shape[1] > 1 else np.zeros(len(coords), dtype=np.int64)
    image[row, coords[:, 0]] = values
    return image


def truth_classes(table: CellTable) -> np.ndarray:
    texture = texture_of_cells(table.dominant_part, table.parts)
    return np.array([TRUTH.get(t or "plain", TRUTH["plain"]) if body else WORLD
                     for body, t in zip(table.is_body, texture)], dtype=np.uint8)  # fmt: skip


def extraction_classes(is_body: np.ndarray, predicted: np.ndarray) -> np.ndarray:
    classes = np.full(len(is_body), WORLD_JUDGED_WORLD, dtype=np.uint8)
    classes[predicted & is_body] = FOUND
    classes[predicted & ~is_body] = FALSE_ALARM
    classes[~predicted & is_body] = MISSED
    return classes


def log_variance_map(rec: rr.RecordingStream, entity: str, z: np.ndarray) -> None:
    """z as a colormapped scalar image, so hovering a cell reads its value, with a colour bar.

    rerun's scalar image with a colormap and a fixed range is the DepthImage (meter = 1:
    the value is shown as it is). Grid positions without a cell are NaN, which the viewer
    colours like some value (the top of the range, with software GL), so a grey
    `no_cell` mask is drawn over them.
    """
    rec.log(entity, _scalar_image(z), static=True)
    missing = np.isnan(z)
    if missing.any():
        rec.log(f"{entity}/no_cell", rr.SegmentationImage(np.where(missing, NO_VALUE, NO_CELL).astype(np.uint8),
                                                          opacity=1.0, draw_order=5.0), static=True)  # fmt: skip
    _log_colour_bar(rec, entity, *z.shape)


def _log_colour_bar(rec: rr.RecordingStream, entity: str, rows: int, columns: int) -> None:
    """The colormap over the value range as a strip under the map, with its end values."""
    bar = np.linspace(*VARIANCE_RANGE, COLOUR_BAR_STEPS, dtype=np.float32)[np.newaxis, :]
    top = rows + 0.4
    scale = [columns / COLOUR_BAR_STEPS, 0.6, 1.0]  # the strip as wide as the map
    rec.log(f"{entity}/colour_bar", rr.Transform3D(translation=[0.0, top, 0.0], scale=scale), static=True)
    rec.log(f"{entity}/colour_bar", _scalar_image(bar), static=True)
    ticks = [(0.0, top + 1.2), (columns / 2, top + 1.2), (float(columns), top + 1.2)]
    lo, hi = VARIANCE_RANGE
    rec.log(f"{entity}/colour_bar_ticks", rr.Points2D(ticks, labels=[f"{lo:g}", "z", f"{hi:g}"], colors=[(60, 60, 60)],
                                                    radii=rr.Radius.ui_points(0.1), show_labels=True), static=True)


def _scalar_image(values: np.ndarray) -> rr.DepthImage:
    return rr.DepthImage(values.astype(np.float32), meter=1.0, colormap=VARIANCE_COLORMAP, depth_range=VARIANCE_RANGE)


def _log_mixture(rec: rr.RecordingStream, entity: str, table: CellTable, pair: tuple[str, str], seed: int) -> None:
    """The scatter, the fitted mixture and g = 0, with the names in a legend beside the plot:
    labels drawn on the data covered each other (a mean sits at its ellipse's centre)."""
    z = table.subset(list(pair))
    truth = truth_classes(table)
    rec.log(entity, rr.Points2D(_to_view(z), class_ids=truth, radii=1.2), static=True)
    legend = [CLASSES[k] for k in sorted(set(truth.tolist()))]
    classifier = make_classifier("paper", random_state=seed).fit(z)
    if getattr(classifier, "degenerate_", None) is None:  # else no mixture was fitted: the points say it all
        legend += _log_fit(rec, entity, classifier)
    frame = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]], dtype=np.float64)
    rec.log(f"{entity}/axes", rr.LineStrips2D([_to_view(frame)], colors=[(60, 60, 60)]), static=True)
    _log_captions(rec, f"{entity}/captions", pair)
    log_legend(rec, f"{entity}/legend", legend, x=LEGEND_X, top=LEGEND_TOP, step=LEGEND_STEP, swatch_px=7.0)


def _log_fit(rec: rr.RecordingStream, entity: str, classifier: Any) -> list[tuple[str, tuple[int, ...]]]:
    """The two components (mean and 2σ ellipse) and the boundary; returns their legend entries.
    Each keeps its label for hovering, but does not draw it."""
    components = (classifier.body_component_, classifier.world_component_)
    names = ["body component: mean, 2σ", "world component: mean, 2σ"]
    colours = [(26, 152, 80, 255), (90, 90, 90, 255)]
    mixture = classifier.mixture_
    ellipses = [_to_view(_ellipse(mixture.means_[k], mixture.covariances_[k])) for k in components]
    rec.log(f"{entity}/components", rr.LineStrips2D(ellipses, colors=colours, labels=names, show_labels=False),
            static=True)
    rec.log(f"{entity}/means", rr.Points2D(_to_view(mixture.means_[list(components)]), radii=3.0, colors=colours,
                                           labels=names, show_labels=False), static=True)  # fmt: skip
    legend = list(zip(names, colours))
    boundary = _zero_line(classifier.coef_, classifier.intercept_)
    if boundary is not None:
        label, colour = "g = 0 (paper's boundary)", (215, 48, 39, 255)
        rec.log(f"{entity}/boundary", rr.LineStrips2D([_to_view(boundary)], colors=[colour], labels=[label],
                                                      show_labels=False), static=True)  # fmt: skip
        legend.append((label, colour))
    return legend


def _log_captions(rec: rr.RecordingStream, entity: str, pair: tuple[str, str]) -> None:
    """Tick values at the square's corners and what the axes are, all outside the square."""
    s = SCATTER_SCALE
    anchors = [(0.0, s + 5.0), (s, s + 5.0), (-6.0, 0.0), (-6.0, s), (s / 2, s + 12.0)]
    labels = ["0", "1", "1", "0", f"x: z of {pair[0]}, y: z of {pair[1]} (larger is up)"]
    rec.log(entity, rr.Points2D(anchors, labels=labels, radii=rr.Radius.ui_points(0.1), colors=[(60, 60, 60)],
                                show_labels=True), static=True)  # fmt: skip


def _to_view(z: np.ndarray) -> np.ndarray:
    z = np.asarray(z, dtype=np.float64).reshape(-1, 2)
    return np.column_stack([z[:, 0] * SCATTER_SCALE, (1.0 - z[:, 1]) * SCATTER_SCALE])


def _ellipse(mean: np.ndarray, covariance: np.ndarray, sigmas: float = 2.0, n: int = 64) -> np.ndarray:
    values, vectors = np.linalg.eigh(covariance)
    angle = np.linspace(0, 2 * np.pi, n)
    circle = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    return mean + sigmas * (circle * np.sqrt(np.maximum(values, 0))) @ vectors.T


def _zero_line(coef: np.ndarray, intercept: float) -> np.ndarray | None:
    """The segment of coef·z + intercept = 0 inside the unit square, if it crosses it."""
    a, b = coef
    points = []
    for x in (0.0, 1.0):
        if abs(b) > 1e-12 and 0.0 <= (y := -(intercept + a * x) / b) <= 1.0:
            points.append((x, y))
    for y in (0.0, 1.0):
        if abs(a) > 1e-12 and 0.0 <= (x := -(intercept + b * y) / a) <= 1.0:
            points.append((x, y))
    unique = np.unique(np.round(np.array(points), 12), axis=0) if points else np.zeros((0, 2))
    return unique[:2] if len(unique) >= 2 else None
