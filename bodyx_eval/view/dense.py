"""A dense report (`bodyx-eval dense`) in the recording: the body image, frame by frame.

For the viewed dataset, the report's shown decisions (`paper` on the paper's four
attributes, the first failure policy, pooled: bodyx_eval.dense.evaluate.shown_decisions,
the same as the report's figures) give each posture cell a predicted body mask, and
every frame shows its cell's:

    world/left_camera/predicted_body  SegmentationImage per frame, 1 = predicted body,
                                      over the left image (same pinhole space)
    world/left_camera/agreement       SegmentationImage per frame against left_mask:
                                      found (TP), false alarm (FP), missed (FN)
    dense/mosaic                      Image, static: every cell's body image on the
                                      posture grid (bodyx_eval.dense.masks.mosaic)
    dense/mosaic/current              Boxes2D per frame: the current posture's cell on it
    dense/body3d/...                  Points3D, static: the fused 3-D body (predicted and
                                      from the true masks) beside the URDF's surface
    dense/legend/...                  the agreement colours, named
    dense/note                        TextDocument, static, only when no posture cell has
                                      a patch judged body: why the tab shows no body

Frames whose posture cell the table dropped (too few visits) get no prediction: their
masks are cleared. The frame index is the dataset-wide one of bodyx_eval.view.frames.
The report's entry is the viewed dataset's by identity (bodyx_eval.view.match). The
tables live in the report's git-ignored `cache/`: a report without them (a fresh clone)
raises `DenseDataMissing`, and the recording leaves the tab out (bodyx_eval.view.recording).
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rerun as rr

from bodyx_eval.cells import PostureCells
from bodyx_eval.colours import FALSE_ALARM, FOUND, MISSED
from bodyx_eval.dataset import Dataset
from bodyx_eval.dense.body3d import Body3D
from bodyx_eval.dense.evaluate import DenseSettings, shown_decisions
from bodyx_eval.dense.masks import cell_masks, mosaic
from bodyx_eval.dense.table import DenseTable
from bodyx_eval.errors import BodyxError
from bodyx_eval.view import legend
from bodyx_eval.view.match import Match, match_entry

LEFT = "world/left_camera"
PREDICTED, AGREEMENT = f"{LEFT}/predicted_body", f"{LEFT}/agreement"
ROOT = "dense"
MOSAIC, CURRENT, BODY, LEGEND = f"{ROOT}/mosaic", f"{ROOT}/mosaic/current", f"{ROOT}/body3d", f"{ROOT}/legend"
NOTE = f"{ROOT}/note"
RECORD = "dense.json"
MOSAIC_SCALE = 4
# Agreement classes: the report's frame figure's colours (bodyx_eval.dense.report.AGREEMENT).
TN, TP, FP, FN = 0, 1, 2, 3
AGREEMENT_CLASSES = [(TN, "world, called world", (30, 30, 30, 255)), (TP, "found (TP)", (*FOUND, 255)),
                     (FP, "false alarm (FP)", (*FALSE_ALARM, 255)), (FN, "missed (FN)", (*MISSED, 255))]
PREDICTED_COLOUR = (0, 130, 200, 150)   # the predicted body, translucent over the image
CLOUD_COLOURS = {"predicted": (31, 119, 180), "truth-mask": (255, 127, 14)}
SURFACE_COLOUR = (170, 170, 170)
# The 3-D view's title names every colour in it: a 3-D view has no legend.
BODY_TITLE = "fused 3-D body: predicted (blue), from the true masks (orange), URDF surface (grey)"


class DenseDataMissing(BodyxError):
    """The dense report lists the viewed dataset but its table is not on disk."""


def find_record(results: Path) -> Path | None:
    """The dense report's record in `results` itself or in its `dense/` subdirectory."""
    for candidate in (results / RECORD, results / "dense" / RECORD):
        if candidate.is_file():
            return candidate
    return None


@dataclass
class DenseView:
    """What the recording shows of one dataset's dense report, loaded and checked."""

    record: Path
    table: DenseTable
    masks: np.ndarray             # (cells, H, W) bool, predicted body per kept posture cell
    frame_cell: np.ndarray        # (frames,) index into `masks` per dataset frame, -1 if dropped
    canvas: np.ndarray | None     # the mosaic
    origins: np.ndarray | None    # each cell's top-left on it
    body: Body3D | None
    match: Match | None = None    # the report's entry for the viewed dataset
    judged_on: tuple[str, ...] = ()   # the attribute subset the shown decisions are made on

    @property
    def note(self) -> str | None:
        """Why no body is shown, when no kept posture cell has a patch judged body."""
        return None if self.masks.any() else _no_body(self.table, self.judged_on)

    @property
    def cell_size(self) -> tuple[int, int]:
        grid = self.table.patch_grid
        return -(-grid.width // MOSAIC_SCALE), -(-grid.height // MOSAIC_SCALE)


def load_dense_view(record: Path, dataset: Dataset) -> DenseView:
    """The dense report's table of `dataset` (its entry by identity) and its shown
    decisions; one line if the report has no entry for it, `DenseDataMissing` if the
    entry's table is not on disk."""
    try:
        data = json.loads(record.read_text(encoding="utf-8"))
        settings = DenseSettings.from_record(data["settings"])
        entries = [dict(d, name=str(d["name"])) for d in data["datasets"]]
    except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError, ValueError) as exc:
        raise BodyxError(f"{record}: not a bodyx dense report record ({type(exc).__name__}: {exc})") from None
    match = match_entry(record, entries, dataset)
    entry = match.entry
    table_file = record.parent / str(entry["table"])
    if not table_file.is_file():
        raise DenseDataMissing(f"{table_file} is missing (the report's git-ignored cache); run the `bodyx-eval "
                               f"dense` that wrote {record} again, with the same --out, to add it")
    table = DenseTable.load(table_file)
    if table.params.get("episodes") is not None:
        raise BodyxError(f"{table_file}: built on episodes {table.params['episodes']} only; the viewer places "
                         f"a table's frames by their index over the whole dataset")
    decisions = shown_decisions(table, settings)
    cells = PostureCells.learn(dataset, table.quantizer, None, table.params.get("max_frames"))
    index = {int(c): i for i, c in enumerate(table.posture_ids)}
    frame_cell = np.array([index.get(int(c), -1) for c in cells.ids[cells.frame_cell]], dtype=np.int64)
    made = mosaic(table, decisions, MOSAIC_SCALE)
    body_file = entry.get("body3d")
    body = Body3D.load(record.parent / str(body_file)) if body_file and (record.parent / str(body_file)).is_file() \
        else None
    masks = cell_masks(table, decisions)
    return DenseView(record, table, masks, frame_cell, None if made is None else made[0],
                     None if made is None else made[1], body, match, tuple(settings.subsets[-1]))


def _no_body(table: DenseTable, judged_on: tuple[str, ...]) -> str:
    """Markdown for a tab with nothing predicted: what the table kept and what judged it."""
    subset = " + ".join(judged_on) or "the report's attributes"
    return "\n".join([
        "# No predicted body to show", "",
        f"The dense table keeps {table.n_cells} posture cell(s) ({table.excluded_cells} dropped with fewer than "
        f"{table.params.get('min_visits', '?')} visits) of {table.n_frames} frames, and the `paper` classifier on "
        f"{subset} judged none of their {table.q} (cell, patch) keys body: too few cells to separate the body "
        f"from the world.", "",
        "A dataset with more frames per posture cell (more frames, or fewer cells) gives it more to go on."])


def log_static(rec: rr.RecordingStream, view: DenseView) -> int:
    """Classes, formats, the mosaic, the 3-D body and the legend; returns the entities logged."""
    grid = view.table.patch_grid
    fmt = rr.components.ImageFormat(width=grid.width, height=grid.height, channel_datatype="U8")
    rec.log(PREDICTED, rr.SegmentationImage.from_fields(format=fmt, opacity=0.6, draw_order=5.0), static=True)
    rec.log(AGREEMENT, rr.SegmentationImage.from_fields(format=fmt, opacity=1.0), static=True)
    rec.log(CURRENT, rr.Boxes2D.from_fields(colors=[(230, 0, 230)], radii=rr.Radius.ui_points(2.0)), static=True)
    rec.log(PREDICTED, rr.AnnotationContext([(0, "world", (0, 0, 0, 0)), (1, "predicted body", PREDICTED_COLOUR)]),
            static=True)
    agreement = [rr.AnnotationInfo(id=k, label=n, color=c) for k, n, c in AGREEMENT_CLASSES]
    rec.log(AGREEMENT, rr.AnnotationContext(agreement), static=True)
    logged = 2
    if view.note is not None:
        rec.log(NOTE, rr.TextDocument(view.note, media_type=rr.MediaType.MARKDOWN), static=True)
        logged += 1
    legend.log_legend(rec, LEGEND, [(n, c) for _, n, c in AGREEMENT_CLASSES], x=0.0, top=0.0, step=1.0)
    if view.canvas is not None:
        rec.log(MOSAIC, rr.Image(view.canvas), static=True)
        logged += 1
    if view.body is not None:
        rec.log(BODY, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log(f"{BODY}/true_robot", rr.Points3D(view.body.surface, colors=[SURFACE_COLOUR],
                                                  radii=rr.Radius.ui_points(1.0)), static=True)
        for source, colour in CLOUD_COLOURS.items():
            if source in view.body.clouds:
                rec.log(f"{BODY}/{source.replace('-', '_')}", rr.Points3D(view.body.clouds[source], colors=[colour],
                                                                         radii=rr.Radius.ui_points(2.0)), static=True)
        logged += 1 + len(CLOUD_COLOURS)
    return logged


def legend_bounds() -> tuple[tuple[float, float], tuple[float, float]]:
    return legend.bounds(len(AGREEMENT_CLASSES), x=0.0, top=0.0, step=1.0, half_width=1.0)


class DenseTrack:
    """Sends the predicted mask, the agreement and the current mosaic cell per batch."""

    def __init__(self, view: DenseView) -> None:
        self.view = view

    def send(self, rec: rr.RecordingStream, times: list[rr.TimeColumn], index: np.ndarray,
             truth: np.ndarray) -> None:
        """The batch's frames (`index`: dataset-wide frame indices, `truth`: their
        left_mask > 0, (n, H, W))."""
        cells = self.view.frame_cell[np.clip(index, 0, len(self.view.frame_cell) - 1)]
        known = (index < len(self.view.frame_cell)) & (cells >= 0)
        predicted = self.view.masks[cells[known]]
        truth = truth[known]
        agreement = np.select([predicted & truth, predicted & ~truth, ~predicted & truth], [TP, FP, FN], TN)
        n, rows = int(known.sum()), known.astype(np.int64)   # a frame without a decision gets no image
        pixels = int(np.prod(self.view.masks.shape[1:]))      # explicit: a batch may have no decision at all
        rec.send_columns(PREDICTED, times, rr.SegmentationImage.columns(
            buffer=predicted.astype(np.uint8).reshape(n, pixels)).partition(rows))
        rec.send_columns(AGREEMENT, times, rr.SegmentationImage.columns(
            buffer=agreement.astype(np.uint8).reshape(n, pixels)).partition(rows))
        if self.view.origins is not None:
            w, h = self.view.cell_size
            half = np.tile([[w / 2.0, h / 2.0]], (int(known.sum()), 1))
            centres = self.view.origins[cells[known]] + half
            rec.send_columns(CURRENT, times, rr.Boxes2D.columns(centers=centres, half_sizes=half).partition(
                known.astype(np.int64)))

