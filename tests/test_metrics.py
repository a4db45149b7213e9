"""The metrics equal scikit-learn's on the same labels; undefined cases are explicit;
the bootstrap interval over seeds behaves."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import stats as scipy_stats
from sklearn import metrics as skm

from bodyx_eval.metrics import METRICS, auroc, cell_metrics, mean_and_ci, texture_of_cells
from bodyx_eval.stats import BOOTSTRAP_SEED


def random_judgement(seed, q=150, body_share=0.3):
    rng = np.random.default_rng(seed)
    y = rng.random(q) < body_share
    score = rng.normal(size=q) + 1.2 * y
    score[rng.random(q) < 0.2] = 0.5   # ties, which AUROC must count as half
    return y, score > 0.3, score


@pytest.mark.parametrize("seed", range(6))
def test_metrics_equal_scikit_learn(seed):
    y, pred, score = random_judgement(seed)
    m = cell_metrics(y, pred, score)
    assert m["balanced_accuracy"] == pytest.approx(skm.balanced_accuracy_score(y, pred))
    assert m["mcc"] == pytest.approx(skm.matthews_corrcoef(y, pred))
    assert m["precision"] == pytest.approx(skm.precision_score(y, pred))
    assert m["recall"] == pytest.approx(skm.recall_score(y, pred))
    assert m["iou"] == pytest.approx(skm.jaccard_score(y, pred))
    assert m["fpr"] == pytest.approx(1 - skm.recall_score(~y.astype(bool), ~pred.astype(bool)))
    assert m["auroc"] == pytest.approx(skm.roc_auc_score(y, score))


def test_part_recall_is_recall_over_that_texture_only():
    parts = {1: {"name": "forearm", "texture": "fine"}, 2: {"name": "upper", "texture": "coarse"},
             3: {"name": "rest", "texture": "plain"}}
    dominant = np.array([0, 1, 1, 1, 2, 2, 3, 0, 1, 2])
    y = dominant > 0
    y[9] = False           # a cell whose dominant part is coarse but that is not mostly body
    pred = np.array([0, 1, 1, 0, 0, 1, 1, 1, 1, 1], bool)
    texture = texture_of_cells(dominant, parts)
    assert list(texture) == ["", "fine", "fine", "fine", "coarse", "coarse", "plain", "", "fine", "coarse"]
    m = cell_metrics(y, pred, pred.astype(float), texture)
    fine = y & (texture == "fine")
    coarse = y & (texture == "coarse")
    assert m["recall_fine"] == pytest.approx(skm.recall_score(y[fine], pred[fine]))  # 3 of 4
    assert m["recall_coarse"] == pytest.approx(skm.recall_score(y[coarse], pred[coarse]))  # 1 of 2
    assert (m["recall_fine"], m["recall_coarse"]) == (0.75, 0.5)


def test_undefined_ratios_are_nan_like_scikit_learn_with_zero_division_nan():
    y = np.array([1, 1, 0, 0, 0], bool)
    nothing = np.zeros(5, bool)
    m = cell_metrics(y, nothing, np.zeros(5))
    assert np.isnan(m["precision"])
    assert np.isnan(skm.precision_score(y, nothing, zero_division=np.nan))
    assert m["recall"] == 0.0 and m["iou"] == 0.0
    assert m["mcc"] == skm.matthews_corrcoef(y, nothing) == 0.0
    assert m["balanced_accuracy"] == skm.balanced_accuracy_score(y, nothing) == 0.5
    assert np.isnan(m["recall_fine"]) and np.isnan(m["recall_coarse"])   # no texture given
    world_only = np.zeros(5, bool)
    assert np.isnan(auroc(world_only, np.arange(5.0)))


def test_a_nan_score_makes_every_metric_nan():
    y, pred, score = random_judgement(0)
    score[4] = np.nan
    assert all(np.isnan(v) for v in cell_metrics(y, pred, score).values())
    assert set(cell_metrics(y, pred, np.zeros(len(y)))) == set(METRICS)


def two_folds_on_different_scales():
    """Two fold models that each rank their own cells well but output scores on
    different scales: fold 1's scores are all far above fold 0's."""
    rng = np.random.default_rng(2)
    y = np.r_[rng.random(60) < 0.3, rng.random(60) < 0.3]
    score = rng.normal(size=120) + 2.0 * y
    fold = np.repeat([0, 1], 60)
    score[fold == 1] = 10 + 0.01 * score[fold == 1]   # fold 1: world cells above fold 0's body
    return y, score, fold


def test_out_of_fold_auroc_is_the_mean_over_folds_not_pooled():
    y, score, fold = two_folds_on_different_scales()
    per_fold = [skm.roc_auc_score(y[fold == k], score[fold == k]) for k in (0, 1)]
    pooled = skm.roc_auc_score(y, score)
    assert pooled < np.mean(per_fold) - 0.1
    assert auroc(y, score, fold) == pytest.approx(np.mean(per_fold))
    m = cell_metrics(y, score > 0.5, score, fold=fold)
    assert m["auroc"] == pytest.approx(np.mean(per_fold))
    assert cell_metrics(y, score > 0.5, score)["auroc"] == pytest.approx(pooled)
    # the decision metrics do not depend on the folds
    without = cell_metrics(y, score > 0.5, score)
    assert {k: v for k, v in m.items() if k != "auroc"} == pytest.approx(
        {k: v for k, v in without.items() if k != "auroc"}, nan_ok=True)


def test_out_of_fold_auroc_skips_folds_with_one_class():
    y, score, fold = two_folds_on_different_scales()
    fold = fold.copy()
    fold[(fold == 1) & ~y] = 2                 # fold 1 is all body, fold 2 all world
    assert auroc(y, score, fold) == pytest.approx(skm.roc_auc_score(y[fold == 0], score[fold == 0]))
    one_class_folds = np.where(y, 0, 1)
    assert np.isnan(auroc(y, score, one_class_folds))
    assert auroc(y, score, np.zeros(len(y), int)) == pytest.approx(skm.roc_auc_score(y, score))
    score[3] = np.nan
    assert np.isnan(auroc(y, score, fold))


def test_mean_and_ci_brackets_the_mean_and_narrows_with_agreement():
    rng = np.random.default_rng(1)
    wide = rng.normal(0.7, 0.1, 8)
    mean, lo, hi, n = mean_and_ci(wide)
    assert n == 8 and lo < mean < hi and mean == pytest.approx(wide.mean())
    _, lo2, hi2, _ = mean_and_ci(0.7 + (wide - 0.7) * 0.1)
    assert (hi2 - lo2) < (hi - lo) / 5
    assert mean_and_ci([0.8, 0.8, 0.8]) == pytest.approx((0.8, 0.8, 0.8, 3))
    m1, l1, h1, n1 = mean_and_ci([0.6, np.nan])
    assert (m1, n1) == (0.6, 1) and np.isnan(l1) and np.isnan(h1)
    assert mean_and_ci([np.nan])[3] == 0


@pytest.mark.parametrize("confidence", [0.9, 0.95, 0.99])
def test_mean_and_ci_is_the_seed_level_percentile_bootstrap(confidence):
    sample = np.array([0.61, 0.74, 0.58, 0.69, 0.80, np.nan])
    v = sample[~np.isnan(sample)]
    idx = np.random.default_rng(BOOTSTRAP_SEED).integers(0, len(v), size=(4000, len(v)))
    means = v[idx].mean(axis=1)
    low, high = np.percentile(means, [50 * (1 - confidence), 50 * (1 + confidence)])
    got = mean_and_ci(sample, confidence=confidence)
    assert got == pytest.approx((v.mean(), low, high, len(v)), rel=1e-12)
    assert v.min() <= got[1] < got[2] <= v.max()
    ref = scipy_stats.bootstrap((v,), np.mean, confidence_level=confidence, method="percentile",
                                n_resamples=4000, rng=np.random.default_rng(3)).confidence_interval
    assert got[1:3] == pytest.approx((ref.low, ref.high), abs=0.01)


def test_mean_and_ci_at_three_seeds_is_their_range_and_undefined_for_one():
    mean, lo, hi, n = mean_and_ci([0.5, 0.6, 0.7])
    assert n == 3 and mean == pytest.approx(0.6)
    assert (lo, hi) == pytest.approx((0.5, 0.7))   # each extreme is resampled thrice with p = 1/27 > 2.5 %
    mean, lo, hi, n = mean_and_ci([0.97, 0.99, 1.0, 1.0])
    assert 0.97 <= lo <= hi <= 1.0                  # never beyond a bounded metric's range
    m1, l1, h1, n1 = mean_and_ci([0.42])
    assert (m1, n1) == (0.42, 1) and np.isnan(l1) and np.isnan(h1)
    with pytest.raises(TypeError):
        mean_and_ci([0.5, 0.6], seed=0)     # the resamples come from a fixed seed
    with pytest.raises(ValueError, match="confidence"):
        mean_and_ci([0.5, 0.6], confidence=95)
