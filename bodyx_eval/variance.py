"""Observing variance: per posture cell and attribute, in one streaming pass, then
log-normalized into z.

The paper's sigma_i^2(theta_j) is the variance of attribute i over all visits to cell j;
for a vector attribute, the mean squared distance of the visits to their mean (the
trace of the covariance). It is computed with Welford's update, one frame at a time,
so memory grows with cells x attribute length and never with frames, and the result
equals the batch computation (population variance, ddof = 0) to rounding.

Two choices inside this stage decide verdicts, so both are explicit options here
rather than fixed in the code:

- **the failure policy** (`FAILURE_POLICIES`): what a visit on which an attribute
  could not be measured (a failed stereo match) contributes. The pass keeps the
  moments of the successful visits and the number of failed ones, so every policy is
  derived afterwards from the same pass (`apply_failure_policy`);
- **the normalization** (`NORMALIZATIONS`): how the log variances of different
  attributes are brought to a common scale (`normalize`).
"""

from __future__ import annotations

import numpy as np
from scipy.stats import rankdata

DEFAULT_FLOOR_RATIO = 1e-3
DEFAULT_MIN_VALID = 5

FAILURE_POLICIES = ("zero", "exclude", "random")
"""- `zero`: a failed visit counts as 0 px, "no measurable parallax" (the disparity of a
  point at infinity). Its term grows with the square of the cell's mean disparity, so
  it penalises near surfaces (the body) more than far ones.
- `exclude`: the variance over the successful visits only; a cell with fewer than
  `min_valid` successful visits has no value for that attribute (NaN) and is counted.
- `random`: each failed visit is a uniform draw over the attribute's `failure_range`
  (a naive matcher's answer on a surface it cannot match), drawn reproducibly from a seed.
The share of failed visits is an attribute of its own (`match_failure`, whose observing
variance is f(1 - f)), so "failures add variance" can be tested apart from the values."""

NORMALIZATIONS = ("minmax", "standardize", "rank")
"""How each attribute's log variance l is scaled across cells: `minmax` to [0, 1] (the
paper's "normalized in the logarithmic scale", the default), `standardize` to mean 0 and
standard deviation 1, `rank` to its empirical quantile in [0, 1]."""


class CellWelford:
    """Streaming count, mean (q, M) and sum of squared distances to the mean (q,) per cell.

    Welford (1962): with n visits so far and a new vector x,
        n += 1;  d = x - mean;  mean += d / n;  m2 += d . (x - mean)
    which never subtracts two large sums, so it stays exact where the textbook
    E[x^2] - E[x]^2 loses every digit (e.g. luminance ~200 with variance ~1).
    """

    def __init__(self, n_cells: int, dim: int) -> None:
        self.count = np.zeros(n_cells, dtype=np.int64)
        self.mean = np.zeros((n_cells, dim), dtype=np.float64)
        self.m2 = np.zeros(n_cells, dtype=np.float64)

    def update(self, cell: int, x: np.ndarray) -> None:
        self.count[cell] += 1
        mean = self.mean[cell]
        delta = x - mean
        mean += delta / self.count[cell]
        self.m2[cell] += float(delta @ (x - mean))

    def update_rows(self, rows: np.ndarray, x: np.ndarray) -> None:
        """The same update for many distinct rows at once ((r,) row indices, (r, M) vectors),
        e.g. every patch key of one frame in the dense table."""
        self.count[rows] += 1
        mean = self.mean[rows]
        delta = x - mean
        mean += delta / self.count[rows][:, None]
        self.mean[rows] = mean
        self.m2[rows] += np.einsum("ij,ij->i", delta, x - mean)

    def variance(self) -> np.ndarray:
        """(q,) mean squared distance to the mean (ddof = 0); NaN for a cell never visited."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.count > 0, self.m2 / np.maximum(self.count, 1), np.nan)


class AttributeMoments:
    """Per row (posture cell, or dense key) and attribute: the Welford moments of the
    successful visits, and the within-episode part of their squared distances.

    `within_m2` sums, over episodes, each episode's squared distances to that episode's
    own mean (what varies inside one world: gaze jitter, noise); `episode_counts` counts
    the episodes with a successful visit. Call `new_episode` when the world changes and
    `finish` after the last frame."""

    def __init__(self, n_rows: int, dims: list[int]) -> None:
        self.n_rows, self.dims = n_rows, dims
        self.total = [CellWelford(n_rows, d) for d in dims]
        self._episode: list[CellWelford] = []
        self.within_m2 = np.zeros((n_rows, len(dims)))
        self.episode_counts = np.zeros((n_rows, len(dims)), dtype=np.int64)

    def new_episode(self) -> None:
        self.finish()
        self._episode = [CellWelford(self.n_rows, d) for d in self.dims]

    def finish(self) -> None:
        for k, w in enumerate(self._episode):
            self.within_m2[:, k] += w.m2
            self.episode_counts[:, k] += w.count > 0
        self._episode = []

    def update(self, k: int, rows: np.ndarray, x: np.ndarray) -> None:
        """Successful visits of attribute k to distinct `rows` with vectors (r, M)."""
        self.total[k].update_rows(rows, x)
        self._episode[k].update_rows(rows, x)

    @property
    def valid_counts(self) -> np.ndarray:
        return np.stack([w.count for w in self.total], axis=1)

    def variance(self) -> np.ndarray:
        """(rows, D) sigma^2 over the successful visits (NaN with none)."""
        return np.stack([w.variance() for w in self.total], axis=1)

    def within(self) -> np.ndarray:
        """(rows, D) the within-episode part of sigma^2 (NaN with no successful visit)."""
        n = self.valid_counts
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(n > 0, self.within_m2 / np.maximum(n, 1), np.nan)

    def means(self, keep: np.ndarray) -> list[np.ndarray]:
        """Per attribute, (kept rows, M) the mean of the successful visits (NaN with none)."""
        return [np.where(w.count[keep, None] > 0, w.mean[keep], np.nan) for w in self.total]


def merge_moments(n_a: np.ndarray, mean_a: np.ndarray, m2_a: np.ndarray,
                  n_b: np.ndarray, mean_b: np.ndarray, m2_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(n, m2) of the union of two groups of visits per cell (Chan et al. 1979):
    m2 = m2_a + m2_b + |mean_b - mean_a|^2 n_a n_b / n. Shapes: n (q,), mean (q, M), m2 (q,).
    An empty group (n = 0) contributes nothing, whatever its mean holds."""
    n = n_a + n_b
    mean_a = np.where(n_a[:, None] > 0, mean_a, 0.0)
    mean_b = np.where(n_b[:, None] > 0, mean_b, 0.0)
    gap = ((mean_b - mean_a) ** 2).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cross = np.where(n > 0, gap * n_a * n_b / np.maximum(n, 1), 0.0)
    return n, m2_a + m2_b + cross


def apply_failure_policy(valid_count: np.ndarray, valid_mean: np.ndarray, valid_variance: np.ndarray,
                         failed: np.ndarray, policy: str, value_range: tuple[float, float] | None = None,
                         rng: np.random.Generator | None = None,
                         min_valid: int = DEFAULT_MIN_VALID) -> np.ndarray:
    """(q,) observing variance of one attribute under a failure policy.

    valid_count, valid_variance (q,), valid_mean (q, M): the moments of the successful
    visits; failed (q,): the number of failed visits. With no failures every policy
    gives the plain variance. `random` needs `value_range` and `rng`.
    """
    if policy not in FAILURE_POLICIES:
        raise ValueError(f"failure policy must be one of {', '.join(FAILURE_POLICIES)}, got {policy!r}")
    valid_count = np.asarray(valid_count, dtype=np.int64)
    failed = np.asarray(failed, dtype=np.int64)
    valid_m2 = np.where(valid_count > 0, np.nan_to_num(valid_variance) * valid_count, 0.0)
    if policy == "exclude":
        return np.where(valid_count >= min_valid, np.where(valid_count > 0, valid_m2 / np.maximum(valid_count, 1), 0.0),
                        np.nan)
    dim = valid_mean.shape[1]
    if policy == "zero":
        fill_mean, fill_m2 = np.zeros((len(failed), dim)), np.zeros(len(failed))
    else:
        if value_range is None or rng is None:
            raise ValueError("the 'random' failure policy needs the attribute's value_range and a random generator")
        low, high = value_range
        fill_mean, fill_m2 = np.zeros((len(failed), dim)), np.zeros(len(failed))
        for cell in np.flatnonzero(failed):
            draws = rng.uniform(low, high, size=(int(failed[cell]), dim))
            fill_mean[cell] = draws.mean(axis=0)
            fill_m2[cell] = ((draws - fill_mean[cell]) ** 2).sum()
    n, m2 = merge_moments(valid_count, valid_mean, valid_m2, failed, fill_mean, fill_m2)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, m2 / np.maximum(n, 1), np.nan)


def normalize(variance: np.ndarray, method: str = "minmax", floor_ratio: float = DEFAULT_FLOOR_RATIO) -> np.ndarray:
    """z (q, D): each column (attribute) log-scaled, then scaled across cells by `method`.

    For attribute i over the cells j with a value (NaN cells stay NaN):
        eps_i  = floor_ratio * median_j { sigma_ij^2 : sigma_ij^2 > 0 }
        l_ij   = log10(sigma_ij^2 + eps_i)
    then `minmax`: (l - min l) / (max l - min l); `standardize`: (l - mean l) / std l;
    `rank`: (rank of l - 1) / (cells - 1), ties averaged. The floor eps_i keeps a cell
    whose attribute never changed (variance exactly 0) from sitting at log 0 = -inf and
    squashing every other cell into one end of the range; relative to the attribute's
    own median it is unit-free. A column whose cells all have the same value maps to 0;
    a column with no positive variance is all 0.
    """
    if method not in NORMALIZATIONS:
        raise ValueError(f"normalization must be one of {', '.join(NORMALIZATIONS)}, got {method!r}")
    variance = np.asarray(variance, dtype=np.float64)
    if variance.ndim != 2:
        raise ValueError(f"variance must be (cells, attributes), got shape {variance.shape}")
    if (variance < 0).any() or np.isinf(variance).any():
        raise ValueError("variance must be non-negative (NaN = no value)")
    z = np.full_like(variance, np.nan)
    for i in range(variance.shape[1]):
        has = ~np.isnan(variance[:, i])
        column = variance[has, i]
        z[has, i] = 0.0
        positive = column[column > 0]
        if positive.size == 0:
            continue
        logged = np.log10(column + floor_ratio * np.median(positive))
        if np.ptp(logged) == 0:
            continue
        if method == "minmax":
            z[has, i] = (logged - logged.min()) / np.ptp(logged)
        elif method == "standardize":
            z[has, i] = (logged - logged.mean()) / logged.std()
        else:
            z[has, i] = (rankdata(logged) - 1) / max(len(logged) - 1, 1)
    return z

