"""The body/world classifiers: the paper's eq. (8), recovery of a known split, the
label convention, degenerate input, scikit-learn's estimator checks, the protocol."""
from __future__ import annotations

import warnings

import numpy as np
import pytest
from sklearn.metrics import balanced_accuracy_score, roc_auc_score
from sklearn.utils.estimator_checks import parametrize_with_checks
from threadpoolctl import threadpool_limits

from bodyx_eval.classifiers import classifier_names, get_classifier, make_classifier
from bodyx_eval.classifiers._base import DegenerateInputWarning
from bodyx_eval.classifiers.otsu import otsu_threshold
from bodyx_eval.classifiers.protocol import score_cells, spatial_groups
from bodyx_eval.errors import BodyxError


@pytest.fixture(autouse=True)
def one_blas_thread():
    """Fits on a few hundred cells: BLAS threads only add start-up cost (as in the protocol)."""
    with threadpool_limits(limits=1):
        yield


UNSUPERVISED = [n for n in classifier_names() if not get_classifier(n).uses_labels]
LEARNED_SPLIT = ["paper", "gmm-map", "kmeans", "otsu"]


def two_gaussians(n_body=120, n_world=200, dim=2, seed=0):
    """Body cells: low, tight observing variance; world cells: high and spread (the
    method's conjecture, METHOD.md step 5). Returns z, is_body."""
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(dim, dim)) * 0.03
    body = rng.multivariate_normal(np.full(dim, 0.2), 0.004 * np.eye(dim) + a @ a.T, n_body)
    world = rng.multivariate_normal(np.full(dim, 0.7), 0.010 * np.eye(dim), n_world)
    z = np.vstack([body, world])
    y = np.r_[np.ones(n_body, int), np.zeros(n_world, int)]
    order = rng.permutation(len(y))
    return z[order], y[order]


def test_paper_recovers_two_known_gaussians():
    z, y = two_gaussians()
    clf = make_classifier("paper", random_state=0).fit(z)
    assert balanced_accuracy_score(y, clf.predict(z)) >= 0.95


def test_paper_decision_function_is_eq8_by_hand():
    z, _ = two_gaussians(dim=3, seed=4)
    clf = make_classifier("paper", random_state=1).fit(z)
    m = clf.mixture_
    b = int(np.argmin(m.means_.mean(axis=1)))   # the body: the lower mean variance
    e = 1 - b
    mu_b, mu_e = m.means_[b], m.means_[e]
    pooled = m.weights_[b] * m.covariances_[b] + m.weights_[e] * m.covariances_[e]
    inv_t = np.linalg.inv(pooled).T
    by_hand = np.array([(mu_b - mu_e) @ inv_t @ (zi - (mu_b + mu_e) / 2) for zi in z])
    np.testing.assert_allclose(clf.decision_function(z), by_hand, rtol=1e-9, atol=1e-12)
    # positive = body: the body mean itself scores positive, the world mean negative
    assert clf.decision_function(mu_b[None])[0] > 0 > clf.decision_function(mu_e[None])[0]
    np.testing.assert_array_equal(clf.predict(z), (by_hand > 0).astype(int))
    assert list(clf.classes_) == [0, 1]


@pytest.mark.parametrize("name", LEARNED_SPLIT + ["hebbian"])
def test_unsupervised_classifiers_find_the_low_variance_cluster(name):
    z, y = two_gaussians(dim=1 if name == "hebbian" else 2, seed=2)
    clf = make_classifier(name, random_state=0).fit(z)
    assert balanced_accuracy_score(y, clf.predict(z)) >= 0.9
    assert roc_auc_score(y, clf.decision_function(z)) >= 0.95


@pytest.mark.parametrize("name", LEARNED_SPLIT)
def test_body_is_the_lower_variance_side_whatever_the_cluster_sizes(name):
    # a large body and a small world: the label follows the variance, not the size
    z, y = two_gaussians(n_body=250, n_world=60, seed=3)
    clf = make_classifier(name, random_state=0).fit(z)
    assert balanced_accuracy_score(y, clf.predict(z)) >= 0.9


def test_gmm_map_decides_by_the_posterior():
    z, _ = two_gaussians(seed=5)
    clf = make_classifier("gmm-map", random_state=0).fit(z)
    posterior = clf.mixture_.predict_proba(z)
    p_body, p_world = posterior[:, clf.body_component_], posterior[:, clf.world_component_]
    np.testing.assert_array_equal(clf.predict(z), (p_body > p_world).astype(int))
    resolved = np.minimum(p_body, p_world) > 1e-9   # where the float probabilities keep the odds
    assert resolved.sum() > 10
    np.testing.assert_allclose(clf.decision_function(z)[resolved],
                               np.log(p_body[resolved]) - np.log(p_world[resolved]), atol=1e-6)


def test_hebbian_threshold_is_fixed_not_fitted():
    z = np.array([[0.1], [0.2], [0.45], [0.55], [0.9]])
    clf = make_classifier("hebbian").fit(z)
    np.testing.assert_array_equal(clf.predict(z), [1, 1, 1, 0, 0])
    # shifting every cell up does not move the threshold: all but one are now world
    np.testing.assert_array_equal(make_classifier("hebbian").fit(z + 0.3).predict(z + 0.3),
                                  [1, 0, 0, 0, 0])
    # several attributes: only the first is read
    wide = np.hstack([z, np.full_like(z, 9.0)])
    np.testing.assert_array_equal(make_classifier("hebbian").fit(wide).predict(wide), [1, 1, 1, 0, 0])
    assert get_classifier("hebbian").single_attribute


def test_chance_is_a_seeded_fair_coin_independent_of_batching():
    z, y = two_gaussians(n_body=500, n_world=500, seed=6)
    clf = make_classifier("chance", random_state=3).fit(z)
    pred = clf.predict(z)
    assert 0.45 < pred.mean() < 0.55
    assert abs(balanced_accuracy_score(y, pred) - 0.5) < 0.06
    np.testing.assert_array_equal(clf.predict(z[:17]), pred[:17])
    other = make_classifier("chance", random_state=4).fit(z).predict(z)
    assert (other != pred).mean() > 0.3
    np.testing.assert_array_equal(make_classifier("chance", random_state=3).fit(z).predict(z), pred)


def test_otsu_threshold_splits_two_modes_between_them():
    v = np.r_[np.linspace(0.0, 0.2, 30), np.linspace(0.8, 1.0, 50)]
    t = otsu_threshold(v)
    assert 0.2 < t < 0.8
    np.testing.assert_allclose(t, 0.5, atol=1e-12)  # midway between the neighbours 0.2, 0.8


@pytest.mark.parametrize("name", LEARNED_SPLIT)
def test_one_cell_is_a_clear_error(name):
    with pytest.raises(ValueError, match="at least 2 posture cells.*n_samples=1"):
        make_classifier(name, random_state=0).fit(np.array([[0.3, 0.4]]))


@pytest.mark.parametrize("name", LEARNED_SPLIT)
def test_identical_variances_judge_no_body_with_a_warning(name):
    z = np.full((40, 2), 0.37)
    with pytest.warns(DegenerateInputWarning, match="identical observing variances"):
        clf = make_classifier(name, random_state=0).fit(z)
    assert clf.degenerate_
    np.testing.assert_array_equal(clf.predict(z), 0)
    np.testing.assert_array_equal(clf.decision_function(z), 0.0)


@pytest.mark.parametrize("name", classifier_names())
def test_nan_is_a_clear_error(name):
    z, y = two_gaussians(seed=7)
    z[3, 1] = np.nan
    clf = make_classifier(name, random_state=0)
    with pytest.raises(ValueError, match="NaN"):
        clf.fit(z, y) if get_classifier(name).uses_labels else clf.fit(z)


def test_unknown_classifier_lists_the_valid_ones():
    with pytest.raises(BodyxError, match="unknown classifier 'gmm'.*paper.*lda-oracle"):
        get_classifier("gmm")


def test_registry_order_puts_the_method_first_and_the_bounds_last():
    names = classifier_names()
    assert names[0] == "paper"
    assert names[-2:] == ["chance", "lda-oracle"]
    assert set(names) == {"paper", "gmm-map", "kmeans", "otsu", "hebbian", "lda-oracle", "chance"}
    assert [n for n in names if get_classifier(n).uses_labels] == ["lda-oracle"]


# ---- scikit-learn's estimator checks --------------------------------------------------
# The unsupervised classifiers ignore y by design (fit(z) with y=None; classes_ is always
# [0, 1] = world/body). The checks below test learning *from y*, so they cannot apply:
_IGNORES_Y = {
    "check_classifiers_train": "unsupervised: ignores y, so cannot reach accuracy on given labels",
    "check_classifiers_classes": "unsupervised: classes_ is always [0, 1] (world, body), not y's labels",
    "check_classifiers_one_label": "unsupervised: predicts body/world from z, not the one label in y",
    "check_classifiers_regression_target": "unsupervised: y is ignored, a continuous y is not an error",
    "check_supervised_y_no_nan": "unsupervised: y is ignored, NaN in y is not an error",
    "check_supervised_y_2d": "unsupervised: y is ignored, a column-vector y is not converted",
}


def _expected_failures(estimator):
    return {} if type(estimator).__name__ == "LdaOracle" else _IGNORES_Y


@parametrize_with_checks([make_classifier(n, random_state=0) for n in classifier_names()],
                         expected_failed_checks=_expected_failures)
def test_sklearn_estimator_checks(estimator, check):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DegenerateInputWarning)
        check(estimator)


# ---- protocol ---------------------------------------------------------------------------
def grid_coords(nx, ny):
    return np.array([(i, j) for j in range(ny) for i in range(nx)])


def test_spatial_groups_are_contiguous_blocks():
    coords = grid_coords(16, 10)
    groups = spatial_groups(coords)
    assert len(np.unique(groups)) == 16          # 4 × 4 blocks
    for g in np.unique(groups):
        block = coords[groups == g]
        assert np.ptp(block[:, 0]) <= 3 and np.ptp(block[:, 1]) <= 2
    np.testing.assert_array_equal(spatial_groups(np.zeros((5, 0), int)), np.arange(5))


def test_oracle_scores_are_out_of_fold():
    # labels unrelated to z: in-sample LDA would look better than chance, out-of-fold not
    rng = np.random.default_rng(0)
    coords = grid_coords(16, 10)
    z = rng.normal(size=(len(coords), 4))
    y = rng.random(len(coords)) < 0.3
    scores = score_cells("lda-oracle", z, y, coords, random_state=0)
    assert not np.isnan(scores.score).any() and scores.note == ""
    assert roc_auc_score(y, scores.score) < 0.65


def test_oracle_separates_a_real_split_out_of_fold():
    z, y = two_gaussians(n_body=60, n_world=100, seed=8)
    coords = grid_coords(16, 10)
    scores = score_cells("lda-oracle", z, y, coords)
    assert balanced_accuracy_score(y, scores.predicted) >= 0.95


def test_oracle_without_two_classes_is_not_evaluated_and_says_why():
    z, _ = two_gaussians(n_body=60, n_world=100, seed=8)
    scores = score_cells("lda-oracle", z, np.zeros(160, bool), grid_coords(16, 10))
    assert np.isnan(scores.score).all() and "body and world" in scores.note


@pytest.mark.parametrize("name", UNSUPERVISED)
def test_unsupervised_protocol_never_reads_the_labels(name):
    z, y = two_gaussians(seed=9)
    coords = grid_coords(16, 20)
    a = score_cells(name, z, y, coords, random_state=0).score
    b = score_cells(name, z, 1 - y, coords, random_state=0).score
    np.testing.assert_array_equal(a, b)
