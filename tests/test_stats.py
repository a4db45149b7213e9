"""bodyx_eval.stats: the bootstrap interval is the resampling it claims and stays in
[min, max]; the sign-flip test equals scipy's exact permutation test; Holm and BH equal
statsmodels (and Holm a hand computation); NaN is ignored everywhere."""
from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy import stats as scipy_stats
from statsmodels.stats.multitest import multipletests

from bodyx_eval import stats
from bodyx_eval.metrics import mean_and_ci

TABLE = np.array([0.61, 0.74, 0.58, 0.69, 0.80, 0.66, 0.71, 0.55, 0.77, 0.63])


@pytest.mark.parametrize("confidence", [0.9, 0.95, 0.99])
def test_bootstrap_interval_is_the_percentiles_of_the_resampled_means(confidence):
    idx = stats.bootstrap_indices(len(TABLE))
    assert idx.shape == (stats.BOOTSTRAP_RESAMPLES, len(TABLE)) == (4000, 10)
    again = np.random.default_rng(stats.BOOTSTRAP_SEED).integers(0, len(TABLE), size=(4000, len(TABLE)))
    assert np.array_equal(idx, again)
    means = []
    for row in idx:                      # a plain loop over the same resamples
        total = 0.0
        for i in row:
            total += TABLE[i]
        means.append(total / len(row))
    means = sorted(means)
    def percentile(q):                   # numpy's "linear" definition, by hand
        pos = q / 100 * (len(means) - 1)
        lo = int(np.floor(pos))
        return means[lo] + (pos - lo) * (means[min(lo + 1, len(means) - 1)] - means[lo])
    mean, low, high, n = stats.bootstrap_ci(np.r_[TABLE, np.nan], confidence)
    assert n == 10 and mean == pytest.approx(TABLE.mean(), rel=1e-14)
    assert (low, high) == pytest.approx((percentile(50 * (1 - confidence)), percentile(50 * (1 + confidence))),
                                        rel=1e-12)
    assert mean_and_ci(TABLE, confidence) == stats.bootstrap_ci(TABLE, confidence)
    ref = scipy_stats.bootstrap((TABLE,), np.mean, confidence_level=confidence, method="percentile",
                                n_resamples=4000, rng=np.random.default_rng(7)).confidence_interval
    width = TABLE.max() - TABLE.min()
    assert low == pytest.approx(ref.low, abs=0.03 * width) and high == pytest.approx(ref.high, abs=0.03 * width)


def test_bootstrap_is_deterministic_and_shares_resamples_for_one_n():
    assert stats.bootstrap_indices(7) is stats.bootstrap_indices(7)
    assert not stats.bootstrap_indices(7).flags.writeable
    assert stats.bootstrap_ci(TABLE) == stats.bootstrap_ci(TABLE.copy())
    # a shifted copy of the same values gives the shifted interval: the same resamples
    m, lo, hi, _ = stats.bootstrap_ci(TABLE)
    m2, lo2, hi2, _ = stats.bootstrap_ci(TABLE - 0.5)
    assert (m2, lo2, hi2) == pytest.approx((m - 0.5, lo - 0.5, hi - 0.5), abs=1e-12)


def test_bootstrap_at_three_seeds_is_their_range_and_edge_cases():
    assert stats.bootstrap_ci([0.5, 0.6, 0.9]) == pytest.approx((2 / 3, 0.5, 0.9, 3))
    assert stats.bootstrap_ci([0.8, 0.8, 0.8]) == pytest.approx((0.8, 0.8, 0.8, 3))
    m, lo, hi, n = stats.bootstrap_ci([0.42, np.nan])
    assert (m, n) == (0.42, 1) and np.isnan(lo) and np.isnan(hi)
    m, lo, hi, n = stats.bootstrap_ci([np.nan, np.nan])
    assert n == 0 and np.isnan(m) and np.isnan(lo) and np.isnan(hi)
    assert stats.bootstrap_ci([])[3] == 0
    with pytest.raises(ValueError, match="confidence"):
        stats.bootstrap_ci([0.5, 0.6], confidence=95)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=2, max_size=12),
       st.sampled_from([0.5, 0.9, 0.95, 0.99]))
def test_bootstrap_interval_never_leaves_the_values_range(values, confidence):
    mean, low, high, n = stats.bootstrap_ci(values, confidence)
    assert n == len(values)
    assert min(values) <= low <= high <= max(values)
    assert 0.0 <= low and high <= 1.0


def test_describe_is_median_min_max_ignoring_nan():
    assert stats.describe([0.3, np.nan, 0.9, 0.5, 0.1]) == (0.4, 0.1, 0.9)
    assert all(np.isnan(x) for x in stats.describe([np.nan]))
    assert all(np.isnan(x) for x in stats.describe([]))


def scipy_sign_flip(d, alternative):
    return scipy_stats.permutation_test((np.asarray(d),), lambda x, axis=-1: np.mean(x, axis=axis),
                                        permutation_type="samples", n_resamples=np.inf, vectorized=True,
                                        alternative=alternative).pvalue


@pytest.mark.parametrize("n", [2, 3, 4, 5, 7, 8, 10])
@pytest.mark.parametrize("alternative", ["greater", "less"])
def test_sign_flip_p_equals_scipys_exact_permutation_test(n, alternative):
    rng = np.random.default_rng(n)
    for shift in (-0.6, 0.0, 0.3, 1.5):
        values = rng.normal(shift, 1.0, n) + 0.5
        p = stats.sign_flip_p(values, threshold=0.5, alternative=alternative)
        assert p == pytest.approx(scipy_sign_flip(values - 0.5, alternative), abs=1e-15)


def test_sign_flip_p_by_hand_ties_and_nan():
    d = [0.2, -0.1, 0.4]
    hand = np.mean([np.mean(np.multiply(s, d)) >= np.mean(d) - 1e-12
                    for s in itertools.product([-1, 1], repeat=3)])
    assert stats.sign_flip_p(d) == hand == 2 / 8          # all-plus and flipping only the −0.1
    assert stats.sign_flip_p([0.2, 0.1, 0.4]) == 1 / 8      # the smallest p at n = 3
    assert stats.sign_flip_p([0.3]) == 0.5 and stats.sign_flip_p([-0.3]) == 1.0   # n = 1 (scipy needs 2)
    assert stats.sign_flip_p(np.full(10, 0.7), threshold=0.5) == 1 / 1024
    assert stats.sign_flip_p(np.full(10, 0.7), threshold=0.5, alternative="less") == 1.0
    assert stats.sign_flip_p([0.0, 0.0, 0.0]) == 1.0        # every sign vector ties
    assert stats.sign_flip_p([0.1, 0.1, -0.1, -0.1]) == pytest.approx(scipy_sign_flip([0.1, 0.1, -0.1, -0.1],
                                                                                      "greater"))
    assert stats.sign_flip_p([0.2, np.nan, -0.1, 0.4]) == stats.sign_flip_p(d)
    assert np.isnan(stats.sign_flip_p([np.nan])) and np.isnan(stats.sign_flip_p([]))
    with pytest.raises(ValueError, match="alternative"):
        stats.sign_flip_p(d, alternative="two-sided")


def test_sign_flip_p_above_the_exact_limit_is_monte_carlo_with_the_observed_vector():
    n = stats.SIGN_FLIP_EXACT_MAX_N + 4
    signs = stats.sign_vectors(n)
    assert signs.shape == (stats.SIGN_FLIP_RESAMPLES + 1, n) and (signs[0] == 1).all()
    assert stats.sign_flip_p(np.full(n, 0.3)) == pytest.approx(1 / (stats.SIGN_FLIP_RESAMPLES + 1), rel=0.5)
    values = np.random.default_rng(3).normal(0.0, 1.0, n)
    p = stats.sign_flip_p(values)
    assert p == stats.sign_flip_p(values)                  # fixed seed
    exact_ish = scipy_stats.permutation_test((values,), np.mean, permutation_type="samples",
                                             n_resamples=200_000, alternative="greater",
                                             rng=np.random.default_rng(0)).pvalue
    assert p == pytest.approx(exact_ish, abs=0.01)


def test_holm_equals_statsmodels_and_the_hand_computation():
    p = np.array([0.01, 0.04, 0.03, 0.005])
    # sorted: 0.005·4 = 0.02, 0.01·3 = 0.03, 0.03·2 = 0.06, 0.04·1 = 0.04 → monotone max 0.06
    hand = np.array([0.03, 0.06, 0.06, 0.02])
    np.testing.assert_allclose(stats.holm(p), hand, rtol=1e-12)
    np.testing.assert_allclose(stats.holm(p), multipletests(p, method="holm")[1], rtol=1e-12)
    assert stats.holm([0.5, 0.9]).max() <= 1.0


def test_bh_equals_statsmodels():
    p = np.array([0.01, 0.04, 0.03, 0.005, 0.2])
    np.testing.assert_allclose(stats.bh(p), multipletests(p, method="fdr_bh")[1], rtol=1e-12)
    # by hand: sorted p·m/rank, then the running minimum from the top
    order = np.sort(p)
    raw = order * len(p) / np.arange(1, len(p) + 1)
    np.testing.assert_allclose(np.sort(stats.bh(p)), np.minimum.accumulate(raw[::-1])[::-1], rtol=1e-12)


def test_nan_p_values_stay_nan_and_are_not_in_the_family():
    p = np.array([0.01, np.nan, 0.04, 0.03, np.nan, 0.005])
    for adjust, method in ((stats.holm, "holm"), (stats.bh, "fdr_bh")):
        got = adjust(p)
        assert np.isnan(got[[1, 4]]).all()
        np.testing.assert_allclose(got[~np.isnan(p)], multipletests(p[~np.isnan(p)], method=method)[1])
    assert np.isnan(stats.holm([np.nan, np.nan])).all() and stats.holm([]).size == 0
