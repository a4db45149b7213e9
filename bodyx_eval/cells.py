"""The posture-cell table: everything the classifiers and the report need, in one pass.

`build_cell_table` reads a dataset exactly twice: once the joints column alone (to learn
the posture cells), then one streaming pass over the images that computes every
attribute once per frame and folds it into per-cell Welford accumulators, together
with the ground truth (left mask) and the mean centre patch (the paper's "correction
image"). Memory grows with the number of cells, not with the number of frames (apart
from the joint matrix and one cell id per frame: 8 (N + 2) bytes a frame).

The resulting `CellTable` is a plain dataclass of numpy arrays, saved to / loaded from
one .npz, so an ablation over attribute subsets and classifiers can reuse it: z for a
subset of attributes is just a subset of z's columns, because each attribute is
normalized on its own.
"""

from __future__ import annotations

import json
import os
import sys
import zipfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from bodyx_eval.attributes import Attribute, CentreRegion, get_attribute
from bodyx_eval.dataset import Dataset
from bodyx_eval.errors import BodyxError
from bodyx_eval.groundtruth import (
    CELL_THRESHOLD,
    VISIT_THRESHOLD,
    GroundTruthAccumulator,
)
from bodyx_eval.quantizer import Quantizer, get_quantizer
from bodyx_eval.variance import DEFAULT_FLOOR_RATIO, CellWelford, log_normalize

TABLE_FORMAT = "bodyx.celltable/1"
DEFAULT_MIN_VISITS = 5
PROGRESS_EVERY = 16  # frames between `on_frames` calls: a few calls a second, cheap across processes

# The CellTable fields stored as arrays in the .npz (the rest travel as JSON metadata).
_ARRAYS = (
    "cell_ids",
    "counts",
    "cell_coords",
    "cell_centres",
    "variance",
    "z",
    "failed_match_share",
    "body_share",
    "is_body",
    "dominant_part",
    "part_share",
    "mean_patch",
)


@dataclass
class CellTable:
    """One row per posture cell kept (>= min_visits visits), in cell-id order.

    q = kept cells, D = attributes, J = varying joints, M = an attribute's length.
    `variance` is the raw observing variance sigma^2 (mean squared distance to the mean,
    ddof 0), `z` its log-normalization (bodyx_eval.variance.log_normalize).
    Truth: `body_share`, `is_body`, `dominant_part`, `part_share` (bodyx_eval.groundtruth).
    `failed_match_share` is the share of visits on which stereo matching failed (the
    disparity attribute; NaN when it was not computed). `shard_formats`: the shard
    formats the frames were read from (empty in tables saved before it was recorded).
    """

    dataset: str
    attributes: list[str]
    quantizer: dict[str, Any]
    grid_shape: tuple[int, ...] | None
    cell_ids: np.ndarray  # (q,) int64
    counts: np.ndarray  # (q,) int64 visits
    cell_coords: np.ndarray  # (q, J) int64 grid index per varying joint ((q, 0) without a grid)
    cell_centres: np.ndarray  # (q, J) float64 joint values at the cell centre (rad)
    variance: np.ndarray  # (q, D) float64
    z: np.ndarray  # (q, D) float64 in [0, 1]
    failed_match_share: np.ndarray  # (q,) float64
    body_share: np.ndarray  # (q,) float64
    is_body: np.ndarray  # (q,) bool
    dominant_part: np.ndarray  # (q,) int64, 0 = world
    part_share: np.ndarray  # (q, P) float64, P = max part id + 1 (column 0 = world)
    mean_patch: np.ndarray  # (q, h, w, 3) uint8
    mean_attribute: dict[str, np.ndarray]  # name -> (q, M)
    excluded_cells: int
    excluded_visits: int
    parts: dict[int, dict[str, Any]]
    varying_joints: list[int]
    n_frames: int
    params: dict[str, Any] = field(default_factory=dict)
    shard_formats: list[str] = field(default_factory=list)

    @property
    def q(self) -> int:
        return len(self.cell_ids)

    def subset(self, attributes: Sequence[str]) -> np.ndarray:
        """(q, len(attributes)) columns of z, in the order asked."""
        missing = [a for a in attributes if a not in self.attributes]
        if missing:
            raise BodyxError(
                f"cell table of {self.dataset}: no attribute(s) {', '.join(missing)}; it has {', '.join(self.attributes)}"
            )
        return self.z[:, [self.attributes.index(a) for a in attributes]]

    def save(self, path: str | Path) -> Path:
        """Write one .npz atomically (a temporary file renamed into place)."""
        path = Path(path)
        meta = {
            "format": TABLE_FORMAT,
            "dataset": self.dataset,
            "attributes": self.attributes,
            "quantizer": self.quantizer,
            "grid_shape": list(self.grid_shape) if self.grid_shape is not None else None,
            "excluded_cells": self.excluded_cells,
            "excluded_visits": self.excluded_visits,
            "parts": {str(k): v for k, v in self.parts.items()},
            "varying_joints": self.varying_joints,
            "n_frames": self.n_frames,
            "params": self.params,
            "shard_formats": self.shard_formats,
        }
        arrays = {name: getattr(self, name) for name in _ARRAYS}
        arrays.update({f"mean_attribute/{k}": v for k, v in self.mean_attribute.items()})
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "wb") as f:
            np.savez_compressed(f, meta=np.array(json.dumps(meta)), **arrays)
        os.replace(tmp, path)
        return path

    @classmethod
    def load(cls, path: str | Path) -> "CellTable":
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                meta = json.loads(str(data["meta"]))
                if meta.get("format") != TABLE_FORMAT:
                    raise BodyxError(f"{path}: not a {TABLE_FORMAT} file (format {meta.get('format')!r})")
                arrays = {name: data[name] for name in _ARRAYS}
                means = {k.split("/", 1)[1]: data[k] for k in data.files if k.startswith("mean_attribute/")}
        except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
            raise BodyxError(f"{path}: not a readable cell table ({exc})") from None
        return cls(
            dataset=meta["dataset"],
            attributes=list(meta["attributes"]),
            quantizer=meta["quantizer"],
            grid_shape=tuple(meta["grid_shape"]) if meta["grid_shape"] is not None else None,
            mean_attribute={a: means[a] for a in meta["attributes"]},
            excluded_cells=int(meta["excluded_cells"]),
            excluded_visits=int(meta["excluded_visits"]),
            parts={int(k): v for k, v in meta["parts"].items()},
            varying_joints=list(meta["varying_joints"]),
            n_frames=int(meta["n_frames"]),
            params=meta["params"],
            shard_formats=list(meta.get("shard_formats", [])),
            **arrays,
        )


def build_cell_table(
    dataset: Dataset | str | Path,
    attributes: Sequence[str | Attribute],
    quantizer: str | dict[str, Any] | Quantizer = "grid",
    centre: int = 8,
    min_visits: int = DEFAULT_MIN_VISITS,
    patch: int = 16,
    progress: bool = True,
    attribute_params: dict[str, dict[str, Any]] | None = None,
    episodes: Sequence[int] | None = None,
    max_frames: int | None = None,
    floor_ratio: float = DEFAULT_FLOOR_RATIO,
    visit_threshold: float = VISIT_THRESHOLD,
    cell_threshold: float = CELL_THRESHOLD,
    on_frames: Callable[[int], None] | None = None,
) -> CellTable:
    """Quantize postures, then stream the frames once into a CellTable.

    `attributes`: registry names (parameters via `attribute_params[name]`) or instances.
    `centre`: side of the centre region the attributes and the truth use (px);
    `patch`: side of the mean patch kept for the mosaic (px). Cells with fewer than
    `min_visits` visits are dropped and counted (`excluded_cells`, `excluded_visits`).
    Progress: `on_frames(n)` is called with the frames read since its last call (every
    `PROGRESS_EVERY` frames and at the end), so a caller can feed one bar from several
    processes; without it, `progress` shows this pass's own bar.
    """
    ds = dataset if isinstance(dataset, Dataset) else Dataset.open(dataset)
    attrs = _instantiate(attributes, attribute_params or {})
    if min_visits < 1:
        raise BodyxError(f"min_visits must be >= 1, got {min_visits}")

    joints = ds.joints(episodes)
    if max_frames is not None:
        joints = joints[:max_frames]
    quant = get_quantizer(quantizer)
    frame_cells = quant.fit_transform(joints)
    cell_ids, dense = np.unique(frame_cells, return_inverse=True)
    n_cells = len(cell_ids)

    cameras = ds.cameras
    width, height = int(cameras["width"]), int(cameras["height"])
    region = CentreRegion.centred(width, height, centre)
    patch_region = CentreRegion.centred(width, height, patch)
    for attr in attrs:
        attr.prepare(cameras, region)

    welford = [CellWelford(n_cells, attr.dim) for attr in attrs]
    failures = np.zeros((n_cells, len(attrs)), dtype=np.int64)
    truth = GroundTruthAccumulator(n_cells, ds.parts, visit_threshold)
    patch_sum = np.zeros((n_cells, patch_region.height, patch_region.width, 3), dtype=np.float64)

    columns = sorted({"left_rgb", "left_mask", *(c for a in attrs for c in a.columns)})
    frames = ds.iter_frames(columns, episodes=episodes, max_frames=len(joints))
    n = 0
    own_bar = on_frames is None and progress
    with tqdm(total=len(joints), desc=f"cells {ds.name}", unit="frame", file=sys.stderr,
              disable=not own_bar, leave=False) as bar:
        report = bar.update if on_frames is None else on_frames
        for frame in frames:
            if n >= len(joints):
                break
            where = f"{ds.root} episode {frame['episode']} frame {frame['frame']}"
            if n == 0:
                _check_shape(frame, width, height, where)
            cell = int(dense[n])
            for k, attr in enumerate(attrs):
                value, failed = attr.evaluate(frame, region)
                welford[k].update(cell, np.asarray(value, dtype=np.float64))
                failures[cell, k] += failed
            truth.update(cell, frame["left_mask"], region, where)
            patch_sum[cell] += patch_region.crop(frame["left_rgb"])
            n += 1
            if n % PROGRESS_EVERY == 0:
                report(PROGRESS_EVERY)
        if n % PROGRESS_EVERY:
            report(n % PROGRESS_EVERY)
    if n != len(joints):
        raise BodyxError(f"{ds.root}: the joints column has {len(joints)} rows but only {n} frames were read")

    counts = truth.visits
    keep = counts >= min_visits
    if not keep.any():
        raise BodyxError(
            f"{ds.root}: no posture cell has >= {min_visits} visits ({n_cells} cells, {n} frames); "
            f"use fewer cells or lower min_visits"
        )
    variance = np.stack([w.variance() for w in welford], axis=1)[keep]
    failing = [k for k, a in enumerate(attrs) if a.can_fail]
    failed_share = (failures[keep, failing[0]] / counts[keep]) if failing else np.full(int(keep.sum()), np.nan)
    kept_ids = cell_ids[keep]
    return CellTable(
        dataset=str(ds.root),
        attributes=[a.name for a in attrs],
        quantizer=quant.config(),
        grid_shape=quant.grid_shape,
        cell_ids=kept_ids.astype(np.int64),
        counts=counts[keep],
        cell_coords=quant.cell_coords(kept_ids),
        cell_centres=quant.cell_centres(kept_ids),
        variance=variance,
        z=log_normalize(variance, floor_ratio),
        failed_match_share=failed_share.astype(np.float64),
        body_share=truth.body_share()[keep],
        is_body=truth.is_body(cell_threshold)[keep],
        dominant_part=truth.dominant_part(cell_threshold)[keep],
        part_share=truth.part_share()[keep],
        mean_patch=np.clip(np.rint(patch_sum[keep] / counts[keep, None, None, None]), 0, 255).astype(np.uint8),
        mean_attribute={a.name: w.mean[keep] for a, w in zip(attrs, welford)},
        excluded_cells=int((~keep).sum()),
        excluded_visits=int(counts[~keep].sum()),
        parts=ds.parts,
        varying_joints=list(quant.varying_joints or []),
        n_frames=n,
        shard_formats=sorted({str(s["format"]) for s in ds.shards}),
        params={
            "centre": centre,
            "patch": patch,
            "min_visits": min_visits,
            "floor_ratio": floor_ratio,
            "visit_threshold": visit_threshold,
            "cell_threshold": cell_threshold,
            "episodes": None if episodes is None else [int(e) for e in episodes],
            "max_frames": max_frames,
            "attribute_params": {a.name: a.params for a in attrs},
        },
    )


def _instantiate(attributes: Sequence[str | Attribute], params: dict[str, dict[str, Any]]) -> list[Attribute]:
    if not attributes:
        raise BodyxError("build_cell_table: at least one attribute is needed")
    unused = sorted(set(params) - {a for a in attributes if isinstance(a, str)})
    if unused:
        raise BodyxError(f"attribute_params given for attribute(s) not requested: {', '.join(unused)}")
    attrs = [a if isinstance(a, Attribute) else get_attribute(a, **params.get(a, {})) for a in attributes]
    names = [a.name for a in attrs]
    duplicated = sorted({x for x in names if names.count(x) > 1})
    if duplicated:
        raise BodyxError(f"attribute(s) requested twice: {', '.join(duplicated)}")
    return attrs


def _check_shape(frame: dict[str, Any], width: int, height: int, where: str) -> None:
    for column in ("left_rgb", "right_rgb", "left_mask"):
        if column in frame and frame[column].shape[:2] != (height, width):
            raise BodyxError(
                f"{where}: {column} is {frame[column].shape[1]}x{frame[column].shape[0]}, "
                f"the manifest's cameras say {width}x{height}"
            )
