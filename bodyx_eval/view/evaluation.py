"""An ablation report's results for one dataset, as rerun entities beside its frames.

Read from a report directory written by `bodyx-eval ablate` (`run.json` names each
dataset's cached `CellTable`); the `paper` classifier is re-fitted on the cached table
with the run's seed, exactly as the report's figures do, so the recording shows the
same judgement as `figures/<dataset>/extracted-*.png`. Entities (all static):

    evaluation/variance/<attribute>    per-cell observing variance z over the posture grid: a
                                       scalar image (DepthImage, viridis over 0..1, NaN where
                                       the grid has no cell) with a colour bar under it and,
                                       if some grid positions have no cell, `no_cell` over it;
                                       `captions`: the failure policy and normalization above
                                       it, the joints' ranges along its axes
    evaluation/correction_mosaic       the mean centre patch of every cell (paper Fig. 4a)
    evaluation/truth                   true body cells, each in its dominant part's colour
                                       (the masks' colour of that part: view.legend)
    evaluation/extracted/<set>         `paper` on each of the paper's attribute sets (a-b-c):
                                       found / false alarm / missed / world, per cell
    evaluation/legend/truth            the true body cells' colours, named
    evaluation/legend/extracted        the extracted cells' colours, named, and what `paper`
                                       was run on (failure policy, normalization, model)
    evaluation/mixture/<a>-<b>         z of a two-attribute set, coloured by truth, with
                                       the fitted mixture's means, 2σ ellipses and g = 0;
                                       a legend right of the plot and captions under it
    evaluation/summary                 `paper`'s rows of ablation.csv under the primary
                                       normalization: the primary measurement model first
                                       (`bm-raw`), then the other models, each row labelled
    evaluation/summary_normalizations  the same under the run's other normalizations

Grid layout as in the report's mosaics: the first varying joint runs left to right,
the second top to bottom (the quantizer's grid indices).
"""
from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import rerun as rr

from bodyx_eval import colours
from bodyx_eval.ablation import PAPER_ATTRIBUTES, PAPER_SETS, subset_label
from bodyx_eval.cells import CellTable
from bodyx_eval.classifiers import make_classifier
from bodyx_eval.classifiers.protocol import score_cells
from bodyx_eval.dataset import Dataset
from bodyx_eval.errors import BodyxError
from bodyx_eval.report.claims import MODELS, PRIMARY_MODEL, Model
from bodyx_eval.report.figures import mosaic, mosaic_layout
from bodyx_eval.view import legend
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
COLOUR_BAR_TICKS = 1.6  # the colour bar's tick labels' anchors, in cells below the map
# Short names for attributes in view titles, so a title fits a small view.
ABBREVIATIONS = {"disparity": "disp", "luminance": "lum", "match_failure": "fail"}
SUMMARY_METRICS = {"recall_fine": "fine recall", "recall_coarse": "coarse recall", "precision": "precision",
                   "recall": "recall", "iou": "IoU", "balanced_accuracy": "bal. acc."}
CLASSIFIER = "paper"
# What the maps, the extracted cells and the scatters show: z under the report figures'
# failure policy and normalization (CellTable.normalized's defaults, the paper's).
FAILURE_POLICY, NORMALIZATION = "zero", "minmax"
POLICY_TEXT = {"zero": "a failed match = 0 px", "exclude": "failed matches left out",
               "random": "a failed match as a uniform value"}

# One annotation context for every evaluation image: class id -> (label, colour).
NO_CELL, WORLD = 0, 1
FOUND, FALSE_ALARM, MISSED, WORLD_JUDGED_WORLD = 5, 6, 7, 8
NO_VALUE = 9  # drawn over a variance map where the grid has no cell
TRUTH_BASE = 16  # a true body cell whose dominant part has mask value k is class TRUTH_BASE + k
CLASSES = {
    NO_CELL: ("no cell (too few visits)", (0, 0, 0, 0)),
    WORLD: ("world", (158, 158, 158, 255)),
    FOUND: ("body, found", (*colours.FOUND, 255)),
    FALSE_ALARM: ("world judged body", (*colours.FALSE_ALARM, 255)),
    MISSED: ("body missed", (*colours.MISSED, 255)),
    WORLD_JUDGED_WORLD: ("world judged world", (224, 224, 224, 255)),
    NO_VALUE: ("no cell (too few visits)", (128, 128, 128, 255)),
}
JUDGEMENT = (FOUND, FALSE_ALARM, MISSED, WORLD_JUDGED_WORLD)

# Legends (one unit per row) and captions (in grid cells) of the evaluation views.
LEGEND = f"{ROOT}/legend"
TRUTH_LEGEND, EXTRACTED_LEGEND = f"{LEGEND}/truth", f"{LEGEND}/extracted"
# The judgement column's x (the truth column is at 0): a legend view is as tall as its
# rows, so this many rows apart leaves room for the longest name between the columns.
LEGEND_COLUMN, LEGEND_HALF_WIDTH = 5.0, 2.5
CAPTION_LINE = 0.8  # legend rows between two caption lines
SUMMARY, SUMMARY_NORMALIZATIONS = f"{ROOT}/summary", f"{ROOT}/summary_normalizations"


@dataclass
class Report:
    """What a recording shows of one dataset's evaluation."""

    root: Path
    table: CellTable
    seed: int
    extracted: dict[str, np.ndarray]  # attribute-set label -> (q,) bool, `paper` says body
    summary: str
    scatter_sets: list[tuple[str, str]] = field(default_factory=list)
    joint_names: tuple[str, ...] = ()  # the dataset's, for the maps' axis captions
    other_normalizations: str | None = None  # the summary under the run's other normalizations

    @property
    def has_grid(self) -> bool:
        return mosaic_layout(self.table) is not None

    def panels(self) -> list[tuple[str, list[tuple[str, str]]]]:
        """(tab title, [(entity, view name)]) in the order a reader goes through them."""
        panels = []
        if self.has_grid:
            panels.append(("observing variance z",
                           [(variance_entity(a), variance_title(a)) for a in self.table.attributes]))
            panels.append(("correction mosaic", [(f"{ROOT}/correction_mosaic", "mean centre patch per cell"),
                                                 (f"{ROOT}/truth", "true body cells"),
                                                 (TRUTH_LEGEND, "true body cells: colours")]))
            panels.append(("extracted cells (paper)", [(f"{ROOT}/truth", "truth")]
                           + [(extracted_entity(label), short_name(label)) for label in self.extracted]
                           + [(LEGEND, "colours")]))
        if self.scatter_sets:
            panels.append(("mixture", [(mixture_entity(pair), f"z: {pair[0]} vs {pair[1]}") for pair in self.scatter_sets]))
        return panels

    def documents(self) -> list[tuple[str, str]]:
        """(entity, tab title) of the text documents, after the panels."""
        docs = [(SUMMARY, "summary")]
        if self.other_normalizations is not None:
            docs.append((SUMMARY_NORMALIZATIONS, "summary: other normalizations"))
        return docs

    def view_bounds(self, entity: str) -> tuple[tuple[float, float], tuple[float, float]] | None:
        """(x range, y range) a view of `entity` shows, where the content alone would not
        frame it (captions drawn below their anchors, legends); None: fit the content."""
        if entity.startswith(f"{ROOT}/mixture/"):
            return MIXTURE_BOUNDS
        if entity == LEGEND:
            return legend_bounds(self.table, judgement=True)
        if entity == TRUTH_LEGEND:
            return legend_bounds(self.table, judgement=False)
        if entity.startswith(f"{ROOT}/variance/") and self.has_grid:
            columns, rows = mosaic_layout(self.table)
            step = caption_step(rows)
            return (-0.5, columns + 0.5), (-2.6 * step, rows + COLOUR_BAR_TICKS + 2.4 * step)
        return None


def caption_step(rows: int) -> float:
    """Grid cells between two caption lines: a line of text is a fixed number of pixels,
    and a view fits the whole map, so the step grows with the map's rows."""
    return max(1.0, 0.12 * rows)


def measurement(attribute: str) -> Model | None:
    """The measurement model (bodyx_eval.report.claims) an attribute's map shows, if any."""
    return next((m for m in MODELS if m.disparity == attribute and m.policy in (None, FAILURE_POLICY)), None)


def variance_title(attribute: str) -> str:
    """A variance map's view title: the attribute, and the measurement model it stands for."""
    model = measurement(attribute)
    if model is None:
        return attribute
    return f"{attribute} ({model.key}{', primary' if model.key == PRIMARY_MODEL else ''})"


def variance_caption(attribute: str, table: CellTable) -> str:
    """The failure policy and the normalization a map shows."""
    if attribute in table.failing:
        policy = f"{FAILURE_POLICY} ({POLICY_TEXT.get(FAILURE_POLICY, FAILURE_POLICY)})"
    else:
        policy = "none (never fails)"
    return f"failure policy: {policy} · normalization: {NORMALIZATION}"


def grid_captions(table: CellTable, joint_names: Sequence[str]) -> list[str]:
    """What the grid's axes span (joints, ranges, cells), from the table's quantizer."""
    config = table.quantizer
    joints = [int(j) for j in config.get("varying_joints", [])[:2]]
    if config.get("lower") is None or not config.get("grid_shape"):
        return []
    names = [joint_names[j] if j < len(joint_names) else f"joint {j}" for j in joints]
    return [legend.axis_caption(names[a], float(config["lower"][a]), float(config["upper"][a]),
                                int(config["grid_shape"][a]), a) for a in range(len(joints))]  # fmt: skip


def grid_layout(table: CellTable, joint_names: Sequence[str]) -> str:
    """"→ head_pan, ↓ head_tilt": the joints along the grid's columns and rows."""
    joints = [int(j) for j in table.quantizer.get("varying_joints", [])[:2]]
    names = [joint_names[j] if j < len(joint_names) else f"joint {j}" for j in joints]
    return ", ".join(f"{'→↓'[a]} {n}" for a, n in enumerate(names))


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
        policies = [str(x) for x in run["settings"].get("failure_policies") or [FAILURE_POLICY]]
        normalizations = [str(x) for x in run["settings"].get("normalizations") or [NORMALIZATION]]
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
    summary, others = _summaries(root, name, table, policies, normalizations)
    return Report(
        root=root,
        table=table,
        seed=seed,
        extracted=extracted,
        summary=summary,
        scatter_sets=[(a, b) for a, b in pairs],
        joint_names=tuple(dataset.joint_names),
        other_normalizations=others,
    )


def _summaries(root: Path, name: str, table: CellTable, policies: Sequence[str],
               normalizations: Sequence[str]) -> tuple[str, str | None]:
    """Markdown from ablation.csv: `paper` on the paper's sets under the primary
    normalization (the primary measurement model's rows first, then the other models'),
    and, if the run has others, the same under each other normalization. Every row names
    its model (bodyx_eval.report.claims.MODELS: the disparity attribute and the failure
    policy it is read under); luminance alone is the same under every model and is shown
    once, with the primary, as in the README's table."""
    head = [f"# {name}: evaluation", "",
            f"{table.q} posture cells kept ({table.excluded_cells} with too few visits dropped), "
            f"{int(table.is_body.sum())} of them body by ground truth; {table.n_frames} frames.", ""]
    csv = root / "ablation.csv"
    if not csv.is_file():
        return "\n".join(head + [f"(no {csv.name} in {root})"]), None
    try:
        rows = pd.read_csv(csv, low_memory=False)   # mixed-type columns: one dtype per column, no DtypeWarning
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise BodyxError(f"{csv}: not a readable CSV table ({exc})") from None
    need = {"dataset", "attributes", "classifier", "failure_policy", "normalization"}
    if not need <= set(rows.columns):
        raise BodyxError(f"{csv}: missing column(s) {sorted(need - set(rows.columns))}")
    mine = rows[(rows["dataset"] == name) & (rows["classifier"] == CLASSIFIER)]
    metrics = [m for m in SUMMARY_METRICS if m in rows.columns]

    def table_of(normalization: str) -> list[str]:
        lines = ["| model | failure policy | attributes | " + " | ".join(SUMMARY_METRICS[m] for m in metrics) + " |",
                 "|---" * (len(metrics) + 3) + "|"]
        for model in MODELS:
            policy = model.policy or policies[0]
            for subset in PAPER_SETS:
                if model.key != PRIMARY_MODEL and "disparity" not in subset:
                    continue
                label = subset_label(model.attributes(subset))
                found = mine[(mine["attributes"] == label) & (mine["failure_policy"] == policy)
                             & (mine["normalization"] == normalization)]
                if found.empty:
                    continue
                row = found.iloc[0]
                key = f"**`{model.key}` (primary)**" if model.key == PRIMARY_MODEL else f"`{model.key}`"
                shown = policy if model.policy else "none (never fails)"
                lines.append(f"| {key} | {shown} | {label} | " + " | ".join(_fmt(row[m]) for m in metrics) + " |")
        return lines if len(lines) > 2 else ["(no rows of classifier `paper` on the paper's sets)"]

    primary = normalizations[0]
    models = "; ".join(f"`{m.key}`: {m.text}" for m in MODELS)
    intro = [f"Classifier `{CLASSIFIER}` on the paper's attribute sets (ablation.csv), normalization "
             f"`{primary}` (the run's primary). The primary measurement model is `{PRIMARY_MODEL}` (README, "
             f"\"One measurement model\"); the others are sensitivity rows. A model is the attribute that stands "
             f"for disparity and the failure policy it is read under: {models}.", ""]
    summary = "\n".join(head + intro + table_of(primary))
    if len(normalizations) < 2:
        return summary, None
    others = [f"# {name}: the other normalizations", "",
              f"The rows of the summary tab under the run's other normalizations (the primary is `{primary}`)."]
    for normalization in normalizations[1:]:
        others += ["", f"## normalization `{normalization}`", "", *table_of(normalization)]
    return summary, "\n".join(others)


def _fmt(value: Any) -> str:
    return "–" if pd.isna(value) else f"{float(value):.2f}"


# ------------------------------------------------------------------------------- log
def log_report(rec: rr.RecordingStream, report: Report) -> int:
    """Log every evaluation entity (static); returns how many entities were logged."""
    table = report.table
    classes = annotation_classes(table)
    rec.log(ROOT, rr.AnnotationContext([rr.AnnotationInfo(id=k, label=l, color=c) for k, (l, c) in classes.items()]),
            static=True)
    logged = []
    texts = {SUMMARY: report.summary, SUMMARY_NORMALIZATIONS: report.other_normalizations}
    for entity, _ in report.documents():
        rec.log(entity, rr.TextDocument(texts[entity], media_type=rr.MediaType.MARKDOWN), static=True)
        logged.append(entity)
    if report.has_grid:
        z = table.normalized(FAILURE_POLICY, NORMALIZATION)
        axes = grid_captions(table, report.joint_names)
        for i, attribute in enumerate(table.attributes):
            log_variance_map(rec, variance_entity(attribute), grid_image(table, z[:, i]),
                             caption=variance_caption(attribute, table), axes=axes)
            logged.append(variance_entity(attribute))
        log_legends(rec, table, classes, report.joint_names)
        logged += [TRUTH_LEGEND, EXTRACTED_LEGEND]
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
    """WORLD, or TRUTH_BASE + the dominant part's mask value, per cell."""
    part = np.asarray(table.dominant_part, dtype=np.int64)
    return np.where(table.is_body, TRUTH_BASE + part, WORLD).astype(np.uint8)


def annotation_classes(table: CellTable) -> dict[int, tuple[str, tuple[int, ...]]]:
    """CLASSES and a class per robot part: "body: <part>" in the part's colour everywhere."""
    parts = {int(k): v for k, v in table.parts.items()}
    labels = sorted(set(parts) | {int(p) for p in np.asarray(table.dominant_part)[table.is_body]})
    truth = {TRUTH_BASE + k: (f"body: {legend.part_label(k, parts)}", legend.part_colour(k)) for k in labels}
    return {**CLASSES, **truth}


def legend_entries(table: CellTable, classes: Mapping[int, tuple[str, tuple[int, ...]]],
                   judgement: bool) -> list[tuple[str, tuple[int, ...]]]:
    ids = JUDGEMENT if judgement else (WORLD, *sorted(k for k in classes if k >= TRUTH_BASE))
    return [classes[k] for k in ids]


def legend_bounds(table: CellTable, judgement: bool) -> tuple[tuple[float, float], tuple[float, float]]:
    """The truth column (and, with `judgement`, the judgement column and the caption)."""
    rows = len(legend_entries(table, annotation_classes(table), False))
    if judgement:
        rows = max(rows, len(JUDGEMENT))
        return ((-LEGEND_HALF_WIDTH, LEGEND_COLUMN + LEGEND_HALF_WIDTH),
                (-1.6, rows + 0.5 + CAPTION_LINE * (1 + len(_judgement_caption(table, ()))) + 0.3))
    return (-LEGEND_HALF_WIDTH, LEGEND_HALF_WIDTH), (-1.6, rows + 0.5 + CAPTION_LINE + 0.3)


def _judgement_caption(table: CellTable, joint_names: Sequence[str]) -> list[str]:
    """What `paper` was run on and where the cells lie, under the two legend columns."""
    disparity = measurement("disparity")
    return [f"`{CLASSIFIER}` on z: failure policy {FAILURE_POLICY}, normalization {NORMALIZATION}",
            f"disparity = {disparity.key if disparity else 'disparity'} (filtered SGBM), as in the report's figures",
            "cells laid out as on the variance maps: " + grid_layout(table, joint_names)]


def log_legends(rec: rr.RecordingStream, table: CellTable, classes: Mapping[int, tuple[str, tuple[int, ...]]],
                joint_names: Sequence[str] = ()) -> None:
    """The truth colours (with a note on empty grid places) and, beside them, the judgement
    colours with what `paper` was run on."""
    truth = legend_entries(table, classes, judgement=False)
    judged = legend_entries(table, classes, judgement=True)
    rows = max(len(truth), len(judged))
    log_legend(rec, TRUTH_LEGEND, truth, x=0.0, top=0.0, step=1.0)
    legend.log_captions(rec, f"{TRUTH_LEGEND}/title", [(0.0, -1.1), (0.0, rows + 0.5)],
                        ["true body cells", "empty: no cell (too few visits)"])
    log_legend(rec, EXTRACTED_LEGEND, judged, x=LEGEND_COLUMN, top=0.0, step=1.0)
    lines = _judgement_caption(table, joint_names)
    below = [(LEGEND_COLUMN / 2, rows + 0.5 + CAPTION_LINE * (i + 1)) for i in range(len(lines))]
    legend.log_captions(rec, f"{EXTRACTED_LEGEND}/title", [(LEGEND_COLUMN, -1.1)] + below,
                        [f"`{CLASSIFIER}` judges", *lines])


def extraction_classes(is_body: np.ndarray, predicted: np.ndarray) -> np.ndarray:
    classes = np.full(len(is_body), WORLD_JUDGED_WORLD, dtype=np.uint8)
    classes[predicted & is_body] = FOUND
    classes[predicted & ~is_body] = FALSE_ALARM
    classes[~predicted & is_body] = MISSED
    return classes


def log_variance_map(rec: rr.RecordingStream, entity: str, z: np.ndarray, caption: str | None = None,
                     axes: Sequence[str] = ()) -> None:
    """z as a colormapped scalar image, so hovering a cell reads its value, with a colour bar;
    `caption` (what it shows) above it, and `axes` (what the grid's columns and rows span:
    `grid_captions`) below the colour bar and above the map.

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
    rows, columns = z.shape
    step = caption_step(rows)
    anchors, lines = [], []
    if caption is not None:
        anchors.append((columns / 2, -2.4 * step))
        lines.append(caption)
    if len(axes) > 1:   # the second joint runs down the rows: said above the map, as the posture view does
        anchors.append((columns / 2, -1.3 * step))
        lines.append(axes[1])
    if axes:
        anchors.append((columns / 2, rows + COLOUR_BAR_TICKS + 0.9 * step))
        lines.append(axes[0])
    if lines:
        legend.log_captions(rec, f"{entity}/captions", anchors, lines)


def _log_colour_bar(rec: rr.RecordingStream, entity: str, rows: int, columns: int) -> None:
    """The colormap over the value range as a strip under the map, with its end values."""
    bar = np.linspace(*VARIANCE_RANGE, COLOUR_BAR_STEPS, dtype=np.float32)[np.newaxis, :]
    top = rows + 0.4
    scale = [columns / COLOUR_BAR_STEPS, 0.6, 1.0]  # the strip as wide as the map
    rec.log(f"{entity}/colour_bar", rr.Transform3D(translation=[0.0, top, 0.0], scale=scale), static=True)
    rec.log(f"{entity}/colour_bar", _scalar_image(bar), static=True)
    ticks = [(0.0, rows + COLOUR_BAR_TICKS), (columns / 2, rows + COLOUR_BAR_TICKS),
             (float(columns), rows + COLOUR_BAR_TICKS)]
    lo, hi = VARIANCE_RANGE
    rec.log(f"{entity}/colour_bar_ticks", rr.Points2D(ticks, labels=[f"{lo:g}", "z", f"{hi:g}"], colors=[(60, 60, 60)],
                                                    radii=rr.Radius.ui_points(0.1), show_labels=True), static=True)


def _scalar_image(values: np.ndarray) -> rr.DepthImage:
    return rr.DepthImage(values.astype(np.float32), meter=1.0, colormap=VARIANCE_COLORMAP, depth_range=VARIANCE_RANGE)


def _log_mixture(rec: rr.RecordingStream, entity: str, table: CellTable, pair: tuple[str, str], seed: int) -> None:
    """The scatter, the fitted mixture and g = 0, with the names in a legend beside the plot:
    labels drawn on the data covered each other (a mean sits at its ellipse's centre)."""
    z = table.subset(list(pair), FAILURE_POLICY, NORMALIZATION)
    truth = truth_classes(table)
    rec.log(entity, rr.Points2D(_to_view(z), class_ids=truth, radii=1.2, show_labels=False), static=True)
    classes = annotation_classes(table)
    entries = [classes[k] for k in sorted(set(truth.tolist()))]
    classifier = make_classifier("paper", random_state=seed).fit(z)
    if getattr(classifier, "degenerate_", None) is None:  # else no mixture was fitted: the points say it all
        entries += _log_fit(rec, entity, classifier)
    frame = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]], dtype=np.float64)
    rec.log(f"{entity}/axes", rr.LineStrips2D([_to_view(frame)], colors=[(60, 60, 60)]), static=True)
    _log_captions(rec, f"{entity}/captions", pair)
    log_legend(rec, f"{entity}/legend", entries, x=LEGEND_X, top=LEGEND_TOP, step=LEGEND_STEP, swatch_px=7.0)


def _log_fit(rec: rr.RecordingStream, entity: str, classifier: Any) -> list[tuple[str, tuple[int, ...]]]:
    """The two components (mean and 2σ ellipse) and the boundary; returns their legend entries.
    Each keeps its label for hovering, but does not draw it."""
    components = (classifier.body_component_, classifier.world_component_)
    names = ["body component: mean, 2σ", "world component: mean, 2σ"]
    colours = [(20, 20, 20, 255), (120, 120, 120, 255)]  # black and grey: no part's colour
    mixture = classifier.mixture_
    ellipses = [_to_view(_ellipse(mixture.means_[k], mixture.covariances_[k])) for k in components]
    rec.log(f"{entity}/components", rr.LineStrips2D(ellipses, colors=colours, labels=names, show_labels=False),
            static=True)
    rec.log(f"{entity}/means", rr.Points2D(_to_view(mixture.means_[list(components)]), radii=3.0, colors=colours,
                                           labels=names, show_labels=False), static=True)  # fmt: skip
    legend = list(zip(names, colours))
    boundary = _zero_line(classifier.coef_, classifier.intercept_)
    if boundary is not None:
        label, colour = "g = 0 (paper's boundary)", (245, 130, 48, 255)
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
