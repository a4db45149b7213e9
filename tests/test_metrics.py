"""The metrics equal scikit-learn's on the same labels; undefined cases are explicit;
the bootstrap interval behaves."""
from __future__ import annotations

import numpy as np
import pytest
from sklearn import metrics as skm

from bodyx_eval.metrics import METRICS, auroc, cell_metrics, mean_and_ci, texture_of_cells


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
    assert mean_and_ci(wide, seed=5) == mean_and_ci(wide, seed=5)
