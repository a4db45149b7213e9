"""The dense table: observing variance keyed by (posture cell, patch position).

Beyond the paper, which judges one patch per frame (the centre): a patch at image
position p under posture cell theta sees the same surface on every visit if that surface
is the body, so the invariance cue works at every retinal position. `build_dense_table`
streams a dataset once, like `build_cell_table`, measuring every attribute on every patch
of a `PatchGrid` (`Attribute.measure_grid`: one stereo match per frame, not per patch),
and folds each visit into per-key Welford moments. Memory grows with cells x patches,
never with frames.

A `DenseTable` is a `CellTable` whose rows are keys (key id = cell id x patches + patch),
so every classifier, failure policy and normalization runs on it unchanged: a classifier
never knows whether its rows are centre cells or dense keys. Beside the per-key truth it
keeps, per posture cell, the number of visits on which each pixel showed each robot part
(`part_visits`): every pixel metric of a mask composed from per-key decisions is a sum
over these counts, so scoring needs no second pass over the frames (bodyx_eval.dense.masks).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from bodyx_eval.attributes import PatchGrid
from bodyx_eval.cells import _ARRAYS, CellTable, TablePass
from bodyx_eval.dataset import Dataset
from bodyx_eval.dense.heap import keep_freed_memory
from bodyx_eval.errors import BodyxError
from bodyx_eval.groundtruth import GroundTruthAccumulator
from bodyx_eval.table_settings import DenseTableSettings
from bodyx_eval.variance import DEFAULT_MIN_VALID, AttributeMoments

DENSE_FORMAT = "bodyx.densetable/1"


@dataclass
class DenseTable(CellTable):
    """One row per (kept posture cell, patch) key, cell-major; q = cells x patches.

    Beyond CellTable: `grid` (the PatchGrid's size, stride and image size), per key
    `patch` (its patch index), `cell` (its posture cell's index in `posture_ids`) and
    `supported` (q, D) (False where an attribute can never be measured, e.g. disparity in
    the matcher's left band: no value under any failure policy); per kept posture cell
    `posture_ids`, `posture_visits` and `part_visits` (c, parts, H, W) uint16, the visits
    on which each pixel showed robot part k + 1. `mean_attribute` holds the attributes
    that can fail only (the failure policies need their means; a luminance mean per key
    would be the largest array of the file and is never read)."""

    grid: dict[str, int] = field(default_factory=dict)
    patch: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    cell: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    supported: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), dtype=bool))
    posture_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    posture_visits: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    part_visits: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 0, 0), dtype=np.uint16))

    FORMAT: ClassVar[str] = DENSE_FORMAT
    ARRAYS: ClassVar[tuple[str, ...]] = (*_ARRAYS, "patch", "cell", "supported", "posture_ids",
                                         "posture_visits", "part_visits")

    @property
    def patch_grid(self) -> PatchGrid:
        return PatchGrid(**self.grid)

    @property
    def n_cells(self) -> int:
        return len(self.posture_ids)

    def observing_variance(self, failure_policy: str = "zero", seed: int = 0,
                           min_valid: int = DEFAULT_MIN_VALID) -> np.ndarray:
        """CellTable's, with NaN (no value) wherever the attribute is not `supported`."""
        variance = super().observing_variance(failure_policy, seed, min_valid)
        return np.where(self.supported, variance, np.nan)

    def _extra_meta(self) -> dict[str, Any]:
        return {"grid": self.grid}

    @classmethod
    def _extra_fields(cls, meta: dict[str, Any]) -> dict[str, Any]:
        return {"grid": {k: int(v) for k, v in meta["grid"].items()}}


def build_dense_table(dataset: Dataset | str | Path, settings: DenseTableSettings, *, progress: bool = True,
                      on_frames: Callable[[int], None] | None = None, key: str = "") -> DenseTable:
    """Quantize postures, then stream the frames once into a DenseTable.

    Patches of side `settings.patch` every `settings.stride` px (PatchGrid, aligned on the
    centre region). The attributes are prepared with the centre region of side `patch`
    (so an attribute whose length depends on the region, e.g. luminance, has one length
    for every patch, and disparity its usual range). Per key, the truth is the centre
    table's rule applied to the key's patch (bodyx_eval.groundtruth). Cells with fewer
    than `min_visits` visits are dropped, with all their keys. Progress and `key` as in
    `build_cell_table`."""
    keep_freed_memory()   # the pass's image-sized temporaries reuse freed memory (bodyx_eval.dense.heap)
    run = TablePass.open(dataset, settings, settings.patch)
    ds, attrs, cells = run.ds, run.attributes, run.cells
    width, height, patch = run.width, run.height, settings.patch
    grid = PatchGrid(width, height, patch, settings.stride)
    support = np.stack([attr.grid_support(grid) for attr in attrs], axis=1)   # (P, D)

    n_keys = cells.n * grid.n
    moments = AttributeMoments(n_keys, [attr.dim for attr in attrs])
    truth = GroundTruthAccumulator(n_keys, ds.parts, settings.visit_threshold)
    n_values = truth.n_values
    part_visits = np.zeros((cells.n, max(n_values - 1, 0), height, width), dtype=np.uint16)
    patch_sum = np.zeros((n_keys, patch, patch, 3), dtype=np.float32)
    value_base = np.repeat(np.arange(grid.n) * n_values, patch * patch)   # patch p's mask values count at p * n_values
    for cell, frame, where in run.visits(moments, progress, on_frames):
        keys = cell * grid.n + np.arange(grid.n)
        block = slice(cell * grid.n, (cell + 1) * grid.n)   # the frame's keys, contiguous
        for k, attr in enumerate(attrs):
            values, failed = attr.measure_grid(frame, grid)
            ok = ~failed & support[:, k]
            # every key measured: the Welford update works on views of the block (no
            # gather, no scatter); the same arithmetic either way
            if ok.all():
                moments.update(k, block, values)
            else:
                moments.update(k, keys[ok], values[ok])
        mask = frame["left_mask"]
        if int(mask.max()) >= n_values:
            raise BodyxError(f"{where}: left_mask has part value(s) the manifest's robot.parts does not list")
        counts = np.bincount(value_base + grid.windows(mask).ravel(),
                             minlength=grid.n * n_values).reshape(grid.n, n_values)
        truth.add(keys, counts, where)
        for k in range(1, n_values):
            part_visits[cell, k - 1] += mask == k
        patch_sum[cell * grid.n:(cell + 1) * grid.n] += grid.windows(frame["left_rgb"])

    keep_cells = cells.kept(truth.visits[::grid.n], settings.min_visits)
    keep = np.repeat(keep_cells, grid.n)
    counts = truth.visits
    key_ids = (cells.ids[:, None] * grid.n + np.arange(grid.n)[None, :]).ravel()
    # the mean patches computed here, in blocks of keys: table_fields' one expression over
    # every key makes several temporaries of hundreds of MB (fresh pages each)
    fields = run.table_fields(moments, truth, keep, np.zeros((len(keep), 1, 1, 1), dtype=np.float32), key)
    fields["mean_patch"] = _mean_patches(patch_sum, counts, keep)
    means = dict(zip([a.name for a in attrs], moments.means(keep)))
    return DenseTable(
        **fields,
        cell_ids=key_ids[keep].astype(np.int64),
        cell_coords=np.repeat(cells.quantizer.cell_coords(cells.ids[keep_cells]), grid.n, axis=0),
        cell_centres=np.repeat(cells.quantizer.cell_centres(cells.ids[keep_cells]), grid.n, axis=0),
        mean_attribute={name: means[name] for name in fields["failing"]},
        excluded_cells=int((~keep_cells).sum()),
        excluded_visits=int(counts[::grid.n][~keep_cells].sum()),
        grid={"width": width, "height": height, "size": patch, "stride": settings.stride},
        patch=np.tile(np.arange(grid.n), int(keep_cells.sum())).astype(np.int64),
        cell=np.repeat(np.arange(int(keep_cells.sum())), grid.n).astype(np.int64),
        supported=np.tile(support, (int(keep_cells.sum()), 1)),
        posture_ids=cells.ids[keep_cells].astype(np.int64),
        posture_visits=counts[::grid.n][keep_cells],
        part_visits=part_visits[keep_cells],
    )


def _mean_patches(patch_sum: np.ndarray, counts: np.ndarray, keep: np.ndarray, block: int = 2048) -> np.ndarray:
    """(kept keys, size, size, 3) uint8 mean patch per kept key: table_fields' rounding
    (float64 mean, rounded, clipped), a block of keys at a time."""
    rows = np.flatnonzero(keep)
    out = np.empty((len(rows), *patch_sum.shape[1:]), dtype=np.uint8)
    for start in range(0, len(rows), block):
        at = rows[start:start + block]
        out[start:start + block] = np.clip(np.rint(patch_sum[at] / counts[at, None, None, None]), 0, 255)
    return out
