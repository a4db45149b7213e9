"""Streaming observing variance equals numpy's batch result; log-normalization as documented."""

from __future__ import annotations

import numpy as np
import pytest

from bodyx_eval.variance import CellWelford, apply_failure_policy, merge_moments, normalize


@pytest.mark.parametrize("dim", [1, 2, 64])
def test_streaming_variance_equals_numpy_batch(dim):
    rng = np.random.default_rng(dim)
    n_cells, n = 7, 900
    cells = rng.integers(0, n_cells - 1, n)  # the last cell is never visited
    # A large offset with a small spread: the case where E[x^2] - E[x]^2 would fail.
    x = 1e4 + rng.normal(0, 1, (n, dim)) * rng.uniform(0.01, 10, n_cells)[cells, None]
    acc = CellWelford(n_cells, dim)
    for c, v in zip(cells, x):
        acc.update(int(c), v)
    var = acc.variance()
    for c in range(n_cells - 1):
        batch = x[cells == c]
        expected = np.mean(np.sum((batch - batch.mean(axis=0)) ** 2, axis=1))
        assert var[c] == pytest.approx(expected, rel=1e-9)
        assert var[c] == pytest.approx(np.var(batch, axis=0).sum(), rel=1e-9)
        np.testing.assert_allclose(acc.mean[c], batch.mean(axis=0), rtol=1e-12)
        assert acc.count[c] == len(batch)
    assert np.isnan(var[-1]) and acc.count[-1] == 0


def test_a_single_visit_has_zero_variance():
    acc = CellWelford(1, 3)
    acc.update(0, np.array([1.0, 2.0, 3.0]))
    assert acc.variance()[0] == 0.0


def test_minmax_follows_the_documented_formula():
    variance = np.array([[0.0, 5.0], [1e-2, 5.0], [1.0, 5.0], [100.0, 5.0]])
    z = normalize(variance, "minmax", floor_ratio=1e-3)
    eps = 1e-3 * np.median([1e-2, 1.0, 100.0])
    logged = np.log10(variance[:, 0] + eps)
    np.testing.assert_allclose(z[:, 0], (logged - logged.min()) / (logged.max() - logged.min()))
    np.testing.assert_array_equal(z[:, 1], 0.0)  # a constant column carries no ordering
    assert z[:, 0].min() == 0.0 and z[:, 0].max() == 1.0
    assert np.all(np.diff(z[:, 0]) > 0)  # monotonic in the variance


@pytest.mark.parametrize("method", ["minmax", "standardize", "rank"])
def test_every_normalization_is_per_attribute_scale_free_and_monotonic(method):
    rng = np.random.default_rng(0)
    variance = rng.lognormal(0, 2, (50, 3))
    z = normalize(variance, method)
    scaled = normalize(variance * np.array([1.0, 1e6, 1e-6]), method)
    np.testing.assert_allclose(z, scaled, atol=1e-9)
    np.testing.assert_allclose(normalize(variance[:, [2, 0]], method), z[:, [2, 0]])
    order = np.argsort(variance[:, 0])
    assert np.all(np.diff(z[order, 0]) > 0)


def test_standardize_and_rank_have_their_documented_scales():
    variance = np.random.default_rng(1).lognormal(0, 1, (40, 2))
    z = normalize(variance, "standardize")
    np.testing.assert_allclose(z.mean(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(z.std(axis=0), 1.0)
    r = normalize(variance, "rank")
    np.testing.assert_allclose(np.sort(r[:, 0]), np.linspace(0, 1, 40))


def test_normalize_keeps_no_value_cells_out_of_the_scale():
    variance = np.array([[1.0], [np.nan], [100.0], [10.0]])
    z = normalize(variance, "minmax")
    assert np.isnan(z[1, 0])
    np.testing.assert_allclose(z[[0, 2], 0], [0.0, 1.0])


def test_normalize_refuses_invalid_variances():
    with pytest.raises(ValueError):
        normalize(np.array([[-1.0]]))
    with pytest.raises(ValueError):
        normalize(np.array([[1.0]]), "zscore")
    np.testing.assert_array_equal(normalize(np.zeros((4, 1))), 0.0)


def test_merge_moments_equals_the_variance_of_the_union():
    rng = np.random.default_rng(2)
    a, b = rng.normal(3, 1, (7, 2)), rng.normal(-1, 2, (4, 2))
    n, m2 = merge_moments(np.array([7]), a.mean(0)[None], np.array([((a - a.mean(0)) ** 2).sum()]),
                          np.array([4]), b.mean(0)[None], np.array([((b - b.mean(0)) ** 2).sum()]))
    both = np.vstack([a, b])
    assert n[0] == 11 and m2[0] / n[0] == pytest.approx(np.var(both, axis=0).sum())


def _visits(values, failed):
    """Moments of the valid visits of one cell, as the cell table keeps them."""
    v = np.asarray(values, dtype=float)[~np.asarray(failed)]
    return (np.array([v.size]), np.array([[v.mean() if v.size else np.nan]]),
            np.array([v.var() if v.size else np.nan]), np.array([int(np.sum(failed))]))


def test_failure_policy_zero_counts_a_failure_as_zero_pixels():
    values, failed = [20.0, 21.0, 0.0, 19.0, 0.0], [False, False, True, False, True]
    var = apply_failure_policy(*_visits(values, failed), "zero")
    assert var[0] == pytest.approx(np.var(values))


def test_failure_policy_exclude_uses_valid_visits_and_needs_enough_of_them():
    values, failed = [20.0, 21.0, 0.0, 19.0, 0.0], [False, False, True, False, True]
    assert apply_failure_policy(*_visits(values, failed), "exclude", min_valid=3)[0] == pytest.approx(np.var([20, 21, 19]))
    assert np.isnan(apply_failure_policy(*_visits(values, failed), "exclude", min_valid=4)[0])


def test_failure_policy_random_draws_uniformly_over_the_range_reproducibly():
    failed = np.r_[np.zeros(5, bool), np.ones(2000, bool)]
    values = np.r_[np.full(5, 10.0), np.zeros(2000)]
    stats = _visits(values, failed)
    a = apply_failure_policy(*stats, "random", value_range=(0.0, 48.0), rng=np.random.default_rng(3))
    b = apply_failure_policy(*stats, "random", value_range=(0.0, 48.0), rng=np.random.default_rng(3))
    assert a[0] == b[0]
    assert a[0] == pytest.approx(48.0 ** 2 / 12, rel=0.05)   # almost all draws: U(0, 48)
    with pytest.raises(ValueError):
        apply_failure_policy(*stats, "random")


def test_no_failures_make_every_policy_the_plain_variance():
    values = [1.0, 2.0, 4.0]
    stats = _visits(values, [False] * 3)
    for policy in ("zero", "exclude", "random"):
        out = apply_failure_policy(*stats, policy, value_range=(0, 10), rng=np.random.default_rng(0), min_valid=1)
        assert out[0] == pytest.approx(np.var(values))
