"""The posture-cell table: everything the classifiers and the report need, in one pass.

`build_cell_table` reads a dataset exactly twice: once the joints column alone (to learn
the posture cells), then one streaming pass over the images that computes every
attribute once per frame and folds it into per-cell Welford accumulators, together
with the ground truth (left mask) and the mean centre patch (the paper's "correction
image"). Memory grows with the number of cells, not with the number of frames (apart
from the joint matrix and one cell id per frame: 8 (N + 2) bytes a frame).

The resulting `CellTable` is a plain dataclass of numpy arrays, saved to / loaded from
one .npz, so an ablation over attribute subsets and classifiers can reuse it. It keeps
sufficient statistics rather than one answer: per cell and attribute the moments of the
visits whose measurement succeeded, the number that failed, and the within-episode part
of the variance. Every failure policy and normalization (bodyx_eval.variance) is derived
from them without another pass, and z for a subset of attributes is a subset of z's
columns, because each attribute is normalized on its own.

A table is a function of the data and of its settings (bodyx_eval.table_settings), and
is identified by `cell_table_key`: the shards' sha256, the resolved generator config,
every field of the settings and `evaluation_code_version()` (a hash of the code that
computes a table), so a resumed dataset keeps its cache while a changed attribute, quantizer
or ground truth never reuses a stale one.
"""

from __future__ import annotations

import hashlib
import inspect
import json
import sys
import zipfile
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from tqdm import tqdm

import bodyx
from bodyx.files import atomic_path
from bodyx_eval.attributes import ATTRIBUTES, Attribute, CentreRegion
from bodyx_eval.dataset import Dataset
from bodyx_eval.errors import BodyxError
from bodyx_eval.groundtruth import GroundTruthAccumulator
from bodyx_eval.quantizer import Quantizer, get_quantizer
from bodyx_eval.table_settings import CellTableSettings, TableSettings
from bodyx_eval.variance import (
    DEFAULT_FLOOR_RATIO,
    DEFAULT_MIN_VALID,
    AttributeMoments,
    apply_failure_policy,
    normalize,
    parse_failure_policy,
)

TABLE_FORMAT = "bodyx.celltable/2"
PACKAGE = Path(__file__).resolve().parent
CORE = Path(bodyx.__file__).resolve().parent
# The code that decides a table's contents (paths relative to the package): changing any
# of it changes evaluation_code_version() and so every cache key.
TABLE_CODE = ("attributes", "cells.py", "table_settings.py", "variance.py", "groundtruth.py", "quantizer.py",
              "dataset.py", "readers", "dense/table.py")
PROGRESS_EVERY = 16  # frames between `on_frames` calls: a few calls a second, cheap across processes

# The CellTable fields stored as arrays in the .npz (the rest travel as JSON metadata).
_ARRAYS = (
    "cell_ids",
    "counts",
    "cell_coords",
    "cell_centres",
    "valid_counts",
    "valid_variance",
    "within_variance",
    "episode_counts",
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
    Per cell and attribute, over the visits whose measurement succeeded (all visits for
    an attribute that cannot fail): `valid_counts`, `valid_variance` (sigma^2, the mean
    squared distance to the mean, ddof 0; NaN with no valid visit) and `within_variance`
    (the mean squared distance to each episode's own mean: the part of sigma^2 that
    arises within one world, from gaze jitter and noise; sigma^2 - within is the part
    between episodes, from the world changing), and `episode_counts` (episodes with a
    valid visit). `failing`: the attributes that can fail,
    with the range a naive measurement would return (`failure_ranges`). The observing
    variance under a failure policy and its normalization z come from
    `observing_variance` and `normalized`. Truth: `body_share`, `is_body`,
    `dominant_part`, `part_share` (bodyx_eval.groundtruth). `key`: the cache identity
    it was built under (`cell_table_key`). `shard_formats`: the formats read.
    """

    dataset: str
    attributes: list[str]
    quantizer: dict[str, Any]
    grid_shape: tuple[int, ...] | None
    cell_ids: np.ndarray  # (q,) int64
    counts: np.ndarray  # (q,) int64 visits
    cell_coords: np.ndarray  # (q, J) int64 grid index per varying joint ((q, 0) without a grid)
    cell_centres: np.ndarray  # (q, J) float64 joint values at the cell centre (rad)
    valid_counts: np.ndarray  # (q, D) int64
    valid_variance: np.ndarray  # (q, D) float64
    within_variance: np.ndarray  # (q, D) float64
    episode_counts: np.ndarray  # (q, D) int64 episodes with at least one valid visit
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
    failing: list[str] = field(default_factory=list)
    failure_ranges: dict[str, list[float]] = field(default_factory=dict)
    key: str = ""

    FORMAT: ClassVar[str] = TABLE_FORMAT
    ARRAYS: ClassVar[tuple[str, ...]] = _ARRAYS

    @property
    def q(self) -> int:
        return len(self.cell_ids)

    @property
    def failed_match_share(self) -> np.ndarray:
        """(q,) share of visits on which the first attribute that can fail (stereo
        matching) failed; NaN when no such attribute was computed."""
        if not self.failing:
            return np.full(self.q, np.nan)
        k = self.attributes.index(self.failing[0])
        return 1.0 - self.valid_counts[:, k] / self.counts

    def observing_variance(self, failure_policy: str = "zero", seed: int = 0,
                           min_valid: int = DEFAULT_MIN_VALID) -> np.ndarray:
        """(q, D) sigma^2 per cell and attribute under a failure policy
        (bodyx_eval.variance.FAILURE_POLICIES or `random@W`, `parse_failure_policy`);
        NaN = no value (`exclude`, too few valid visits). Deterministic: `random` and
        `random@W` are expected moments (bodyx_eval.variance.apply_failure_policy), no
        policy draws anything, and `seed` is ignored (still accepted, so callers that
        pass one keep working)."""
        parse_failure_policy(failure_policy)   # a bad policy is refused even without failing attributes
        variance = self.valid_variance.copy()
        for name in self.failing:
            k = self.attributes.index(name)
            variance[:, k] = apply_failure_policy(
                self.valid_counts[:, k], self.mean_attribute[name], self.valid_variance[:, k],
                self.counts - self.valid_counts[:, k], failure_policy,
                value_range=tuple(self.failure_ranges[name]), min_valid=min_valid)
        return variance

    def normalized(self, failure_policy: str = "zero", normalization: str = "minmax", seed: int = 0,
                   min_valid: int = DEFAULT_MIN_VALID) -> np.ndarray:
        """(q, D) z: the observing variance under `failure_policy`, log-normalized per
        attribute by `normalization` (bodyx_eval.variance.normalize); NaN = no value.
        `seed` is ignored (see `observing_variance`)."""
        return normalize(self.observing_variance(failure_policy, seed, min_valid), normalization,
                         float(self.params.get("floor_ratio", DEFAULT_FLOOR_RATIO)))

    def subset(self, attributes: Sequence[str], failure_policy: str = "zero", normalization: str = "minmax",
               seed: int = 0, min_valid: int = DEFAULT_MIN_VALID) -> np.ndarray:
        """(q, len(attributes)) columns of z, in the order asked (see `normalized`)."""
        missing = [a for a in attributes if a not in self.attributes]
        if missing:
            raise BodyxError(
                f"cell table of {self.dataset}: no attribute(s) {', '.join(missing)}; it has {', '.join(self.attributes)}"
            )
        z = self.normalized(failure_policy, normalization, seed, min_valid)
        return z[:, [self.attributes.index(a) for a in attributes]]

    def between_share(self) -> np.ndarray:
        """(q, D) share of each cell's observing variance (over its valid visits) that lies
        between episodes, 1 - within / sigma^2: near 1 when the attribute varies because
        the world changed, near 0 when it varies within one world (gaze jitter, noise).
        NaN where sigma^2 is 0 or undefined."""
        with np.errstate(invalid="ignore", divide="ignore"):
            share = 1.0 - self.within_variance / self.valid_variance
        return np.where(self.valid_variance > 0, np.clip(share, 0.0, 1.0), np.nan)

    def between_excess(self) -> np.ndarray:
        """(q, D) per cell and attribute: the between-episode share (`between_share`) minus
        what chance alone gives, (k - 1)/(n - 1) for n valid visits in k episodes (see
        `world_change`); NaN where either is undefined. Label-free."""
        n, k = self.valid_counts, self.episode_counts
        with np.errstate(invalid="ignore", divide="ignore"):
            chance = np.where(n > 1, (k - 1) / np.maximum(n - 1, 1), np.nan)
        return self.between_share() - chance

    def world_change(self) -> np.ndarray:
        """(D,) per attribute: the median over cells of the between-episode share in excess
        of what chance alone gives. If visits were exchangeable across episodes (a world
        that never changes), n visits in k episodes would put on average (k - 1)/(n - 1)
        of the variance between episodes (the ANOVA expectation of SS_between/SS_total);
        the excess over that is the part due to the world changing. The invariance cue
        needs it: without world change, body and world vary alike (gaze jitter, noise) and
        any split of z is not a body/world split. Uses only what the robot knows (when it
        drove to a new place), never the labels. Per cell: `between_excess`."""
        excess = self.between_excess()
        return np.array([float(np.nanmedian(col)) if np.isfinite(col).any() else float("nan") for col in excess.T])

    def _extra_meta(self) -> dict[str, Any]:
        """Metadata a subclass adds to the file (none here)."""
        return {}

    @classmethod
    def _extra_fields(cls, meta: dict[str, Any]) -> dict[str, Any]:
        """The subclass's non-array fields, read back from `_extra_meta`'s entries."""
        return {}

    def save(self, path: str | Path) -> Path:
        """Write one .npz atomically (a temporary file renamed into place)."""
        path = Path(path)
        meta = {
            "format": self.FORMAT,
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
            "failing": self.failing,
            "failure_ranges": self.failure_ranges,
            "key": self.key,
        }
        meta.update(self._extra_meta())
        arrays = {name: getattr(self, name) for name in self.ARRAYS}
        arrays.update({f"mean_attribute/{k}": v for k, v in self.mean_attribute.items()})
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            np.savez_compressed(f, meta=np.array(json.dumps(meta)), **arrays)
        return path

    @classmethod
    def load(cls, path: str | Path, expect_key: str | None = None) -> "CellTable":
        """Read a table; with `expect_key`, a table built under another key (other data,
        settings or evaluation code) is refused with a BodyxError naming both keys."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                meta = json.loads(str(data["meta"]))
                if meta.get("format") != cls.FORMAT:
                    raise BodyxError(f"{path}: not a {cls.FORMAT} file (format {meta.get('format')!r})")
                arrays = {name: data[name] for name in cls.ARRAYS}
                means = {k.split("/", 1)[1]: data[k] for k in data.files if k.startswith("mean_attribute/")}
        except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
            raise BodyxError(f"{path}: not a readable cell table ({exc})") from None
        table = cls(
            dataset=meta["dataset"],
            attributes=list(meta["attributes"]),
            quantizer=meta["quantizer"],
            grid_shape=tuple(meta["grid_shape"]) if meta["grid_shape"] is not None else None,
            mean_attribute=means,
            excluded_cells=int(meta["excluded_cells"]),
            excluded_visits=int(meta["excluded_visits"]),
            parts={int(k): v for k, v in meta["parts"].items()},
            varying_joints=list(meta["varying_joints"]),
            n_frames=int(meta["n_frames"]),
            params=meta["params"],
            shard_formats=list(meta["shard_formats"]),
            failing=list(meta["failing"]),
            failure_ranges={k: list(v) for k, v in meta["failure_ranges"].items()},
            key=str(meta["key"]),
            **cls._extra_fields(meta),
            **arrays,
        )
        if expect_key is not None and table.key != expect_key:
            raise BodyxError(f"{path}: a stale cell table (built under key {table.key or 'none'}, "
                             f"expected {expect_key}); rebuild it")
        return table


def build_cell_table(dataset: Dataset | str | Path, settings: CellTableSettings, *, progress: bool = True,
                     on_frames: Callable[[int], None] | None = None, key: str = "") -> CellTable:
    """Quantize postures, then stream the frames once into a CellTable.

    The attributes and the truth use the centre region of side `settings.centre`; the
    mean patch kept for the mosaic has side `settings.mean_patch`. Cells with fewer than
    `settings.min_visits` visits are dropped and counted (`excluded_cells`,
    `excluded_visits`). Progress: `on_frames(n)` is called with the frames read since its
    last call (every `PROGRESS_EVERY` frames and at the end), so a caller can feed one bar
    from several processes; without it, `progress` shows this pass's own bar. `key`: the
    cache identity to record (`cell_table_key`; the ablation passes it).
    """
    run = TablePass.open(dataset, settings, settings.centre)
    ds, attrs, cells, region = run.ds, run.attributes, run.cells, run.region
    patch_region = CentreRegion.centred(run.width, run.height, settings.mean_patch)
    moments = AttributeMoments(cells.n, [attr.dim for attr in attrs])
    truth = GroundTruthAccumulator(cells.n, ds.parts, settings.visit_threshold)
    patch_sum = np.zeros((cells.n, patch_region.height, patch_region.width, 3), dtype=np.float64)
    for cell, frame, where in run.visits(moments, progress, on_frames):
        rows = np.array([cell])
        for k, attr in enumerate(attrs):
            value, failed = attr.evaluate(frame, region)
            if not failed:   # a failure policy decides later what a failed visit contributes
                moments.update(k, rows, np.asarray(value, dtype=np.float64)[None])
        truth.update(cell, frame["left_mask"], region, where)
        patch_sum[cell] += patch_region.crop(frame["left_rgb"])

    keep = cells.kept(truth.visits, settings.min_visits)
    counts = truth.visits
    return CellTable(
        **run.table_fields(moments, truth, keep, patch_sum, key),
        cell_ids=cells.ids[keep].astype(np.int64),
        cell_coords=cells.quantizer.cell_coords(cells.ids[keep]),
        cell_centres=cells.quantizer.cell_centres(cells.ids[keep]),
        mean_attribute=dict(zip([a.name for a in attrs], moments.means(keep))),
        excluded_cells=int((~keep).sum()),
        excluded_visits=int(counts[~keep].sum()),
    )


@dataclass
class TablePass:
    """What every table builder starts from, made the same way for each: the dataset, its
    attributes prepared for the region they measure (the centre region, or one patch), and
    the posture cells learnt from the joints column alone; then the one streaming pass
    over the frames and the table fields every builder fills alike."""

    ds: Dataset
    settings: TableSettings
    attributes: list[Attribute]
    cells: PostureCells
    region: CentreRegion

    @classmethod
    def open(cls, dataset: Dataset | str | Path, settings: TableSettings, side: int) -> "TablePass":
        """The dataset opened (unless given open), the attributes made and prepared for the
        centred region of `side` px, the posture cells learnt."""
        ds = dataset if isinstance(dataset, Dataset) else Dataset.open(dataset)
        attrs = settings.make_attributes()
        cells = PostureCells.learn(ds, settings.quantizer, settings.episodes, settings.max_frames)
        region = CentreRegion.centred(int(ds.cameras["width"]), int(ds.cameras["height"]), side)
        for attr in attrs:
            attr.prepare(ds.cameras, region)
        return cls(ds, settings, attrs, cells, region)

    @property
    def width(self) -> int:
        return int(self.ds.cameras["width"])

    @property
    def height(self) -> int:
        return int(self.ds.cameras["height"])

    def visits(self, moments: AttributeMoments, progress: bool,
               on_frames: Callable[[int], None] | None) -> Iterator[tuple[int, dict[str, Any], str]]:
        """`PostureCells.visits` over the columns the attributes and the truth read."""
        columns = sorted({"left_rgb", "left_mask", *(c for a in self.attributes for c in a.columns)})
        return self.cells.visits(self.ds, columns, moments, self.settings.episodes, progress, on_frames)

    def table_fields(self, moments: AttributeMoments, truth: GroundTruthAccumulator, keep: np.ndarray,
                     patch_sum: np.ndarray, key: str) -> dict[str, Any]:
        """The CellTable fields that do not depend on what a row is (a centre cell, a dense
        key), over the rows `keep`. `params`: the settings whole, with every attribute's
        parameters resolved (defaults included), so a table says how it was made; in the
        shape the file holds them (JSON: tuples as lists), so a loaded table equals the
        built one."""
        attrs, quantizer, counts = self.attributes, self.cells.quantizer, truth.visits
        threshold = self.settings.cell_threshold
        return dict(
            dataset=str(self.ds.root),
            attributes=[a.name for a in attrs],
            quantizer=quantizer.config(),
            grid_shape=quantizer.grid_shape,
            counts=counts[keep],
            valid_counts=moments.valid_counts[keep],
            valid_variance=moments.variance()[keep],
            within_variance=moments.within()[keep],
            episode_counts=moments.episode_counts[keep],
            body_share=truth.body_share()[keep],
            is_body=truth.is_body(threshold)[keep],
            dominant_part=truth.dominant_part(threshold)[keep],
            part_share=truth.part_share()[keep],
            mean_patch=np.clip(np.rint(patch_sum[keep] / counts[keep, None, None, None]), 0, 255).astype(np.uint8),
            parts=self.ds.parts,
            varying_joints=list(quantizer.varying_joints or []),
            n_frames=self.cells.n_frames,
            shard_formats=sorted({str(s["format"]) for s in self.ds.shards}),
            failing=[a.name for a in attrs if a.can_fail],
            failure_ranges={a.name: [float(v) for v in a.failure_range()] for a in attrs if a.can_fail},
            key=key,
            params=json.loads(json.dumps({**asdict(self.settings),
                                          "attribute_params": {a.name: a.params for a in attrs}})),
        )


@dataclass
class PostureCells:
    """The posture cells of one dataset (the joints column quantized, before any image is
    read) and the one streaming pass over its frames that every table builder uses."""

    root: str                # the dataset, for messages
    quantizer: Quantizer
    ids: np.ndarray          # (n,) the distinct cell ids, sorted
    frame_cell: np.ndarray   # (frames,) index into `ids` of each frame's cell
    n_frames: int = 0        # frames read by `visits`

    @property
    def n(self) -> int:
        return len(self.ids)

    @classmethod
    def learn(cls, ds: Dataset, quantizer: str | dict[str, Any] | Quantizer,
              episodes: Sequence[int] | None, max_frames: int | None) -> "PostureCells":
        joints = ds.joints(episodes)
        if max_frames is not None:
            joints = joints[:max_frames]
        quant = get_quantizer(quantizer)
        ids, frame_cell = np.unique(quant.fit_transform(joints), return_inverse=True)
        return cls(str(ds.root), quant, ids, frame_cell.reshape(-1))

    def visits(self, ds: Dataset, columns: Sequence[str], moments: AttributeMoments,
               episodes: Sequence[int] | None, progress: bool,
               on_frames: Callable[[int], None] | None) -> Iterator[tuple[int, dict[str, Any], str]]:
        """(cell index, frame, where) for every frame, in order, telling `moments` when a
        new episode (world) begins. Progress: `on_frames(n)` gets the frames read since its
        last call (every `PROGRESS_EVERY` frames and at the end), so a caller can feed one
        bar from several processes; without it, `progress` shows this pass's own bar."""
        total = len(self.frame_cell)
        width, height = int(ds.cameras["width"]), int(ds.cameras["height"])
        n, episode = 0, None
        own_bar = on_frames is None and progress
        with tqdm(total=total, desc=f"cells {ds.name}", unit="frame", file=sys.stderr,
                  disable=not own_bar, leave=False) as bar:
            report = bar.update if on_frames is None else on_frames
            for frame in ds.iter_frames(list(columns), episodes=episodes, max_frames=total):
                if n >= total:
                    break
                where = f"{ds.root} episode {frame['episode']} frame {frame['frame']}"
                if n == 0:
                    _check_shape(frame, width, height, where)
                if frame["episode"] != episode:
                    moments.new_episode()
                    episode = frame["episode"]
                yield int(self.frame_cell[n]), frame, where
                n += 1
                if n % PROGRESS_EVERY == 0:
                    report(PROGRESS_EVERY)
            if n % PROGRESS_EVERY:
                report(n % PROGRESS_EVERY)
            moments.finish()
        if n != total:
            raise BodyxError(f"{ds.root}: the joints column has {total} rows but only {n} frames were read")
        self.n_frames = n

    def kept(self, visits: np.ndarray, min_visits: int) -> np.ndarray:
        """(n,) the cells with >= min_visits visits; none is one BodyxError line."""
        keep = visits >= min_visits
        if not keep.any():
            raise BodyxError(
                f"{self.root}: no posture cell has >= {min_visits} visits ({self.n} cells, {self.n_frames} frames); "
                f"use fewer cells or lower min_visits"
            )
        return keep


def evaluation_code_version() -> str:
    """sha256 (16 hex digits) of the source of every module that decides what a cell table
    holds (TABLE_CODE): attributes, quantizer, ground truth, the pass, the readers, and the
    shared core they rest on (`bodyx/`: the contract, the registry that records parameters).
    A package version number would not change when an attribute does; this does."""
    return code_version(TABLE_CODE, prefix=code_version((".",), root=CORE))


def code_version(names: Sequence[str], prefix: str = "", root: Path = PACKAGE) -> str:
    """sha256 (16 hex digits) of `prefix` and the source of the modules and sub-packages
    `names` (paths relative to `root`, by default this package), in a fixed order."""
    files = sorted(f for name in names
                   for f in ((root / name).rglob("*.py") if (root / name).is_dir() else [root / name]))
    digest = hashlib.sha256(prefix.encode())
    for f in files:
        digest.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def out_of_tree_sources(objects: Sequence[Any]) -> list[Path]:
    """The source files of `objects` (classes, functions) that live outside this package:
    out-of-tree plugins, whose code the in-package versions (TABLE_CODE, SCORING_CODE) do
    not cover."""
    files = {Path(inspect.getfile(o)).resolve() for o in objects}
    return sorted(files - set(PACKAGE.rglob("*.py"))) if files else []


def sources_digest(files: Sequence[Path]) -> str:
    """sha256 (16 hex digits) of the files' paths and contents, in the order given."""
    digest = hashlib.sha256()
    for f in files:
        digest.update(f.as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def plugin_code_version(settings: TableSettings) -> str:
    """sha256 (16 hex digits) of the source files of the table's attributes and quantizer
    that live outside this package (out-of-tree plugins): their code decides the table as
    much as TABLE_CODE does, so a changed plugin must not reuse a cached table."""
    classes = [ATTRIBUTES.get(name) for name in settings.attributes] + [type(get_quantizer(settings.quantizer))]
    return sources_digest(out_of_tree_sources(classes))


def cell_table_key(manifest: dict[str, Any], shard_formats: Sequence[str], settings: TableSettings) -> str:
    """The identity of a table (16 hex digits): the data (every shard's path and sha256,
    the resolved generator config and seed), the shard formats read, the settings (every
    field: `asdict`, so a field added later is covered without more code; the two kinds
    have different fields, so a centre and a dense table never share a key) and the
    evaluation code, a plugin's included. Nothing that varies between two runs over the
    same data enters it (not the manifest's wall-clock totals), so a dataset finished with
    --resume keeps its cache."""
    ident = {
        "shards": sorted((str(s["path"]), str(s["sha256"])) for s in manifest["shards"]
                         if str(s.get("format", "parquet")) in set(shard_formats)),
        "config": manifest.get("config"), "seed": manifest.get("seed"),
        "shard_formats": sorted(shard_formats), "build": asdict(settings),
        "format": TABLE_FORMAT, "code": evaluation_code_version(), "plugins": plugin_code_version(settings),
    }
    return hashlib.sha256(json.dumps(ident, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _check_shape(frame: dict[str, Any], width: int, height: int, where: str) -> None:
    for column in ("left_rgb", "right_rgb", "left_mask"):
        if column in frame and frame[column].shape[:2] != (height, width):
            raise BodyxError(
                f"{where}: {column} is {frame[column].shape[1]}x{frame[column].shape[0]}, "
                f"the manifest's cameras say {width}x{height}"
            )
