"""From per-key decisions to body masks, body images and pixel scores.

A predicted mask depends only on the frame's posture cell (every visit to a cell is
judged by the same decisions), so the pixel counts of all frames are sums over posture
cells: with T_c(x) the visits to cell c on which pixel x was robot (DenseTable.
part_visits) and n_c the cell's visits,

    TP = sum_c sum_x m_c(x) T_c(x),   FP = sum_c sum_x m_c(x) (n_c - T_c(x)),
    FN = sum_c sum_x (1 - m_c(x)) T_c(x)

which is exactly what scoring every frame's mask against its `left_mask` gives (tested
against scikit-learn's `jaccard_score` on the flattened frames), without a second pass.

The **boundary band** of a cell is where its visits disagree about the truth,
0 < T_c(x) < n_c: the pixels the body's outline sweeps as the gaze jitters within the
cell, so its width is the within-cell gaze jitter (measured, not assumed; it also
holds the few pixels where a world object occluded the body on some visits). No
decision keyed by posture alone can be right on all visits there, so IoU is reported
on the interior and on the band separately.

Per part group (`PART_GROUPS`: the fine texture, the coarse texture, the rest of the
robot): recall_g = TP_g / (TP_g + FN_g) over the group's pixels, and precision and IoU
with the other robot parts left out (neither right nor wrong):
precision_g = TP_g / (TP_g + FP), IoU_g = TP_g / (TP_g + FN_g + FP), FP = world pixels
called body.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from bodyx_eval.attributes import CentreRegion
from bodyx_eval.dense.table import DenseTable

PART_GROUPS = {"fine": ("fine",), "coarse": ("coarse",), "rest": ("plain",)}
GREY = 128   # the body image's fill where no body was found


def cell_masks(table: DenseTable, decisions: np.ndarray) -> np.ndarray:
    """(cells, H, W) bool: each posture cell's predicted body mask, every patch judged body
    painted over the pixels it decides (uncovered margins are world)."""
    grid = table.patch_grid
    per_cell = np.asarray(decisions, dtype=bool).reshape(table.n_cells, grid.n)
    return np.where(grid.pixel_patch >= 0, per_cell[:, np.maximum(grid.pixel_patch, 0)], False)


def centre_masks(table: DenseTable, centre_decisions: np.ndarray, centre: int) -> np.ndarray:
    """(cells, H, W) bool: the centre-only method's mask, its cell decision painted over
    the centre region alone (the rest of the image is never judged: world)."""
    grid = table.patch_grid
    region = CentreRegion.centred(grid.width, grid.height, centre)
    masks = np.zeros((table.n_cells, grid.height, grid.width), dtype=bool)
    masks[:, region.y0:region.y0 + region.height, region.x0:region.x0 + region.width] = \
        np.asarray(centre_decisions, dtype=bool)[:, None, None]
    return masks


def body_images(table: DenseTable, decisions: np.ndarray) -> np.ndarray:
    """(cells, H, W, 3) uint8: per posture cell the mean patch where judged body and grey
    elsewhere: the paper's mosaic of extracted cells, at every image position."""
    grid = table.patch_grid
    per_cell = table.mean_patch.reshape(table.n_cells, grid.n, grid.size, grid.size, 3)
    masks = cell_masks(table, decisions)
    images = np.stack([grid.compose_patches(p, fill=GREY) for p in per_cell])
    return np.where(masks[..., None], images, np.uint8(GREY))


def mosaic(table: DenseTable, decisions: np.ndarray, scale: int = 4,
           gap: int = 2) -> tuple[np.ndarray, np.ndarray] | None:
    """(canvas (rows, cols, 3) uint8, origins (cells, 2) int: each cell's top-left (x, y)
    on it): every posture cell's body image at 1/`scale` size at its place on a 2-D
    posture grid, `gap` white pixels apart (white: no cell). None unless the grid is 2-D."""
    shape = table.grid_shape
    if shape is None or len(shape) != 2:
        return None
    images = body_images(table, decisions)[:, ::scale, ::scale]
    h, w = images.shape[1:3]
    coords = np.asarray(table.cell_coords[::table.patch_grid.n], dtype=np.int64)
    origins = np.column_stack([coords[:, 0] * (w + gap), coords[:, 1] * (h + gap)])
    canvas = np.full((shape[1] * (h + gap), shape[0] * (w + gap), 3), 255, dtype=np.uint8)
    for (x, y), image in zip(origins, images):
        canvas[y:y + h, x:x + w] = image
    return canvas, origins


class PixelTruth:
    """The pixel truth of a DenseTable's frames, summed per posture cell, once: robot and
    world visit counts per pixel, the boundary band, and each part group's counts."""

    def __init__(self, table: DenseTable, centre: int = 8) -> None:
        visits = table.posture_visits.astype(np.int32)[:, None, None]
        parts = table.part_visits.astype(np.int32)
        self.robot = parts.sum(axis=1, dtype=np.int32)
        self.world = visits - self.robot
        self.band = (self.robot > 0) & (self.robot < visits)
        self.interior = ~self.band
        grid = table.patch_grid
        region = CentreRegion.centred(grid.width, grid.height, centre)
        self.centre = np.zeros_like(self.band)
        self.centre[:, region.y0:region.y0 + region.height, region.x0:region.x0 + region.width] = True
        textures = {int(k): str(v.get("texture", "")) for k, v in table.parts.items()}
        self.groups = {}
        for group, kinds in PART_GROUPS.items():
            ids = [k - 1 for k, t in textures.items() if t in kinds and 1 <= k <= parts.shape[1]]
            self.groups[group] = parts[:, ids].sum(axis=1, dtype=np.int32)
        self.frames = int(table.posture_visits.sum())

    def score(self, masks: np.ndarray) -> dict[str, Any]:
        """IoU, precision, recall on all pixels, the interior, the band and the centre
        region (where the centre-only method judges: both methods on the same pixels),
        and per part group, of the predicted `masks` (cells, H, W) over every frame of the table's
        cells (see the module docstring), with the robot pixel counts they rest on."""
        out: dict[str, Any] = {}
        missed = ~masks
        for name, region in (("all", None), ("interior", self.interior), ("band", self.band),
                             ("centre", self.centre)):
            hit = masks if region is None else masks & region
            miss = missed if region is None else missed & region
            tp, fp, fn = _count(self.robot, hit), _count(self.world, hit), _count(self.robot, miss)
            suffix = "" if name == "all" else f"_{name}"
            out.update({f"iou{suffix}": _ratio(tp, tp + fp + fn), f"precision{suffix}": _ratio(tp, tp + fp),
                        f"recall{suffix}": _ratio(tp, tp + fn), f"robot_px{suffix}": tp + fn})
        fp = _count(self.world, masks)
        for group, truth in self.groups.items():
            tp, fn = _count(truth, masks), _count(truth, missed)
            out.update({f"iou_{group}": _ratio(tp, tp + fn + fp), f"precision_{group}": _ratio(tp, tp + fp),
                        f"recall_{group}": _ratio(tp, tp + fn), f"robot_px_{group}": tp + fn})
        out["band_share"] = _ratio(_count(self.robot, self.band), _count(self.robot, None))
        out["frames_scored"] = self.frames
        return out


def key_pixels(table: DenseTable, truth: PixelTruth) -> tuple[np.ndarray, np.ndarray]:
    """(robot, world) pixel counts (q,) each dense key decides: over its cell's visits,
    the pixels of its patch that were robot and world."""
    grid = table.patch_grid
    where = grid.pixel_patch.reshape(-1) >= 0
    patch = grid.pixel_patch.reshape(-1)[where]
    offsets = (np.arange(table.n_cells)[:, None] * grid.n + patch[None, :]).reshape(-1)
    size = table.n_cells * grid.n
    robot = np.bincount(offsets, weights=truth.robot.reshape(table.n_cells, -1)[:, where].reshape(-1), minlength=size)
    world = np.bincount(offsets, weights=truth.world.reshape(table.n_cells, -1)[:, where].reshape(-1), minlength=size)
    return robot, world


def centre_pixels(truth: PixelTruth) -> tuple[np.ndarray, np.ndarray]:
    """(robot, world) pixel counts (cells,) each centre-only decision decides."""
    return (truth.robot.sum(axis=(1, 2), where=truth.centre, dtype=np.int64).astype(float),
            truth.world.sum(axis=(1, 2), where=truth.centre, dtype=np.int64).astype(float))


def best_key_decisions(robot: np.ndarray, world: np.ndarray, total_robot: int) -> np.ndarray:
    """(q,) bool: the decisions, one per key, with the highest IoU over all pixels, given
    the robot and world pixels each key decides and the image's robot pixels in all.

    IoU(S) = R_S / (total_robot + W_S) for the keys S called body; a key raises it at the
    optimum λ exactly when robot_k − λ·world_k > 0 (Dinkelbach), so the best S is the
    keys above some share robot_k / (robot_k + world_k): the best prefix of the keys
    sorted by that share, found by one scan (ties decided together). No rule on the
    attributes can do better with one decision per key: this bounds every classifier."""
    n = robot + world
    share = np.divide(robot, n, out=np.zeros_like(robot, dtype=float), where=n > 0)
    levels, inverse = np.unique(-share, return_inverse=True)          # highest share first
    tp = np.cumsum(np.bincount(inverse, weights=robot, minlength=len(levels)))
    fp = np.cumsum(np.bincount(inverse, weights=world, minlength=len(levels)))
    iou = np.divide(tp, total_robot + fp, out=np.zeros_like(tp), where=(total_robot + fp) > 0)
    best = int(np.argmax(iou))
    return (inverse <= best) & (robot > 0)


def _count(counts: np.ndarray, where: np.ndarray | None) -> int:
    return int(counts.sum(dtype=np.int64)) if where is None else int(counts.sum(where=where, dtype=np.int64))


def _ratio(num: int, den: int) -> float:
    return float(num / den) if den > 0 else float("nan")
