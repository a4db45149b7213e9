"""Rule "separation v2" (bodyx_eval.separation: bootstrap stability, invariance gap), the
buffered spatial folds of the ceilings, and the ceilings fitted on pure cells."""
from __future__ import annotations


import numpy as np
import pytest
from sklearn.model_selection import StratifiedGroupKFold

from bodyx_eval.ablation import (PAPER_SETS, PURE_FIT_METRICS, SEPARATION_CLASSIFIER, AblationSettings,
                                 evaluate_table, subset_label)
from bodyx_eval.cells import CellTable, build_cell_table
from bodyx_eval.classifiers import get_classifier
from bodyx_eval.classifiers import protocol
from bodyx_eval.classifiers.protocol import (BUFFER_CELLS, MAX_FOLDS, buffered_train, score_cells,
                                             spatial_groups)
from bodyx_eval.groundtruth import pure_cells
from bodyx_eval.separation import INVARIANCE_MAX, STABILITY_MIN, bootstrap_stability, invariance_gap
from bodyx_eval.table_settings import CellTableSettings

NEW_COLUMNS = ("boot_ari", "invariance_gap", "separation_v2")
PURE_FIT = tuple(f"{m}_pure_fit" for m in PURE_FIT_METRICS)


def grid(nx: int, ny: int) -> np.ndarray:
    return np.array([(i, j) for j in range(ny) for i in range(nx)], dtype=np.int64)


def chebyshev(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(len(a), len(b)) Chebyshev distances between grid coordinates, by brute force."""
    return np.abs(a[:, None, :] - b[None, :, :]).max(axis=-1)


# ---- invariance gap -----------------------------------------------------------------------
def test_invariance_gap_tells_a_body_that_varies_less_between_episodes_from_one_that_varies_more():
    """The issue's test: per cell the between-episode excess over chance; the cells called
    body put less of their variance between episodes than the world (gap < 0) in the
    first table, more in the second (gap > 0)."""
    rng = np.random.default_rng(0)
    q, k = 120, 3
    predicted = np.zeros(q, bool)
    predicted[:40] = True
    invariant_body = rng.normal(0.6, 0.05, (q, k))            # the world changed between episodes ...
    invariant_body[predicted] = rng.normal(0.0, 0.05, (40, k))  # ... the body did not
    varying_body = rng.normal(0.0, 0.05, (q, k))
    varying_body[predicted] = rng.normal(0.6, 0.05, (40, k))
    good, bad = invariance_gap(invariant_body, predicted), invariance_gap(varying_body, predicted)
    assert good < INVARIANCE_MAX < bad
    assert good == pytest.approx(np.median(invariant_body[predicted].mean(1))
                                 - np.median(invariant_body[~predicted].mean(1)))


def test_invariance_gap_averages_the_attributes_it_has_and_is_nan_with_an_empty_side():
    excess = np.array([[0.0, np.nan], [0.2, 0.4], [0.5, 0.7], [np.nan, np.nan]])
    predicted = np.array([True, True, False, True])
    # body cells: 0.0 (one attribute), 0.3; the all-NaN cell is left out; world: 0.6
    assert invariance_gap(excess, predicted) == pytest.approx(np.median([0.0, 0.3]) - 0.6)
    assert np.isnan(invariance_gap(excess, np.zeros(4, bool)))
    assert np.isnan(invariance_gap(excess, np.ones(4, bool)))


# ---- bootstrap stability ------------------------------------------------------------------
def test_bootstrap_stability_is_near_one_on_two_separated_clusters_and_deterministic():
    rng = np.random.default_rng(1)
    z = np.r_[rng.normal([0.2, 0.2], 0.05, (60, 2)), rng.normal([0.8, 0.8], 0.05, (90, 2))]
    ari = bootstrap_stability("paper", z, seed=0)
    assert ari >= 0.95
    assert bootstrap_stability("paper", z, seed=0) == ari


def test_bootstrap_stability_is_low_on_one_gaussian_blob():
    z = np.random.default_rng(0).normal(0.5, 0.1, (150, 2))
    assert bootstrap_stability("paper", z, seed=0) < STABILITY_MIN


def test_bootstrap_stability_counts_a_degenerate_fit_as_zero():
    z = np.tile([[0.3, 0.4]], (30, 1))   # identical cells: every fit calls every cell world
    assert bootstrap_stability("paper", z, seed=0) == 0.0
    assert np.isnan(bootstrap_stability("paper", np.full((5, 2), np.nan), seed=0))


# ---- buffered spatial folds ---------------------------------------------------------------
def folds_of(coords: np.ndarray, y: np.ndarray, seed: int = 0):
    groups = spatial_groups(coords)
    n_folds = min(MAX_FOLDS, len(np.unique(groups)))
    return list(StratifiedGroupKFold(n_splits=n_folds, shuffle=True, random_state=seed).split(coords, y, groups))


def test_buffered_train_leaves_out_exactly_the_cells_next_to_the_test_block():
    coords = grid(12, 12)
    y = np.random.default_rng(0).random(len(coords)) < 0.4
    for train, test in folds_of(coords, y):
        kept = buffered_train(train, test, coords, 1)
        near = chebyshev(coords[train], coords[test]).min(axis=1) <= 1
        np.testing.assert_array_equal(kept, train[~near])
        assert chebyshev(coords[kept], coords[test]).min() > 1 and near.any()
        np.testing.assert_array_equal(buffered_train(train, test, coords, 0), train)
        two = buffered_train(train, test, coords, 2)
        assert chebyshev(coords[two], coords[test]).min() > 2 and set(two) <= set(kept)
    # no grid coordinates (J = 0): no buffer
    np.testing.assert_array_equal(buffered_train(np.arange(5), np.arange(5, 8), np.zeros((8, 0), int), 1),
                                  np.arange(5))


def test_score_cells_buffers_every_training_fold_by_default(monkeypatch):
    coords = grid(12, 12)
    rng = np.random.default_rng(2)
    y = (coords[:, 0] >= 6).astype(int)
    z = np.c_[y + rng.normal(0, 0.5, len(y)), rng.normal(0, 1, len(y))]
    seen = []

    def spy(train, test, cell_coords, buffer):
        kept = buffered_train(train, test, cell_coords, buffer)
        seen.append((buffer, kept, test))
        return kept

    monkeypatch.setattr(protocol, "buffered_train", spy)
    scores = score_cells("lda-oracle", z, y, coords)
    assert np.isfinite(scores.score).all() and seen and BUFFER_CELLS == 1
    for buffer, kept, test in seen:
        assert buffer == BUFFER_CELLS and chebyshev(coords[kept], coords[test]).min() > BUFFER_CELLS


def test_with_buffer_zero_the_folds_are_the_plain_spatial_folds():
    """buffer=0 gives what the protocol gave before the buffer: one model per spatially
    grouped fold, trained on all the other folds."""
    coords = grid(12, 12)
    rng = np.random.default_rng(3)
    y = (coords[:, 1] >= 7).astype(int)
    z = np.c_[y + rng.normal(0, 0.7, len(y)), rng.normal(0, 1, len(y))]
    factory = get_classifier("lda-oracle").factory
    expected, fold = np.full(len(y), np.nan), np.full(len(y), -1)
    for k, (train, test) in enumerate(folds_of(coords, y, seed=0)):
        expected[test] = factory(0).fit(z[train], y[train]).decision_function(z[test])
        fold[test] = k
    plain = score_cells("lda-oracle", z, y, coords, random_state=0, buffer=0)
    np.testing.assert_allclose(plain.score, expected)
    np.testing.assert_array_equal(plain.fold, fold)
    buffered = score_cells("lda-oracle", z, y, coords, random_state=0)
    np.testing.assert_array_equal(buffered.fold, fold)        # same test folds, fewer training cells
    assert not np.allclose(buffered.score, plain.score)


def test_a_buffer_that_empties_a_class_gives_the_existing_note():
    """A 4 × 3 grid, one cell per block: a one-cell buffer leaves too little to train on."""
    coords = grid(4, 3)
    y = np.array([1, 1, 0, 0] * 3)
    z = np.c_[y + np.random.default_rng(4).normal(0, 0.1, 12), np.arange(12.0)]
    assert np.isfinite(score_cells("lda-oracle", z, y, coords, buffer=0).score).all()
    scores = score_cells("lda-oracle", z, y, coords)
    assert np.isnan(scores.score).all()
    assert scores.note in ("a training fold has only one class (too few body blocks)",
                           "a training fold has 2 cells or fewer")


# ---- evaluate_table ---------------------------------------------------------------------
def synthetic_table(nx: int = 12, ny: int = 12, seed: int = 0) -> CellTable:
    """A grid with a body block whose outline cells are boundary cells (body share 0.6,
    world-like z); the body varies little between episodes, the world mostly between."""
    rng = np.random.default_rng(seed)
    coords = grid(nx, ny)
    q = len(coords)
    inside = (coords[:, 0] >= 2) & (coords[:, 0] <= 9) & (coords[:, 1] >= 3) & (coords[:, 1] <= 9)
    core = (coords[:, 0] >= 3) & (coords[:, 0] <= 8) & (coords[:, 1] >= 4) & (coords[:, 1] <= 8)
    body_share = np.where(core, 1.0, np.where(inside, 0.6, 0.0))
    is_body = body_share > 0.5
    z = rng.normal(0.75, 0.06, (q, 2))
    z[core] = rng.normal(0.2, 0.05, (core.sum(), 2))
    variance = 10.0 ** (3 * np.clip(z, 0, 1))
    return CellTable(
        dataset="/data/synthetic-separation", attributes=["disparity", "luminance"],
        quantizer={"name": "grid", "bins": [nx, ny]}, grid_shape=(nx, ny),
        cell_ids=np.arange(q, dtype=np.int64), counts=np.full(q, 12, dtype=np.int64),
        cell_coords=coords, cell_centres=coords * 0.1,
        valid_counts=np.full((q, 2), 12, dtype=np.int64), valid_variance=variance,
        episode_counts=np.full((q, 2), 4, dtype=np.int64),
        within_variance=variance * np.where(core[:, None], 0.75, 0.1),
        body_share=body_share, is_body=is_body, dominant_part=is_body.astype(np.int64),
        part_share=np.column_stack([1 - body_share, body_share]),
        mean_patch=np.zeros((q, 2, 2, 3), np.uint8),
        mean_attribute={a: np.zeros((q, 1)) for a in ("disparity", "luminance")},
        excluded_cells=0, excluded_visits=0, parts={1: {"name": "forearm", "texture": "fine"}},
        varying_joints=[0, 1], n_frames=12 * q,
    )


def test_world_change_is_the_median_of_the_per_cell_excess():
    table = synthetic_table()
    excess = table.between_excess()
    assert excess.shape == (table.q, 2)
    np.testing.assert_allclose(excess, table.between_share() - 3 / 11)
    np.testing.assert_allclose(table.world_change(), np.nanmedian(excess, axis=0))


SEPARATION_SETS = {subset_label(s) for s in PAPER_SETS}


def check_new_columns(rows: list[dict]) -> None:
    assert rows
    for row in rows:
        assert set(NEW_COLUMNS) | set(PURE_FIT) <= set(row)
        # the gates run for `paper` on the paper's sets under the primary normalization only
        if row["classifier"] == SEPARATION_CLASSIFIER and row["attributes"] in SEPARATION_SETS:
            assert np.isfinite(row["boot_ari"]) and np.isfinite(row["invariance_gap"])
            assert row["separation_v2"] in (0.0, 1.0) and row["separation"] in (0.0, 1.0)
        else:
            assert all(np.isnan(row[c]) for c in NEW_COLUMNS)
        if not row["uses_labels"]:
            assert all(np.isnan(row[c]) for c in PURE_FIT)


def test_evaluate_table_on_a_synthetic_story_passes_both_new_gates_and_fits_ceilings_on_pure_cells():
    table = synthetic_table()
    settings = AblationSettings(table=CellTableSettings(["disparity", "luminance"]),
                                classifiers=("paper", "kmeans", "lda-oracle", "forest-oracle"),
                                failure_policies=("zero",), normalizations=("minmax",))
    rows = evaluate_table(table, settings)
    check_new_columns(rows)
    paper = next(r for r in rows if r["classifier"] == "paper" and r["attributes"] == "disparity+luminance")
    assert paper["boot_ari"] >= STABILITY_MIN and paper["invariance_gap"] < INVARIANCE_MAX
    assert paper["separation_v2"] == float(paper["bic_gain"] >= 10 and paper["world_change"] >= 0.1)
    pure = pure_cells(table.body_share)
    for name in ("lda-oracle", "forest-oracle"):
        row = next(r for r in rows if r["classifier"] == name and r["attributes"] == "disparity+luminance")
        assert all(np.isfinite(row[c]) for c in PURE_FIT)
        z = table.normalized("zero", "minmax")
        alone = score_cells(name, z[pure], table.is_body[pure], table.cell_coords[pure])
        assert row["recall_pure_fit"] == pytest.approx(np.mean(alone.predicted[table.is_body[pure]]))
        assert row["fpr_pure_fit"] == pytest.approx(np.mean(alone.predicted[~table.is_body[pure]]))
        assert row["balanced_accuracy_pure_fit"] >= 0.9


@pytest.fixture(scope="module")
def tiny_table(tiny_dataset) -> CellTable:
    """The tiny preset on the grid tests/test_ablation.py uses."""
    return build_cell_table(tiny_dataset, CellTableSettings(["disparity", "luminance"],
                                                            quantizer={"name": "grid", "bins": [4, 3]}),
                            progress=False)


def test_evaluate_table_on_the_tiny_dataset_has_the_new_columns(tiny_table):
    settings = AblationSettings(table=CellTableSettings(["disparity", "luminance"],
                                                        quantizer={"name": "grid", "bins": [4, 3]}),
                                classifiers=("paper", "gmm-map", "kmeans", "lda-oracle"),
                                failure_policies=("zero",), normalizations=("minmax",))
    rows = evaluate_table(tiny_table, settings)
    assert {r["classifier"] for r in rows} == set(settings.classifiers)
    check_new_columns(rows)
