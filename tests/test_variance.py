"""Streaming observing variance equals numpy's batch result; log-normalization as documented."""

from __future__ import annotations

import numpy as np
import pytest

from bodyx_eval.cli import main as eval_main
from bodyx_eval.variance import (
    FAILURE_POLICIES,
    CellWelford,
    apply_failure_policy,
    is_failure_policy,
    merge_moments,
    normalize,
    parse_failure_policy,
)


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


def _moments(valid: np.ndarray, n_failed: int):
    """(count, mean, variance, failed) of one cell from its valid visits (n_v, M)."""
    n_v, dim = valid.shape
    mean = valid.mean(axis=0) if n_v else np.full(dim, np.nan)
    var = float(((valid - mean) ** 2).sum(axis=1).mean()) if n_v else np.nan
    return np.array([n_v]), mean[None], np.array([var]), np.array([n_failed])


# (n_v, n_f, M, failure range, policy); valid visits near the range's low end, inside it, far above it
MONTE_CARLO_CELLS = [
    (8, 3, 1, (0.0, 48.0), "random"),
    (2, 12, 1, (0.0, 48.0), "random"),
    (0, 6, 1, (0.0, 48.0), "random"),       # no valid visit: the variance of the stand-ins alone
    (1, 1, 1, (0.0, 48.0), "random"),
    (20, 5, 1, (0.0, 48.0), "random@16"),
    (5, 4, 3, (-1.0, 1.0), "random"),       # a vector attribute with a range below 0
    (3, 9, 3, (-1.0, 1.0), "random@0.5"),   # stand-ins on [-1, -0.5]^3
    (0, 2, 3, (10.0, 30.0), "random@4.5"),
]


@pytest.mark.parametrize("n_v, n_f, dim, value_range, policy", MONTE_CARLO_CELLS)
def test_random_is_the_mean_of_the_observing_variance_over_the_draws(n_v, n_f, dim, value_range, policy):
    """The closed form equals the Monte-Carlo mean of the population variance over 20,000
    draws of the failures, within 5 Monte-Carlo standard errors."""
    rng = np.random.default_rng(n_v * 100 + n_f * 10 + dim)
    valid = rng.normal(12.0, 3.0, (n_v, dim))
    low, high = value_range
    _, width = parse_failure_policy(policy)
    top = high if width is None else low + width
    trials = 20_000
    draws = rng.uniform(low, top, (trials, n_f, dim))
    visits = np.concatenate([np.broadcast_to(valid, (trials, n_v, dim)), draws], axis=1)
    per_trial = ((visits - visits.mean(axis=1, keepdims=True)) ** 2).sum(axis=2).mean(axis=1)
    stderr = per_trial.std(ddof=1) / np.sqrt(trials)
    expected = apply_failure_policy(*_moments(valid, n_f), policy, value_range=value_range)[0]
    assert abs(per_trial.mean() - expected) <= 5 * stderr, (per_trial.mean(), expected, stderr)


def test_random_follows_the_closed_form():
    """E[SS] = SS_v + n_v|m_v - E|^2 + n_f|mu - E|^2 + n_f M s^2 (1 - 1/N), variance E[SS]/N."""
    valid = np.array([[20.0, 1.0], [22.0, 3.0], [21.0, 2.0]])
    n_v, n_f, dim, (a, b) = 3, 4, 2, (0.0, 48.0)
    m_v, ss_v = valid.mean(axis=0), ((valid - valid.mean(axis=0)) ** 2).sum()
    mu, s2, n = np.full(dim, (a + b) / 2), (b - a) ** 2 / 12, n_v + n_f
    e_bar = (n_v * m_v + n_f * mu) / n
    e_ss = ss_v + n_v * ((m_v - e_bar) ** 2).sum() + n_f * ((mu - e_bar) ** 2).sum() + n_f * dim * s2 * (1 - 1 / n)
    got = apply_failure_policy(*_moments(valid, n_f), "random", value_range=(a, b))[0]
    assert got == pytest.approx(e_ss / n, rel=1e-12)


def test_random_needs_the_failure_range_and_no_generator():
    stats = _moments(np.array([[1.0], [2.0]]), 3)
    with pytest.raises(ValueError, match="value_range"):
        apply_failure_policy(*stats, "random")
    with pytest.raises(ValueError, match="value_range"):
        apply_failure_policy(*stats, "random@4")
    with pytest.raises(TypeError):
        apply_failure_policy(*stats, "random", value_range=(0, 48), rng=np.random.default_rng(0))


def _cells(rng: np.random.Generator, dim: int = 1):
    """Several cells at once: various valid counts (one with none), failures and means."""
    n_v, n_f = np.array([0, 1, 5, 30, 7, 12]), np.array([4, 0, 2, 10, 7, 1])
    means = np.stack([rng.uniform(0, 40, dim) for _ in n_v])
    means[0] = np.nan
    var = np.where(n_v > 0, rng.uniform(0.1, 9.0, len(n_v)), np.nan)
    return n_v, means, var, n_f


@pytest.mark.parametrize("dim", [1, 3])
def test_random_at_the_full_width_is_random(dim):
    stats = _cells(np.random.default_rng(dim), dim)
    for value_range in ((0.0, 48.0), (-1.0, 1.0)):
        width = value_range[1] - value_range[0]
        np.testing.assert_allclose(apply_failure_policy(*stats, f"random@{width:g}", value_range=value_range),
                                   apply_failure_policy(*stats, "random", value_range=value_range), rtol=1e-12)


@pytest.mark.parametrize("dim", [1, 3])
def test_random_approaches_zero_as_the_width_goes_to_zero(dim):
    stats = _cells(np.random.default_rng(10 + dim), dim)
    np.testing.assert_allclose(apply_failure_policy(*stats, "random@1e-9", value_range=(0.0, 48.0)),
                               apply_failure_policy(*stats, "zero"), rtol=1e-9, atol=1e-12)


def test_random_widens_with_w_from_a_valid_mean_at_the_low_end_but_not_from_a_far_one():
    """With the valid mean at the range's low end a (m_v = a = 0), mu - m_v = W/2, so
    E[SS] = SS_v + (n_v n_f / N) M W^2/4 + n_f M (W^2/12)(1 - 1/N): non-decreasing in W.
    With a far valid mean (the near body, m_v = 20 px) the gap term |m_v - W/2|^2 first
    shrinks: `random@40` (stand-ins centred on the body's own disparity) is below `zero`."""
    widths = [1e-6, 0.5, 1, 2, 4, 8, 16, 32, 48, 96]
    at_low = _moments(np.array([[-0.5], [0.5], [0.0], [1.0], [-1.0]]), 3)
    values = [apply_failure_policy(*at_low, f"random@{w:g}", value_range=(0.0, 48.0))[0] for w in widths]
    assert np.all(np.diff(values) >= 0) and values[-1] > values[0]
    far = _moments(np.array([[19.0], [20.0], [21.0], [20.0], [20.0]]), 3)
    zero = apply_failure_policy(*far, "zero")[0]
    assert apply_failure_policy(*far, "random@40", value_range=(0.0, 48.0))[0] < zero


def test_zero_and_exclude_are_unchanged_by_the_width_policies():
    stats = _cells(np.random.default_rng(5), 2)
    n_v, means, var, n_f = stats
    zero = apply_failure_policy(*stats, "zero")
    n, m2 = merge_moments(n_v, means, np.nan_to_num(var) * n_v, n_f, np.zeros_like(means), np.zeros(len(n_v)))
    np.testing.assert_allclose(zero, m2 / n)
    exclude = apply_failure_policy(*stats, "exclude", min_valid=5)
    np.testing.assert_array_equal(np.isnan(exclude), n_v < 5)
    np.testing.assert_allclose(exclude[n_v >= 5], var[n_v >= 5])


def test_no_failures_make_every_policy_the_plain_variance():
    values = [1.0, 2.0, 4.0]
    stats = _visits(values, [False] * 3)
    for policy in (*FAILURE_POLICIES, "random@3", "random@0.25"):
        out = apply_failure_policy(*stats, policy, value_range=(0, 10), min_valid=1)
        assert out[0] == pytest.approx(np.var(values))


def test_the_policy_parser():
    assert [parse_failure_policy(p) for p in FAILURE_POLICIES] == [(p, None) for p in FAILURE_POLICIES]
    assert parse_failure_policy("random@16") == ("random", 16.0)
    assert parse_failure_policy("random@4.5") == ("random", 4.5)
    for bad in ("random@0", "random@-1", "random@x", "rand", "", "random@", "random@inf", "random@nan",
                "zero@4", "random@ 4", "RANDOM", None, 16):
        with pytest.raises(ValueError, match="zero, exclude, random or random@W with W > 0 px"):
            parse_failure_policy(bad)
        assert not is_failure_policy(bad)
    assert is_failure_policy("random@16") and is_failure_policy("exclude")
    with pytest.raises(ValueError, match="'random@0'"):
        apply_failure_policy(*_visits([1.0], [False]), "random@0", value_range=(0, 48))


@pytest.mark.parametrize("command", ["ablate", "dense"])
def test_the_cli_refuses_a_bad_width_in_one_line_before_reading_any_dataset(tmp_path, capsys, command):
    missing = tmp_path / "no-dataset"   # were the policy checked later, this would be the error
    out = tmp_path / "out"
    assert eval_main([command, str(missing), "--out", str(out), "--failure-policy", "zero", "random@0"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "--failure-policy" in lines[0] and "random@0" in lines[0], lines
    assert "random@W" in lines[0] and "no-dataset" not in lines[0]
    assert not out.exists()
