"""Observing variance: per posture cell and attribute, in one streaming pass, then log-normalized.

The paper's sigma_i^2(theta_j) is the variance of attribute i over all visits to cell j;
for a vector attribute, the mean squared distance of the visits to their mean (the
trace of the covariance). It is computed with Welford's update, one frame at a time,
so memory grows with cells x attribute length and never with frames, and the result
equals the batch computation (population variance, ddof = 0) to rounding.
"""

from __future__ import annotations

import numpy as np

DEFAULT_FLOOR_RATIO = 1e-3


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

    def variance(self) -> np.ndarray:
        """(q,) mean squared distance to the mean (ddof = 0); NaN for a cell never visited."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.count > 0, self.m2 / np.maximum(self.count, 1), np.nan)


def log_normalize(variance: np.ndarray, floor_ratio: float = DEFAULT_FLOOR_RATIO) -> np.ndarray:
    """z (q, D): each column (attribute) log-scaled, then min-max scaled to [0, 1] across cells.

    For attribute i over the cells j:
        eps_i  = floor_ratio * median_j { sigma_ij^2 : sigma_ij^2 > 0 }
        l_ij   = log10(sigma_ij^2 + eps_i)
        z_ij   = (l_ij - min_j l_ij) / (max_j l_ij - min_j l_ij)
    The floor eps_i keeps a cell whose attribute never changed (variance exactly 0, e.g.
    disparity that failed on every visit) from sitting at log 0 = -inf and squashing all
    other cells into one end of the range; relative to the attribute's own median it
    is unit-free, so it treats every attribute alike (default: three decades below the
    median). Min-max to [0, 1] gives every attribute the same range, which the
    paper's "normalized in the logarithmic scale" asks for. A column whose cells all
    have the same value maps to 0; a column with no positive variance is all 0.
    """
    variance = np.asarray(variance, dtype=np.float64)
    if variance.ndim != 2:
        raise ValueError(f"variance must be (cells, attributes), got shape {variance.shape}")
    if np.isnan(variance).any() or (variance < 0).any():
        raise ValueError("variance must be finite and non-negative")
    z = np.zeros_like(variance)
    for i in range(variance.shape[1]):
        column = variance[:, i]
        positive = column[column > 0]
        if positive.size == 0:
            continue
        logged = np.log10(column + floor_ratio * np.median(positive))
        span = logged.max() - logged.min()
        if span > 0:
            z[:, i] = (logged - logged.min()) / span
    return z
