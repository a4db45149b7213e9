"""Observing variance: per posture cell and attribute, in one streaming pass, then
log-normalized into z.

The paper's sigma_i^2(theta_j) is the variance of attribute i over all visits to cell j;
for a vector attribute, the mean squared distance of the visits to their mean (the
trace of the covariance). It is computed with Welford's update, one frame at a time,
so memory grows with cells x attribute length and never with frames, and the result
equals the batch computation (population variance, ddof = 0) to rounding.

Two choices inside this stage decide verdicts, so both are explicit options here
rather than fixed in the code:

- **the failure policy** (`FAILURE_POLICIES`, or `random@W`; `parse_failure_policy`):
  what a visit on which an attribute could not be measured (a failed stereo match)
  contributes. The pass keeps the moments of the successful visits and the number of
  failed ones, so every policy is derived afterwards from the same pass, in closed form
  and without drawing any random number (`apply_failure_policy`);
- **the normalization** (`NORMALIZATIONS`): how the log variances of different
  attributes are brought to a common scale (`normalize`).
"""

from __future__ import annotations

import math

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
- `random`: each failed visit stands for a uniform value over the attribute's
  `failure_range` [a, b] (a naive matcher's answer on a surface it cannot match). Nothing
  is drawn: the policy's variance is the expected value, over such draws, of the observing
  variance (`apply_failure_policy` gives the closed form), so it has no draw noise and
  needs no seed.
- `random@W` (not in the default set; W > 0 px, e.g. `random@16`): the same with each
  failure uniform on [a, a + W], a the failure range's low end (0 px for disparity).
  `random` is `random@(b - a)`; as W -> 0 every failure sits at a, which for a = 0 is `zero`.
The share of failed visits is an attribute of its own (`match_failure`, whose observing
variance is f(1 - f)), so "failures add variance" can be tested apart from the values."""

FAILURE_POLICY_FORMAT = "zero, exclude, random or random@W with W > 0 px"


def parse_failure_policy(text: object) -> tuple[str, float | None]:
    """(kind, width) of a failure policy string: ("zero", None), ("exclude", None),
    ("random", None) (width = the whole failure range) or ("random", W) for `random@W`,
    W a finite number > 0 (px for disparity). Anything else is a ValueError naming it."""
    if isinstance(text, str):
        if text in FAILURE_POLICIES:
            return text, None
        kind, at, width = text.partition("@")
        if kind == "random" and at and width == width.strip():
            try:
                w = float(width)
            except ValueError:
                w = math.nan
            if math.isfinite(w) and w > 0:
                return kind, w
    raise ValueError(f"failure policy must be {FAILURE_POLICY_FORMAT}, got {text!r}")


def is_failure_policy(text: object) -> bool:
    """Whether `parse_failure_policy` accepts `text`."""
    try:
        parse_failure_policy(text)
    except ValueError:
        return False
    return True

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
                         min_valid: int = DEFAULT_MIN_VALID) -> np.ndarray:
    """(q,) observing variance of one attribute under a failure policy (population
    variance, ddof 0).

    valid_count, valid_variance (q,), valid_mean (q, M): the moments of the successful
    visits; failed (q,): the number of failed visits. With no failures every policy
    gives the plain variance. `random` and `random@W` need `value_range` = (a, b), the
    attribute's failure range.

    `random` / `random@W` are expected moments, not draws. A cell with n_v valid visits
    (mean m_v, sum of squared distances SS_v) and n_f failures, each failure an
    independent uniform vector on [a, a + W]^M (W = b - a for `random`), i.e. of mean
    mu = a + W/2 and variance s^2 = W^2/12 per component; N = n_v + n_f. Since
    E[sum |x_i - xbar|^2] = sum tr Var(x_i) - N tr Var(xbar) + sum |E x_i - Ebar|^2:

        E[SS] = SS_v + n_v |m_v - Ebar|^2 + n_f |mu - Ebar|^2 + n_f M s^2 (1 - 1/N),
        Ebar  = (n_v m_v + n_f mu) / N,

    and the policy's variance is E[SS] / N. The first three terms are the merge
    (`merge_moments`) of the valid visits with n_f visits all at mu, so it is computed
    as that merge with the failures' own sum of squares n_f M s^2 (1 - 1/N).
    """
    kind, width = parse_failure_policy(policy)
    valid_count = np.asarray(valid_count, dtype=np.int64)
    failed = np.asarray(failed, dtype=np.int64)
    valid_m2 = np.where(valid_count > 0, np.nan_to_num(valid_variance) * valid_count, 0.0)
    if kind == "exclude":
        return np.where(valid_count >= min_valid, np.where(valid_count > 0, valid_m2 / np.maximum(valid_count, 1), 0.0),
                        np.nan)
    dim = valid_mean.shape[1]
    if kind == "zero":
        fill_mean, fill_m2 = np.zeros((len(failed), dim)), np.zeros(len(failed))
    else:
        if value_range is None:
            raise ValueError(f"the {policy!r} failure policy needs the attribute's value_range (its failure range)")
        low, high = (float(v) for v in value_range)
        if not high >= low:
            raise ValueError(f"failure range must have low <= high, got {value_range!r}")
        if width is None:
            width = high - low
        total = valid_count + failed
        fill_mean = np.full((len(failed), dim), low + width / 2)
        fill_m2 = failed * dim * (width ** 2 / 12) * (1.0 - 1.0 / np.maximum(total, 1))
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

