"""Statistics over datasets (seeds): intervals, distributions, exact tests, multiplicity.

Every function ignores NaN (an undefined per-dataset value) and is deterministic: the
resamples and Monte-Carlo sign vectors come from fixed seeds, cached per sample size, so
the same values always give the same numbers, and every metric of a group with the
same number of defined values is resampled with the same indices.

- `bootstrap_ci`: mean and percentile bootstrap interval of the mean (bodyx_eval.metrics
  .mean_and_ci is this function). Bounded: it never leaves [min, max] of the values.
- `describe`: median, min and max, to show the distribution beside the mean.
- `sign_flip_p`: one-sided exact sign-flip (Fisher–Pitman) permutation test of the mean
  against a threshold.
- `holm`, `bh`: adjusted p-values of a family (statsmodels' multipletests).
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np
from statsmodels.stats.multitest import multipletests

BOOTSTRAP_RESAMPLES = 4000
BOOTSTRAP_SEED = 20041
SIGN_FLIP_EXACT_MAX_N = 16
"""Up to this many values `sign_flip_p` enumerates all 2^n sign vectors."""
SIGN_FLIP_RESAMPLES = 20_000
SIGN_FLIP_SEED = 20042
TIE_TOLERANCE = 1e-12
ALTERNATIVES = ("greater", "less")


def _defined(values) -> np.ndarray:
    v = np.asarray(values, dtype=np.float64).ravel()
    return v[~np.isnan(v)]


@lru_cache(maxsize=64)
def bootstrap_indices(n: int) -> np.ndarray:
    """The (BOOTSTRAP_RESAMPLES, n) matrix of resample indices for a sample of n values:
    row b is the b-th resample, drawn with replacement from np.random.default_rng(
    BOOTSTRAP_SEED). Cached and read-only."""
    if n < 1:
        raise ValueError(f"a resample needs at least one value, got n = {n}")
    idx = np.random.default_rng(BOOTSTRAP_SEED).integers(0, n, size=(BOOTSTRAP_RESAMPLES, n))
    idx.setflags(write=False)
    return idx


@lru_cache(maxsize=64)
def _bootstrap_weights(n: int) -> np.ndarray:
    """(BOOTSTRAP_RESAMPLES, n): how often resample b draws value i, over n, so that
    `weights @ v` are the resampled means (one matrix product instead of indexing)."""
    idx = bootstrap_indices(n)
    weights = np.zeros((BOOTSTRAP_RESAMPLES, n))
    np.add.at(weights, (np.repeat(np.arange(BOOTSTRAP_RESAMPLES), n), idx.ravel()), 1.0)
    weights /= n
    weights.setflags(write=False)
    return weights


def _percentiles(sorted_values: np.ndarray, q: np.ndarray) -> np.ndarray:
    """numpy.percentile(method="linear") of already sorted values, same arithmetic."""
    pos = q / 100.0 * (sorted_values.size - 1)
    lo = np.floor(pos).astype(np.intp)
    hi = np.minimum(lo + 1, sorted_values.size - 1)
    a, b, t = sorted_values[lo], sorted_values[hi], pos - lo
    return np.where(t >= 0.5, b - (b - a) * (1 - t), a + (b - a) * t)


def bootstrap_ci(values, confidence: float = 0.95) -> tuple[float, float, float, int]:
    """(mean, low, high, n) over datasets (seeds), ignoring NaN (undefined) values.

    The interval is the seed-level percentile bootstrap of the mean: the B =
    BOOTSTRAP_RESAMPLES means of resamples of the n values drawn with replacement (the
    fixed index matrix `bootstrap_indices(n)`), and their (1 − confidence)/2 and
    (1 + confidence)/2 percentiles (numpy's linear interpolation).
    Why: the metrics are bounded (balanced accuracy, recall, AUROC, shares in [0, 1]),
    and a mean of resampled values can never leave [min, max] of the values, so neither
    can this interval: it never leaves a metric's range, as a normal-theory interval
    near 0 or 1 does. What it costs: at small n the percentile bootstrap under-covers
    (the resampled means cannot reach beyond the observed values). At n = 3 seeds and
    95 % it is the seeds' range itself (a resample of three copies of the lowest value
    has probability 1/27 > 2.5 %), which holds the mean of a symmetric distribution only
    75 % of the time whatever `confidence` says; at n = 10 normal values a 95 % interval
    covers about 90 %. Read it as a description of the spread over seeds, not as a
    test: the claim verdicts (bodyx_eval.report.claims) and the ceiling comparisons
    (bodyx_eval.ablation.compare_with_ceiling) use the exact `sign_flip_p` for that
    reason.
    Fewer than 2 values give no interval (NaN bounds); identical values give a
    zero-width one. A paired difference between two configurations run on the same
    seeds is just the interval of the per-seed differences.
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    v = _defined(values)
    n = int(v.size)
    if n == 0:
        return float("nan"), float("nan"), float("nan"), 0
    # a mean of values in [min, max] lies in [min, max]; the clips only remove rounding
    lo, hi = float(v.min()), float(v.max())
    mean = min(max(float(v.mean()), lo), hi)
    if n < 2:
        return mean, float("nan"), float("nan"), n
    if lo == hi:
        return lo, lo, lo, n
    means = np.sort(_bootstrap_weights(n) @ v)
    low, high = _percentiles(means, np.array([50.0 * (1.0 - confidence), 50.0 * (1.0 + confidence)]))
    return mean, min(max(float(low), lo), hi), min(max(float(high), lo), hi), n


def describe(values) -> tuple[float, float, float]:
    """(median, min, max) of the values, ignoring NaN; all NaN without a defined value."""
    v = _defined(values)
    if v.size == 0:
        return float("nan"), float("nan"), float("nan")
    return float(np.median(v)), float(v.min()), float(v.max())


@lru_cache(maxsize=SIGN_FLIP_EXACT_MAX_N + 8)
def sign_vectors(n: int) -> np.ndarray:
    """The sign vectors of `sign_flip_p` for n values, as a (rows, n) matrix of ±1:
    all 2^n for n ≤ SIGN_FLIP_EXACT_MAX_N (row 0 the observed all-plus one), else the
    observed all-plus vector followed by SIGN_FLIP_RESAMPLES random ones from
    np.random.default_rng(SIGN_FLIP_SEED). Cached and read-only."""
    if n < 1:
        raise ValueError(f"a sign-flip test needs at least one value, got n = {n}")
    if n <= SIGN_FLIP_EXACT_MAX_N:
        bits = (np.arange(2 ** n)[:, None] >> np.arange(n)) & 1
        signs = 1.0 - 2.0 * bits
    else:
        drawn = np.random.default_rng(SIGN_FLIP_SEED).integers(0, 2, size=(SIGN_FLIP_RESAMPLES, n))
        signs = np.vstack([np.ones((1, n)), 1.0 - 2.0 * drawn])
    signs.setflags(write=False)
    return signs


def sign_flip_p(values, threshold: float = 0.0, alternative: str = "greater") -> float:
    """One-sided p-value of the exact sign-flip (Fisher–Pitman) permutation test of the
    mean of d_i = values_i − threshold, ignoring NaN.

    H0: the d_i are symmetric about 0 (each sign equally likely, independently).
    p = #{s : mean(s_i d_i) ≥ mean(d_i)} / 2^n over all sign vectors s ∈ {−1, +1}^n for
    alternative "greater" (≤ for "less"), ties within TIE_TOLERANCE counting as
    reached. Exact for n ≤ SIGN_FLIP_EXACT_MAX_N; above, the share among the observed
    vector and SIGN_FLIP_RESAMPLES Monte-Carlo sign vectors from a fixed seed. The
    smallest attainable p is 2^−n: 1/8 at n = 3, 1/1024 at n = 10, so three seeds can
    never reach p < 0.05. NaN without a defined value. Equal to
    scipy.stats.permutation_test((d,), np.mean, permutation_type="samples",
    n_resamples=np.inf, alternative=alternative) (tests/test_stats.py).
    """
    if alternative not in ALTERNATIVES:
        raise ValueError(f"alternative must be one of {ALTERNATIVES}, got {alternative!r}")
    d = _defined(values) - float(threshold)
    n = int(d.size)
    if n == 0:
        return float("nan")
    observed = float(d.mean())
    null = sign_vectors(n) @ d / n
    if alternative == "greater":
        hits = int(np.count_nonzero(null >= observed - TIE_TOLERANCE))
    else:
        hits = int(np.count_nonzero(null <= observed + TIE_TOLERANCE))
    return hits / null.size


def _adjusted(pvalues, method: str) -> np.ndarray:
    p = np.asarray(pvalues, dtype=np.float64)
    out = np.full(p.shape, np.nan)
    defined = ~np.isnan(p)
    if defined.any():
        out[defined] = multipletests(p[defined], method=method)[1]
    return out


def holm(pvalues) -> np.ndarray:
    """Holm's step-down adjusted p-values (family-wise error rate), via statsmodels'
    multipletests(method="holm"). NaN entries stay NaN and are not in the family."""
    return _adjusted(pvalues, "holm")


def bh(pvalues) -> np.ndarray:
    """Benjamini–Hochberg adjusted p-values (false discovery rate), via statsmodels'
    multipletests(method="fdr_bh"). NaN entries stay NaN and are not in the family."""
    return _adjusted(pvalues, "fdr_bh")
