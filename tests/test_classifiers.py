"""The body/world classifiers: the paper's eq. (8), recovery of a known split, the
label convention, degenerate input, scikit-learn's estimator checks, the protocol."""
from __future__ import annotations

import warnings

import numpy as np
import pytest
from sklearn.exceptions import ConvergenceWarning
from sklearn.metrics import balanced_accuracy_score, roc_auc_score
from sklearn.mixture import GaussianMixture
from sklearn.utils.estimator_checks import parametrize_with_checks
from threadpoolctl import threadpool_limits

from bodyx_eval.classifiers import CLASSIFIERS, classifier_names, get_classifier, make_classifier
from bodyx_eval.classifiers._base import DegenerateInputWarning
from bodyx_eval.classifiers._mixture import (
    SEPARATION_BIC,
    SEPARATION_STABILITY,
    em_restarts,
    sigma_floor,
)
from bodyx_eval.classifiers._shared_fit import _FITS
from bodyx_eval.classifiers.otsu import otsu_threshold
from bodyx_eval.classifiers.protocol import DIAGNOSTICS, score_cells, spatial_groups
from bodyx_eval.metrics import cell_metrics
from bodyx_eval.errors import BodyxError


@pytest.fixture(autouse=True)
def one_blas_thread():
    """Fits on a few hundred cells: BLAS threads only add start-up cost (as in the protocol)."""
    with threadpool_limits(limits=1):
        yield


UNSUPERVISED = [n for n in classifier_names() if not get_classifier(n).uses_labels]
ORACLES = [n for n in classifier_names() if get_classifier(n).uses_labels]
LEARNED_SPLIT = ["paper", "gmm-map", "kmeans", "otsu"]
MIXTURES = ["paper", "gmm-map"]


def two_gaussians(n_body=120, n_world=200, dim=2, seed=0):
    """Body cells: low, tight observing variance; world cells: high and spread (the
    method's conjecture, docs/METHOD.md step 5). Returns z, is_body."""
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


@pytest.mark.parametrize("name", MIXTURES)
def test_cells_on_few_distinct_values_are_degenerate_not_collapsed(name):
    # two spikes of identical cells: every component of every restart sits on a spike
    z = np.repeat([[0.1, 0.2], [0.8, 0.9]], [30, 50], axis=0)
    with pytest.warns(DegenerateInputWarning, match="every EM restart collapsed a component"):
        clf = make_classifier(name, random_state=0).fit(z)
    assert clf.degenerate_ and clf.n_proper_ == 0 and clf.mixture_ is None
    assert not clf.separated_
    np.testing.assert_array_equal(clf.decision_function(z), 0.0)
    np.testing.assert_array_equal(clf.predict(z), 0)


def test_unknown_classifier_lists_the_valid_ones():
    with pytest.raises(BodyxError, match="unknown classifier 'gmm'.*paper.*lda-oracle"):
        get_classifier("gmm")


def test_registry_order_puts_the_method_first_and_the_bounds_last():
    names = classifier_names()
    roles = [get_classifier(n).role for n in names]
    assert names[0] == "paper" and roles.count("method") == 1
    assert roles == sorted(roles, key=CLASSIFIERS.roles.index)           # grouped by role, in ROLES order
    floor_and_ceilings = [n for n in names if get_classifier(n).role in ("floor", "ceiling")]
    assert names[-len(floor_and_ceilings):] == floor_and_ceilings == ["chance", *ORACLES]
    assert ORACLES == [n for n in names if get_classifier(n).role == "ceiling"]
    assert all(get_classifier(n).summary.startswith("USES LABELS:") for n in ORACLES)


# ---- the mixture cannot collapse onto a spike ------------------------------------------
def spike_and_two_gaussians(dim, seed=0):
    """The failure the audit found: 40 always-failed cells with identical z (= 0, a spike),
    60 body cells N(0.4, 0.04²) and 100 world cells N(0.7, 0.08²) in every attribute.
    Returns z and the part of each cell (0 spike, 1 low Gaussian, 2 high Gaussian)."""
    rng = np.random.default_rng(seed)
    z = np.vstack([np.zeros((40, dim)), rng.normal(0.4, 0.04, (60, dim)),
                   rng.normal(0.7, 0.08, (100, dim))])
    return z, np.repeat([0, 1, 2], [40, 60, 100])


@pytest.mark.parametrize("dim", [1, 2])
def test_plain_em_collapses_onto_the_spike(dim):
    """What the floor guards against: scikit-learn's best-likelihood mixture puts one
    component on the spike (variance = reg_covar) and lumps both Gaussians together."""
    z, part = spike_and_two_gaussians(dim)
    plain = GaussianMixture(n_components=2, n_init=50, reg_covar=1e-6, random_state=0).fit(z)
    smallest = np.linalg.eigvalsh(plain.covariances_).min(axis=1)
    assert smallest.min() == pytest.approx(1e-6, rel=1e-3)
    on_spike = plain.predict(z) == np.argmin(smallest)
    assert on_spike[part == 0].all() and not on_spike[part > 0].any()
    # a floor alone does not help: the likelihood is still highest at the floor
    floor_var = sigma_floor(z, 0.05) ** 2
    floored = GaussianMixture(n_components=2, n_init=50, reg_covar=floor_var,
                              random_state=0).fit(z)
    assert np.linalg.eigvalsh(floored.covariances_).min() == pytest.approx(floor_var, rel=1e-3)
    chosen = make_classifier("paper", random_state=0).fit(z).mixture_
    assert floored.score(z) > chosen.score(z)   # so it must be rejected, not out-scored


@pytest.mark.parametrize("dim", [1, 2])
def test_mixture_rejects_the_collapse_and_tells_the_gaussians_apart(dim):
    z, part = spike_and_two_gaussians(dim)
    clf = make_classifier("paper", random_state=0).fit(z)
    assert clf.degenerate_ is None
    assert clf.sigma_floor_ == pytest.approx(0.05 * np.median(z.std(axis=0)))
    smallest = np.linalg.eigvalsh(clf.mixture_.covariances_).min(axis=1)
    assert smallest.min() > 2 * clf.sigma_floor_ ** 2          # no component at the floor
    assert clf.mixture_.weights_.min() > 0.2
    pred = clf.predict(z)
    assert (pred[part == 2] == 0).mean() >= 0.95                # the high Gaussian is world
    assert (pred[part == 1] == 1).mean() >= 0.90                # the low Gaussian is body
    assert 0 < clf.n_proper_ < clf.n_init                       # some restarts did collapse
    assert clf.separated_


def test_variance_floor_falls_back_to_the_largest_spread():
    z = np.c_[np.zeros(10), np.zeros(10), np.linspace(0, 1, 10)]   # median column std is 0
    assert sigma_floor(z, 0.05) == pytest.approx(0.05 * z[:, 2].std())


@pytest.mark.parametrize("data", ["spike", "blob"])
def test_batched_em_restarts_are_scikit_learns_restarts(data):
    """em_restarts runs all restarts at once for speed; each must be the fit that
    GaussianMixture(n_init=1, init_params="random_from_data", random_state=seed) makes."""
    rng = np.random.default_rng(3)
    z = spike_and_two_gaussians(2)[0] if data == "spike" else rng.normal(size=(150, 4))
    reg = sigma_floor(z, 0.05) ** 2
    seeds = np.array([0, 1, 2, 3, 11, 12345, 2**31 - 2])
    runs = em_restarts(z, seeds, reg_covar=reg, max_iter=500, tol=1e-4)
    assert not runs.failed.any()
    for r, seed in enumerate(seeds):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            gm = GaussianMixture(n_components=2, covariance_type="full", n_init=1,
                                 init_params="random_from_data", reg_covar=reg, max_iter=500,
                                 tol=1e-4, random_state=int(seed)).fit(z)
        np.testing.assert_allclose(runs.weights[r], gm.weights_, rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(runs.means[r], gm.means_, rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(runs.covariances[r], gm.covariances_, rtol=1e-6, atol=1e-9)


def test_one_gaussian_blob_is_not_separated():
    rng = np.random.default_rng(10)
    z = rng.multivariate_normal([0.5, 0.4], [[0.010, 0.004], [0.004, 0.008]], 300)
    clf = make_classifier("paper", random_state=0).fit(z)
    assert clf.bic_gain_ < SEPARATION_BIC
    assert not clf.separated_


def test_two_separated_gaussians_are_separated_and_stable():
    z, _ = two_gaussians(seed=11)
    clf = make_classifier("paper", random_state=0).fit(z)
    assert clf.bic_gain_ >= SEPARATION_BIC and clf.fit_stability_ >= 0.9
    assert clf.fit_stability_ >= SEPARATION_STABILITY and clf.separated_


@pytest.mark.parametrize("name", MIXTURES)
@pytest.mark.parametrize("data", ["two", "blob", "spike", "wide"])
def test_fit_diagnostics_are_in_range(name, data):
    rng = np.random.default_rng(12)
    z = {"two": two_gaussians(seed=12)[0], "blob": rng.normal(size=(100, 2)),
         "spike": spike_and_two_gaussians(1)[0], "wide": rng.normal(size=(150, 4))}[data]
    clf = make_classifier(name, random_state=1).set_params(n_init=13).fit(z)
    assert 0.0 <= clf.fit_stability_ <= 1.0
    assert isinstance(clf.n_proper_, int) and 0 <= clf.n_proper_ <= 13
    assert np.isfinite(clf.bic_gain_) and isinstance(clf.separated_, bool)
    assert clf.separated_ == (clf.bic_gain_ >= SEPARATION_BIC
                              and clf.fit_stability_ >= SEPARATION_STABILITY)
    assert set(clf.get_params()) == {"n_init", "variance_floor", "max_iter", "tol",
                                     "agreement", "random_state"}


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
    return {} if get_classifier(_NAME_OF[type(estimator).__name__]).uses_labels else _IGNORES_Y


_NAME_OF = {type(make_classifier(n)).__name__: n for n in classifier_names()}


def _for_checks(name):
    """The registered estimator; the forests with fewer trees (same code, ~100 fits)."""
    estimator = make_classifier(name, random_state=0)
    return estimator.set_params(n_estimators=20) if "n_estimators" in estimator.get_params() else estimator


def _family(name: str) -> str:
    """A classifier's family: the bodyx base class it builds on (the mixtures, the other
    unsupervised classifiers, scikit-learn's supervised ones), where the estimator API is."""
    return type(make_classifier(name)).__mro__[1].__name__


# The fast tier runs scikit-learn's full checks on the first classifier of each family; the
# integration tier runs them on the others (same base class, so the same API code).
_FIRST_OF_FAMILY = list({_family(n): n for n in reversed(classifier_names())}.values())
_REST = [n for n in classifier_names() if n not in _FIRST_OF_FAMILY]


def _run_check(check, estimator) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DegenerateInputWarning)
        check(estimator)


def test_every_classifier_family_has_a_fast_estimator_check():
    assert {_family(n) for n in _FIRST_OF_FAMILY} == {_family(n) for n in classifier_names()}
    assert sorted(_FIRST_OF_FAMILY + _REST) == sorted(classifier_names())


@parametrize_with_checks([_for_checks(n) for n in _FIRST_OF_FAMILY], expected_failed_checks=_expected_failures)
def test_sklearn_estimator_checks(estimator, check):
    _run_check(check, estimator)


@pytest.mark.integration
@parametrize_with_checks([_for_checks(n) for n in _REST], expected_failed_checks=_expected_failures)
def test_sklearn_estimator_checks_rest_of_family(estimator, check):
    _run_check(check, estimator)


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


@pytest.mark.parametrize("name", ORACLES)
def test_oracle_scores_are_out_of_fold(name):
    # labels unrelated to z: in-sample fits would look better than chance, out-of-fold not
    rng = np.random.default_rng(0)
    coords = grid_coords(16, 10)
    z = rng.normal(size=(len(coords), 4))
    y = rng.random(len(coords)) < 0.3
    scores = score_cells(name, z, y, coords, random_state=0)
    assert not np.isnan(scores.score).any() and scores.note == ""
    assert roc_auc_score(y, scores.score) < 0.65
    assert cell_metrics(y, scores.predicted, scores.score, fold=scores.fold)["auroc"] < 0.65


@pytest.mark.parametrize("name", ORACLES)
def test_oracle_separates_a_real_split_out_of_fold(name):
    z, y = two_gaussians(n_body=60, n_world=100, seed=8)
    coords = grid_coords(16, 10)
    scores = score_cells(name, z, y, coords)
    assert balanced_accuracy_score(y, scores.predicted) >= 0.95


@pytest.mark.parametrize("name", ORACLES)
def test_oracle_without_two_classes_is_not_evaluated_and_says_why(name):
    z, _ = two_gaussians(n_body=60, n_world=100, seed=8)
    scores = score_cells(name, z, np.zeros(160, bool), grid_coords(16, 10))
    assert np.isnan(scores.score).all() and "body and world" in scores.note


def test_oracle_reports_the_fold_of_every_cell():
    z, y = two_gaussians(n_body=60, n_world=100, seed=8)
    groups = spatial_groups(grid_coords(16, 10))
    scores = score_cells("lda-oracle", z, y, grid_coords(16, 10))
    assert scores.fold is not None and scores.fold.shape == (160,)
    assert set(np.unique(scores.fold)) == set(range(5))
    for g in np.unique(groups):                  # a spatial block is never split
        assert len(np.unique(scores.fold[groups == g])) == 1
    assert scores.diagnostics == {}


def test_unsupervised_scores_carry_the_fit_diagnostics():
    z, y = two_gaussians(seed=9)
    coords = grid_coords(16, 20)
    paper = score_cells("paper", z, y, coords)
    assert paper.fold is None and set(paper.diagnostics) == set(DIAGNOSTICS)
    clf = make_classifier("paper", random_state=0).fit(z)
    assert paper.diagnostics == {n: getattr(clf, f"{n}_") for n in DIAGNOSTICS}
    assert type(paper.diagnostics["separated"]) is bool
    assert score_cells("kmeans", z, y, coords).diagnostics == {}


def test_lda_oracle_uses_equal_priors():
    z, y = two_gaussians(n_body=60, n_world=140, seed=13)
    clf = make_classifier("lda-oracle").fit(z, y)
    np.testing.assert_array_equal(clf.lda_.priors_, [0.5, 0.5])


def test_forest_oracle_decision_is_the_body_probability_minus_a_half():
    z, y = two_gaussians(n_body=60, n_world=100, seed=14)
    z[:20] += np.random.default_rng(0).normal(0, 0.3, (20, 2))   # some overlap
    clf = make_classifier("forest-oracle", random_state=0).fit(z, y)
    assert list(clf.classes_) == [0, 1]
    np.testing.assert_allclose(clf.decision_function(z), clf.predict_proba(z)[:, 1] - 0.5)
    np.testing.assert_array_equal(clf.predict(z), (clf.decision_function(z) > 0).astype(int))
    forest = clf.forest_
    assert (forest.n_estimators, forest.class_weight, forest.min_samples_leaf,
            forest.n_jobs) == (100, "balanced", 2, 1)


def test_forest_oracle_is_a_ceiling_where_the_truth_is_not_linear():
    """Body cells in two clusters on either side of the world (in 2-D): no line
    separates them, so the linear oracle is near chance and only the forest is a real
    ceiling. Both out of fold over spatial blocks."""
    rng = np.random.default_rng(15)
    coords = grid_coords(16, 12)
    n = len(coords)
    y = rng.random(n) < 0.35
    side = rng.random(n) < 0.5
    centre = np.where(y[:, None], np.where(side[:, None], [0.15, 0.2], [0.85, 0.8]), [0.5, 0.5])
    z = centre + rng.normal(0, 0.07, (n, 2))
    ba = {name: balanced_accuracy_score(y, score_cells(name, z, y, coords).predicted)
          for name in ORACLES}
    assert ba["forest-oracle"] >= 0.9
    assert ba["forest-oracle"] > ba["lda-oracle"] + 0.25


def test_classifiers_that_share_a_fit_give_what_their_own_fits_give():
    """paper and gmm-map share one mixture (bodyx_eval.classifiers._shared_fit): the
    second reuses the first's fitted object, and its decisions equal those of a fit
    made with nothing to reuse."""
    z, _ = two_gaussians(n_body=60, n_world=100, seed=22)
    paper = make_classifier("paper", random_state=3).fit(z)
    shared = make_classifier("gmm-map", random_state=3).fit(z)
    assert paper.mixture_ is shared.mixture_
    _FITS.clear()
    alone = make_classifier("gmm-map", random_state=3).fit(z)
    assert alone.mixture_ is not shared.mixture_
    np.testing.assert_array_equal(alone.decision_function(z), shared.decision_function(z))
    assert make_classifier("gmm-map", random_state=4).fit(z).mixture_ is not shared.mixture_   # other seed
    unseeded = [make_classifier("paper", random_state=None).fit(z) for _ in range(2)]
    assert unseeded[0].mixture_ is not unseeded[1].mixture_      # no seed: never reused


def test_a_reused_fit_raises_its_warnings_again():
    z, _ = two_gaussians(seed=23)
    for name in ("paper", "gmm-map"):      # the second reuses the first's fit
        with pytest.warns(ConvergenceWarning):
            make_classifier(name, random_state=5).set_params(max_iter=1).fit(z)


@pytest.mark.parametrize("name", UNSUPERVISED)
def test_unsupervised_protocol_never_reads_the_labels(name):
    z, y = two_gaussians(seed=9)
    coords = grid_coords(16, 20)
    a = score_cells(name, z, y, coords, random_state=0).score
    b = score_cells(name, z, 1 - y, coords, random_state=0).score
    np.testing.assert_array_equal(a, b)


def test_ceiling_on_fewer_cells_than_folds_scores_instead_of_raising():
    """A tiny table (4 cells per class, in 8 spatial blocks): scikit-learn's
    StratifiedGroupKFold refuses 5 folds when no class has 5 members; the protocol uses
    fewer folds instead of failing."""
    from bodyx_eval.classifiers.protocol import score_cells

    rng = np.random.default_rng(0)
    is_body = np.array([1, 1, 1, 1, 0, 0, 0, 0])
    z = np.c_[is_body + rng.normal(0, 0.1, 8), rng.normal(0, 1, 8)]
    coords = np.array([[i, (3 * i) % 8] for i in range(8)])   # 8 spatial blocks
    scores = score_cells("lda-oracle", z, is_body, coords)
    assert np.isfinite(scores.score).all() and len(np.unique(scores.fold)) == 4


@pytest.mark.parametrize("name", ["lda-oracle", "forest-oracle"])
def test_ceiling_on_four_cells_gives_a_note_not_a_traceback(name):
    """2 body and 2 world cells in 4 blocks: 2 folds, each training on 2 cells."""
    from bodyx_eval.classifiers.protocol import score_cells

    z = np.array([[0.0, 0.1], [0.1, 0.0], [1.0, 1.0], [0.9, 1.1]])
    scores = score_cells(name, z, np.array([1, 1, 0, 0]), np.array([[0, 0], [0, 9], [9, 0], [9, 9]]))
    assert np.isnan(scores.score).all() and scores.note
