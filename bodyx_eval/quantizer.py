"""Posture cells: joint vector -> cell id.

The robot is not told which joints move its camera (docs/METHOD.md), so a quantizer only
ever sees the uninterpreted joint matrix (frames x N). It finds the joints that vary in
the data itself and quantizes those; constant joints (the arm held still) are ignored
because every cell would share their single value anyway.

    q = get_quantizer("grid")            # or {"name": "kmeans", "k": 100}; "kmeans": k from the frames
    cells = q.fit_transform(joints)      # (n,) int cell id per frame
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, ClassVar, Sequence

import numpy as np

from bodyx.registry import Registry, init_params
from bodyx_eval.errors import BodyxError

DEFAULT_VARYING_TOL = 1e-2  # rad: a joint whose observed range is smaller is held still


def detect_varying(joints: np.ndarray, tol: float = DEFAULT_VARYING_TOL) -> list[int]:
    """Indices of the joints whose observed range (max - min over all frames) exceeds `tol`.

    The range, not the standard deviation, so a joint that moves rarely still counts;
    `tol` only has to exceed encoder noise on a joint that is held still.
    """
    joints = _as_joint_matrix(joints)
    if len(joints) == 0:
        raise BodyxError("quantizer: no frames to learn posture cells from")
    spread = joints.max(axis=0) - joints.min(axis=0)
    varying = [int(j) for j in np.flatnonzero(spread > tol)]
    if not varying:
        raise BodyxError(f"quantizer: no joint varies by more than {tol} rad; there is no posture to quantize")
    return varying


def _as_joint_matrix(joints: np.ndarray) -> np.ndarray:
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 2:
        raise BodyxError(f"quantizer: expected a (frames, joints) matrix, got shape {joints.shape}")
    if not np.isfinite(joints).all():
        raise BodyxError("quantizer: the joint matrix contains NaN or infinite values")
    return joints


QUANTIZERS: Registry[type["Quantizer"]] = Registry("quantizer", BodyxError)
register_quantizer = QUANTIZERS.register   # class decorator: `get_quantizer` finds `cls` under `cls.name`


def _is_count(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool) \
        and bool(np.isfinite(value))


class Quantizer(ABC):
    """Learns posture cells from a joint matrix; maps joint vectors to integer cell ids."""

    name: ClassVar[str]
    # what `fit` learns, recorded by `config` after the parameters and re-learned (never
    # passed back) when a quantizer is rebuilt from a config
    fitted: ClassVar[tuple[str, ...]] = ()

    def __init__(self, varying_tol: float = DEFAULT_VARYING_TOL) -> None:
        if not (_is_number(varying_tol) and varying_tol >= 0):
            raise BodyxError(f"{self.name} quantizer: varying_tol must be a number >= 0 (rad), got {varying_tol!r}")
        self.varying_tol = varying_tol
        self.varying_joints: list[int] | None = None

    def fit(self, joints: np.ndarray) -> "Quantizer":
        joints = _as_joint_matrix(joints)
        self.varying_joints = detect_varying(joints, self.varying_tol)
        self._fit(joints[:, self.varying_joints])
        return self

    def transform(self, joints: np.ndarray) -> np.ndarray:
        """(n,) int64 cell id of each joint vector."""
        if self.varying_joints is None:
            raise RuntimeError(f"quantizer '{self.name}': fit before transform")
        joints = _as_joint_matrix(joints)
        return self._transform(joints[:, self.varying_joints])

    def fit_transform(self, joints: np.ndarray) -> np.ndarray:
        return self.fit(joints).transform(joints)

    @property
    def grid_shape(self) -> tuple[int, ...] | None:
        """Bins per varying joint for a grid; None for quantizers without a grid."""
        return None

    @abstractmethod
    def _fit(self, varying: np.ndarray) -> None: ...

    @abstractmethod
    def _transform(self, varying: np.ndarray) -> np.ndarray: ...

    @abstractmethod
    def cell_coords(self, cell_ids: np.ndarray) -> np.ndarray:
        """(q, J) int grid index per varying joint ((q, 0) when there is no grid)."""

    @abstractmethod
    def cell_centres(self, cell_ids: np.ndarray) -> np.ndarray:
        """(q, J) float joint values (rad) at the centre of each cell, varying joints only."""

    def config(self) -> dict[str, Any]:
        """Everything needed to rebuild the fitted quantizer, as JSON-able data: its name, its
        `__init__` parameters (bodyx.registry.init_params) and what it learned (`fitted`)."""
        learned = {key: _jsonable(getattr(self, key)) for key in ("varying_joints", *self.fitted)}
        return {"name": self.name, **init_params(self), **learned}


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    return list(value) if isinstance(value, tuple) else value


@register_quantizer
class GridQuantizer(Quantizer):
    """A uniform grid over the observed range of every varying joint (the paper's pan x tilt grid).

    `bins` is one count for every varying joint or one per varying joint (in joint
    order); alternatively `cell_width` (rad) sets each joint's bins to
    ceil(range / cell_width), so that cells are square in joint space. The grid spans
    [min, max] of the data; values outside (new data) fall into the edge cells.
    Cell id = row-major index (numpy ravel_multi_index) of the per-joint bin indices.
    """

    name = "grid"
    fitted = ("grid_shape", "lower", "upper")

    def __init__(
        self,
        bins: int | Sequence[int] = 12,
        cell_width: float | None = None,
        varying_tol: float = DEFAULT_VARYING_TOL,
    ) -> None:
        super().__init__(varying_tol)
        if cell_width is not None and not (_is_number(cell_width) and cell_width > 0):
            raise BodyxError(f"grid quantizer: cell_width must be a number > 0 (rad), got {cell_width!r}")
        counts = [bins] if _is_count(bins) else list(bins) if isinstance(bins, (list, tuple)) else None
        if not counts or not all(_is_count(b) and b >= 1 for b in counts):
            raise BodyxError(f"grid quantizer: bins must be a positive integer or a list of them, got {bins!r}")
        self.bins = bins if isinstance(bins, (int, np.integer)) else [int(b) for b in bins]
        self.cell_width = cell_width
        self.lower: np.ndarray | None = None
        self.upper: np.ndarray | None = None
        self._shape: tuple[int, ...] | None = None

    def _fit(self, varying: np.ndarray) -> None:
        self.lower, self.upper = varying.min(axis=0), varying.max(axis=0)
        n = varying.shape[1]
        if self.cell_width is not None:
            shape = [max(1, int(np.ceil((hi - lo) / self.cell_width))) for lo, hi in zip(self.lower, self.upper)]
        elif isinstance(self.bins, (int, np.integer)):
            shape = [int(self.bins)] * n
        else:
            if len(self.bins) != n:
                raise BodyxError(
                    f"grid quantizer: {len(self.bins)} bin counts given but {n} joints vary "
                    f"(joint indices {self.varying_joints})"
                )
            shape = list(self.bins)
        self._shape = tuple(shape)

    def _bin_indices(self, varying: np.ndarray) -> np.ndarray:
        assert self.lower is not None and self.upper is not None and self._shape is not None
        shape = np.array(self._shape)
        scaled = (varying - self.lower) / (self.upper - self.lower) * shape
        return np.clip(np.floor(scaled).astype(np.int64), 0, shape - 1)

    def _transform(self, varying: np.ndarray) -> np.ndarray:
        idx = self._bin_indices(varying)
        return np.ravel_multi_index(tuple(idx.T), self._shape).astype(np.int64)

    @property
    def grid_shape(self) -> tuple[int, ...] | None:
        return self._shape

    def cell_coords(self, cell_ids: np.ndarray) -> np.ndarray:
        assert self._shape is not None
        coords = np.unravel_index(np.asarray(cell_ids, dtype=np.int64), self._shape)
        return np.stack(coords, axis=1).astype(np.int64).reshape(-1, len(self._shape))

    def cell_centres(self, cell_ids: np.ndarray) -> np.ndarray:
        assert self.lower is not None and self.upper is not None
        coords = self.cell_coords(cell_ids)
        width = (self.upper - self.lower) / np.array(self._shape)
        return self.lower + (coords + 0.5) * width


@register_quantizer
class KMeansQuantizer(Quantizer):
    """A learned codebook: k-means (scikit-learn, k-means++ init, seeded) on the varying joints.

    The cells follow where the robot actually looked, so no cell is empty by
    construction, but cells have no grid layout (`grid_shape` is None and `cell_coords`
    is (q, 0)); `cell_centres` gives the codebook vectors.

    `k` None (the default) chooses k from the number of frames n: k = clamp(floor(n /
    visits_per_cell), 2, MAX_AUTO_K). Then the expected visits of a cell, n / k, are at
    least `visits_per_cell` (twice the tables' default min_visits of 5, so a cell is
    dropped only when it gets less than half of its expected share of the frames), and
    never more than MAX_AUTO_K = 144 cells, the default 12 x 12 grid's count, which a
    dataset of 1,440 frames or more gets (the `paper` preset's 3,600 do). Only as many
    varying joints as there are: with the arm moving (6 joints) a 12-bin grid would have
    12^6 ≈ 3e6 cells, so far more cells than frames that none is visited 5 times.
    """

    MAX_AUTO_K = 144

    name = "kmeans"
    fitted = ("centres",)

    def __init__(self, k: int | None = None, seed: int = 0, n_init: int = 4, visits_per_cell: int = 10,
                 varying_tol: float = DEFAULT_VARYING_TOL) -> None:
        super().__init__(varying_tol)
        checks = [("seed", seed, 0), ("n_init", n_init, 1), ("visits_per_cell", visits_per_cell, 1)]
        for what, value, least in ([("k", k, 2)] if k is not None else []) + checks:
            if not (_is_count(value) and value >= least):
                raise BodyxError(f"kmeans quantizer: {what} must be an integer >= {least}"
                                 f"{' (or null: chosen from the frames)' if what == 'k' else ''}, got {value!r}")
        self.k = None if k is None else int(k)
        self.seed, self.n_init, self.visits_per_cell = int(seed), int(n_init), int(visits_per_cell)
        self.centres: np.ndarray | None = None
        self._model: Any = None

    def cells_for(self, n_frames: int) -> int:
        """The number of cells fitted to `n_frames` frames: `k`, or when it is None the rule
        of the class docstring."""
        if self.k is not None:
            return self.k
        return int(min(self.MAX_AUTO_K, max(2, n_frames // self.visits_per_cell)))

    def _fit(self, varying: np.ndarray) -> None:
        from sklearn.cluster import KMeans

        k = self.cells_for(len(varying))
        if len(varying) < k:
            given = "given" if self.k is not None else "at least 2"
            raise BodyxError(f"kmeans quantizer: k={k} cells ({given}) but only {len(varying)} frames; "
                             f"give a smaller k or leave it out to choose it from the frames")
        self._model = KMeans(n_clusters=k, n_init=self.n_init, random_state=self.seed).fit(varying)
        self.centres = self._model.cluster_centers_

    def _transform(self, varying: np.ndarray) -> np.ndarray:
        return self._model.predict(varying).astype(np.int64)

    def cell_coords(self, cell_ids: np.ndarray) -> np.ndarray:
        return np.zeros((len(np.asarray(cell_ids)), 0), dtype=np.int64)

    def cell_centres(self, cell_ids: np.ndarray) -> np.ndarray:
        assert self.centres is not None
        return self.centres[np.asarray(cell_ids, dtype=np.int64)]


def get_quantizer(spec: str | dict[str, Any] | Quantizer = "grid") -> Quantizer:
    """A quantizer from a name, a {"name": ..., **params} dict, or an instance (returned as is)."""
    if isinstance(spec, Quantizer):
        return spec
    params = dict(spec) if isinstance(spec, dict) else {"name": spec}
    name = params.pop("name", "grid")
    for learned in ("varying_joints", *QUANTIZERS.get(name).fitted):
        params.pop(learned, None)  # a saved config() carries fitted values; they are re-learned
    return QUANTIZERS.create(name, **params)
