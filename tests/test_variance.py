"""Streaming observing variance equals numpy's batch result; log-normalization as documented."""

from __future__ import annotations

import numpy as np
import pytest

from bodyx_eval.variance import CellWelford, log_normalize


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


def test_log_normalize_follows_the_documented_formula():
    variance = np.array([[0.0, 5.0], [1e-2, 5.0], [1.0, 5.0], [100.0, 5.0]])
    z = log_normalize(variance, floor_ratio=1e-3)
    eps = 1e-3 * np.median([1e-2, 1.0, 100.0])
    logged = np.log10(variance[:, 0] + eps)
    np.testing.assert_allclose(z[:, 0], (logged - logged.min()) / (logged.max() - logged.min()))
    np.testing.assert_array_equal(z[:, 1], 0.0)  # a constant column carries no ordering
    assert z[:, 0].min() == 0.0 and z[:, 0].max() == 1.0
    assert np.all(np.diff(z[:, 0]) > 0)  # monotonic in the variance


def test_log_normalize_is_per_attribute_and_scale_free():
    rng = np.random.default_rng(0)
    variance = rng.lognormal(0, 2, (50, 3))
    z = log_normalize(variance)
    scaled = log_normalize(variance * np.array([1.0, 1e6, 1e-6]))
    np.testing.assert_allclose(z, scaled, atol=1e-12)
    np.testing.assert_allclose(log_normalize(variance[:, [2, 0]]), z[:, [2, 0]])


def test_log_normalize_refuses_invalid_variances():
    with pytest.raises(ValueError):
        log_normalize(np.array([[np.nan]]))
    with pytest.raises(ValueError):
        log_normalize(np.array([[-1.0]]))
    np.testing.assert_array_equal(log_normalize(np.zeros((4, 1))), 0.0)
