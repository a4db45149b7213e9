"""The dense body image: keys, masks and pixel scores against an independent computation
on the frames of a tiny real dataset (PyBullet render, OpenCV stereo, scikit-learn fits)."""
from __future__ import annotations

import subprocess
import sys

import cv2
import numpy as np
import pandas as pd
import pytest
from sklearn.metrics import jaccard_score, precision_score, recall_score

from bodyx_eval.attributes import ATTRIBUTES, CentreRegion, PatchGrid, get_attribute
from bodyx_eval.attributes.disparity import MATCHERS, Disparity
from bodyx_eval.attributes.match_failure import MatchFailure
from bodyx_eval.attributes.raw_disparity import RawDisparity
from bodyx_eval.cells import PostureCells, build_cell_table
from bodyx_eval.classifiers.protocol import score_cells
from bodyx_eval.dataset import Dataset
from bodyx_eval.dense.evaluate import DENSE_MATCHER, DenseSettings, dense_attribute_params, dense_rows
from bodyx_eval.dense.masks import PixelTruth, best_key_decisions, cell_masks, key_pixels
from bodyx_eval.dense.report import seed_ceiling_check
from bodyx_eval.dense.table import DenseTable, build_dense_table
from bodyx_eval.errors import BodyxError
from bodyx_eval.table_settings import CellTableSettings, DenseTableSettings

ATTRS = ["disparity", "luminance", "chroma", "edge"]
QUANT = {"name": "grid", "bins": 3}


@pytest.fixture(scope="module")
def dense(tiny_dataset) -> DenseTable:
    return build_dense_table(tiny_dataset, DenseTableSettings(ATTRS, quantizer=QUANT, min_visits=3), progress=False)


@pytest.fixture(scope="module")
def frames(tiny_dataset, dense) -> list[dict]:
    """Every frame with its kept posture cell's index (None if dropped)."""
    ds = Dataset.open(tiny_dataset, verify_checksums=False)
    cells = PostureCells.learn(ds, QUANT, None, None)
    index = {int(c): i for i, c in enumerate(dense.posture_ids)}
    out = []
    for n, frame in enumerate(ds.iter_frames(["left_rgb", "right_rgb", "left_mask"])):
        out.append({**frame, "cell": index.get(int(cells.ids[cells.frame_cell[n]]))})
    return out


def test_grid_is_aligned_on_the_centre_region_and_windows_are_the_crops():
    image = np.random.default_rng(0).integers(0, 255, (72, 96, 3), dtype=np.uint8)
    for size, stride in ((8, 8), (8, 4), (6, 5)):
        grid = PatchGrid(96, 72, size, stride)
        centre = CentreRegion.centred(96, 72, size)
        assert centre.x0 in grid.x0s and centre.y0 in grid.y0s
        windows = grid.windows(image)
        for p in (0, grid.n // 2, grid.n - 1):
            assert np.array_equal(windows[p], grid.region(p).crop(image))
    with pytest.raises(BodyxError, match="does not fit"):
        PatchGrid(96, 72, 0, 8)


def test_patch_sums_equal_numpy_sums_over_the_crops():
    rng = np.random.default_rng(4)
    images = [rng.integers(0, 256, (72, 96, 3), dtype=np.uint8), rng.random((72, 96)) * 255 - 40,
              rng.random((72, 96)) > 0.3, rng.random((72, 96, 2))]
    for size, stride in ((8, 8), (6, 6), (8, 4)):
        grid = PatchGrid(96, 72, size, stride)
        for image in images:
            sums = grid.sums(image)
            expected = np.stack([grid.region(p).crop(image).sum(axis=(0, 1)) for p in range(grid.n)])
            if image.dtype.kind in "biu":   # integers exactly
                assert sums.dtype == np.int64 and np.array_equal(sums, expected)
            else:
                np.testing.assert_allclose(sums, expected, rtol=1e-12, atol=1e-9)


def test_composing_all_body_gives_the_union_of_patches():
    for size, stride in ((8, 8), (8, 4), (8, 11)):
        grid = PatchGrid(96, 72, size, stride)
        union = np.zeros((72, 96), dtype=bool)
        for p in range(grid.n):
            r = grid.region(p)
            union[r.y0:r.y0 + r.height, r.x0:r.x0 + r.width] = True
        assert np.array_equal(grid.compose(np.ones(grid.n, dtype=bool), fill=False), union)
        assert not grid.compose(np.zeros(grid.n, dtype=bool), fill=False).any()


def test_composing_tiles_paints_each_decision_over_its_own_patch():
    grid = PatchGrid(96, 72, 8, 8)
    decisions = np.random.default_rng(1).random(grid.n) < 0.5
    mask = grid.compose(decisions, fill=False)
    for p in range(grid.n):
        assert grid.region(p).crop(mask).all() == decisions[p] and grid.region(p).crop(mask).any() == decisions[p]
    patches = np.random.default_rng(2).integers(0, 255, (grid.n, 8, 8, 3), dtype=np.uint8)
    image = grid.compose_patches(patches)
    assert all(np.array_equal(grid.region(p).crop(image), patches[p]) for p in range(grid.n))


def test_grid_measurements_equal_the_patch_by_patch_ones(tiny_dataset, frames):
    ds = Dataset.open(tiny_dataset, verify_checksums=False)
    grid = PatchGrid(int(ds.cameras["width"]), int(ds.cameras["height"]))
    interior = [p for p in range(grid.n) if 0 < grid.region(p).x0 and grid.region(p).x0 + 8 < grid.width
                and 0 < grid.region(p).y0 and grid.region(p).y0 + 8 < grid.height]
    for name in ("luminance", "chroma", "edge"):
        attr = get_attribute(name)
        attr.prepare(ds.cameras, CentreRegion.centred(grid.width, grid.height, 8))
        for frame in frames[::17]:
            values, failed = attr.measure_grid(dict(frame), grid)
            assert not failed.any()
            expected = np.stack([attr.measure(frame, grid.region(p)) for p in interior])
            np.testing.assert_allclose(values[interior], expected, atol=1e-9, err_msg=name)


def _reference_grid(attr, frame: dict, grid: PatchGrid) -> tuple[np.ndarray, np.ndarray]:
    """The slow reference for `measure_grid`: one patch at a time. Image attributes: their
    own `measure` on the frame reflected by one pixel at the border (the whole-image
    computation's border rule), the patch shifted with it. Stereo attributes: from the
    frame's whole-image match, each supported patch's own rule with np.median."""
    if isinstance(attr, Disparity):
        disparity, valid = attr.disparity_image(dict(frame))
        support = attr.grid_support(grid)
        values, failed = np.full(grid.n, np.nan), np.zeros(grid.n, dtype=bool)
        for p in range(grid.n):
            if not support[p]:
                continue
            d, v = grid.region(p).crop(disparity), grid.region(p).crop(valid)
            if isinstance(attr, RawDisparity):
                values[p] = np.median(d)
            elif v.sum() < attr.min_valid_fraction * v.size:
                failed[p] = True
            else:
                values[p] = np.median(d[v])
        if isinstance(attr, MatchFailure):
            return np.where(support, failed.astype(float), np.nan)[:, None], np.zeros(grid.n, dtype=bool)
        return values[:, None], failed
    padded = dict(frame, left_rgb=cv2.copyMakeBorder(frame["left_rgb"], 1, 1, 1, 1, cv2.BORDER_REFLECT_101))
    shifted = [CentreRegion(r.x0 + 1, r.y0 + 1, r.width, r.height) for r in map(grid.region, range(grid.n))]
    return np.stack([attr.measure(padded, r) for r in shifted]), np.zeros(grid.n, dtype=bool)


def _every_attribute():
    """Every registered attribute, and the disparity attribute with each of its matchers."""
    return [(name, {}) for name in sorted(ATTRIBUTES)] + [("disparity", {"matcher": m}) for m in MATCHERS[1:]]


@pytest.mark.parametrize(("name", "params"), _every_attribute(), ids=lambda v: v if isinstance(v, str) else
                         "-".join(map(str, v.values())) or "default")
def test_measure_grid_equals_the_patch_by_patch_reference(tiny_dataset, frames, name, params):
    ds = Dataset.open(tiny_dataset, verify_checksums=False)
    grid = PatchGrid(int(ds.cameras["width"]), int(ds.cameras["height"]))
    attr = get_attribute(name, **params)
    attr.prepare(ds.cameras, CentreRegion.centred(grid.width, grid.height, 8))
    for frame in frames[::29]:   # a few frames, of different episodes
        values, failed = attr.measure_grid(dict(frame), grid)
        expected, expected_failed = _reference_grid(attr, frame, grid)
        assert values.shape == (grid.n, attr.dim)
        np.testing.assert_array_equal(failed, expected_failed, err_msg=name)
        np.testing.assert_allclose(values, expected, atol=1e-9, rtol=0, err_msg=name)
        if attr.can_fail:   # what the reference checks is exercised: both outcomes occur
            assert failed.any() and (~failed & attr.grid_support(grid)).any(), name


def test_the_half_resolution_match_agrees_with_the_full_one(tiny_dataset, frames):
    """Where both succeed, a half-resolution match's patch disparity is within a pixel of the
    full-resolution one's on most patches (it loses detail, not scale)."""
    ds = Dataset.open(tiny_dataset, verify_checksums=False)
    grid = PatchGrid(int(ds.cameras["width"]), int(ds.cameras["height"]))
    values = {}
    for matcher in ("sgbm", "sgbm-half"):
        attr = get_attribute("disparity", matcher=matcher)
        attr.prepare(ds.cameras, CentreRegion.centred(grid.width, grid.height, 8))
        values[matcher] = np.concatenate([attr.measure_grid(dict(f), grid)[0][:, 0] for f in frames[::7]])
    both = np.isfinite(values["sgbm"]) & np.isfinite(values["sgbm-half"])
    assert both.sum() > 50
    assert np.median(np.abs(values["sgbm"] - values["sgbm-half"])[both]) < 1.0


def test_the_dense_matcher_is_named_in_the_settings_and_a_contradiction_is_refused():
    assert dense_attribute_params({})["disparity"]["matcher"] == DENSE_MATCHER
    assert dense_attribute_params({}, "bm") == {"disparity": {"matcher": "bm"}}
    given = {"disparity": {"matcher": "sgbm", "block_size": 7}, "lbp": {"threshold": 1}}
    assert dense_attribute_params(given) == given
    assert dense_attribute_params(given, "sgbm") == given
    with pytest.raises(BodyxError, match="--matcher bm"):
        dense_attribute_params(given, "bm")
    with pytest.raises(BodyxError, match="matcher must be one of"):
        DenseTableSettings(ATTRS, dense_attribute_params({}, "sgbm-quarter"))


def test_the_disparity_band_has_no_value_under_any_failure_policy(dense, tiny_dataset):
    ds = Dataset.open(tiny_dataset, verify_checksums=False)
    disparity = get_attribute("disparity")
    disparity.prepare(ds.cameras, CentreRegion.centred(int(ds.cameras["width"]), int(ds.cameras["height"]), 8))
    grid = dense.patch_grid
    x0 = grid.x0s[dense.patch % grid.shape[1]]
    band = x0 < disparity.num_disparities + disparity.block_size // 2
    assert band.any() and (~band).any()
    k = dense.attributes.index("disparity")
    assert np.array_equal(dense.supported[:, k], ~band)
    assert (dense.valid_counts[band, k] == 0).all()
    for policy in ("zero", "exclude", "random"):
        variance = dense.observing_variance(policy)
        assert np.isnan(variance[band, k]).all() and not np.isnan(variance[~band, dense.attributes.index("luminance")]).any()
    # one frame: NaN in the band, and never called a failure there
    frame = dict(next(iter(ds.iter_frames(["left_rgb", "right_rgb"]))))
    values, failed = disparity.measure_grid(frame, grid)
    in_band = np.tile(grid.x0s < disparity.num_disparities + disparity.block_size // 2, grid.shape[0])
    assert np.isnan(values[in_band]).all() and not failed[in_band].any()


def test_a_keys_truth_is_the_mask_pixels_it_covers(dense, frames):
    grid = dense.patch_grid
    n_values = dense.part_share.shape[1]
    pixels = np.zeros((dense.q, n_values), dtype=np.int64)
    robot_visits = np.zeros(dense.q, dtype=np.int64)
    part_visits = np.zeros_like(dense.part_visits, dtype=np.int64)
    for frame in frames:
        if frame["cell"] is None:
            continue
        for p in range(grid.n):
            patch = grid.region(p).crop(frame["left_mask"]).ravel()
            key = frame["cell"] * grid.n + p
            pixels[key] += np.bincount(patch, minlength=n_values)
            robot_visits[key] += (patch > 0).mean() > 0.5
        for k in range(1, n_values):
            part_visits[frame["cell"], k - 1] += frame["left_mask"] == k
    np.testing.assert_allclose(dense.part_share, pixels / pixels.sum(axis=1, keepdims=True))
    np.testing.assert_array_equal(dense.is_body, robot_visits / dense.counts > 0.5)
    np.testing.assert_array_equal(dense.part_visits, part_visits)
    assert dense.is_body.any() and (~dense.is_body).any()


def test_pixel_scores_equal_scikit_learn_on_every_frames_mask(dense, frames):
    rng = np.random.default_rng(3)
    decisions = rng.random(dense.q) < 0.4
    masks = cell_masks(dense, decisions)
    scores = PixelTruth(dense).score(masks)
    kept = [f for f in frames if f["cell"] is not None]
    truth = np.stack([f["left_mask"] > 0 for f in kept])
    predicted = np.stack([masks[f["cell"]] for f in kept])
    # the band, independently: pixels on which the visits of a cell disagree
    band = np.zeros_like(truth)
    for cell in {f["cell"] for f in kept}:
        at = np.array([f["cell"] == cell for f in kept])
        band[at] = truth[at].any(axis=0) & ~truth[at].all(axis=0)
    for suffix, where in (("", np.ones_like(truth)), ("_interior", ~band), ("_band", band)):
        y, p = truth[where], predicted[where]
        assert scores[f"iou{suffix}"] == pytest.approx(jaccard_score(y, p))
        assert scores[f"precision{suffix}"] == pytest.approx(precision_score(y, p))
        assert scores[f"recall{suffix}"] == pytest.approx(recall_score(y, p))
    assert scores["frames_scored"] == len(kept)


def test_save_load_round_trip(dense, tmp_path):
    path = dense.save(tmp_path / "t.dense.npz")
    back = DenseTable.load(path)
    assert back.grid == dense.grid and back.patch_grid == dense.patch_grid
    for name in DenseTable.ARRAYS:
        np.testing.assert_array_equal(getattr(back, name), getattr(dense, name), err_msg=name)
    np.testing.assert_array_equal(back.normalized("random"), dense.normalized("random"))


def test_dense_rows_put_the_three_methods_side_by_side(dense, tiny_dataset):
    centre = build_cell_table(tiny_dataset, CellTableSettings(ATTRS, quantizer=QUANT, min_visits=3), progress=False)
    settings = DenseSettings(classifiers=("paper", "lda-oracle", "chance"), subsets=(("luminance",), tuple(ATTRS)))
    rows = dense_rows(dense, centre, settings)
    assert {(r["method"], r["classifier"], r["attributes"]) for r in rows} == {
        (m, c, a) for m in ("dense", "dense-per-row", "centre") for c in (*settings.classifiers, "key-bound")
        for a in ("luminance", "+".join(ATTRS))}
    for r in rows:   # the key bound is above every classifier of its method (on all pixels)
        bound = next(b for b in rows if b["classifier"] == "key-bound" and b["method"] == r["method"])
        assert np.isnan(r["iou"]) or r["iou"] <= bound["iou"] + 1e-12, r
    centre_rows = [r for r in rows if r["method"] == "centre"]
    # the centre-only method judges the centre region alone: no body claim outside it
    assert all(r["recall"] <= r["robot_px_centre"] / r["robot_px"] + 1e-12 for r in centre_rows)
    assert all(0 <= r["iou"] <= 1 for r in rows if not np.isnan(r["iou"]))


def test_fitting_on_a_sample_scores_every_row(dense):
    z = dense.subset(["luminance", "edge"])
    full = score_cells("paper", z, dense.is_body, dense.cell_coords, random_state=0)
    same = score_cells("paper", z, dense.is_body, dense.cell_coords, random_state=0, max_fit=len(z))
    np.testing.assert_array_equal(full.score, same.score)
    # buffer=0: on the tiny dataset's 4 x 3 posture grid a one-cell buffer leaves a training
    # fold with one class; what is tested here is the sampling within the training folds
    sampled = score_cells("lda-oracle", z, dense.is_body, dense.cell_coords, random_state=0, max_fit=50, buffer=0)
    assert np.isfinite(sampled.score).all() and sampled.fold is not None


@pytest.mark.integration   # a whole command end to end
def test_cli_writes_the_report_and_refuses_bad_input_in_one_line(tiny_dataset, tmp_path):
    cmd = [sys.executable, "-m", "bodyx_eval.cli", "dense", str(tiny_dataset), "--out", str(tmp_path / "d"),
           "--quantizer", '{"name": "grid", "bins": 3}', "--classifiers", "paper", "chance", "--workers", "1"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    for name in ("dense.csv", "dense.md", "figures/iou-per-subset.png", "figures/iou-per-part.png",
                 f"figures/frames-{tiny_dataset.name}.png", f"figures/body-image-{tiny_dataset.name}.png"):
        assert (tmp_path / "d" / name).is_file(), name
    bad = subprocess.run(cmd[:-2] + ["--patch", "0"], capture_output=True, text=True)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    assert bad.stderr.strip().count("\n") == 0 and "patch" in bad.stderr


def test_classifier_params_reach_the_estimators(dense):
    """DenseSettings.classifier_params are set on every fitted estimator: the forest
    ceilings of a dense run are fitted with the trees the settings name."""
    z = dense.subset(["luminance", "edge"])
    # buffer=0: the tiny dataset's 4 x 3 posture grid leaves a buffered training fold one class
    few = score_cells("forest-oracle", z, dense.is_body, dense.cell_coords, params={"n_estimators": 3}, buffer=0)
    many = score_cells("forest-oracle", z, dense.is_body, dense.cell_coords, buffer=0)
    assert not np.array_equal(few.score, many.score)
    # a forest of 3 trees votes in steps of 1/3 (x class weights): few distinct scores
    assert len(np.unique(few.score)) < len(np.unique(many.score))
    assert DenseSettings().classifier_params == {"forest-oracle": {"n_estimators": 30}}


def test_seed_ceiling_check_counts_per_ceiling_every_dataset_where_it_is_beaten():
    rows = pd.DataFrame([
        {"dataset": d, "method": "dense", "attributes": "a", "failure_policy": "zero", "classifier": c,
         "uses_labels": c != "paper", "iou": v, "iou_interior": v}
        for d, values in (("s0", {"paper": 0.5, "forest-oracle": 0.4, "key-bound": 0.9}),
                          ("s1", {"paper": 0.3, "forest-oracle": 0.6, "key-bound": 0.8}))
        for c, v in values.items()])
    text = seed_ceiling_check(rows)
    assert "`forest-oracle` beaten in 2 of 4 comparisons (largest: paper iou" in text and "s0, dense, a, zero" in text
    assert "`key-bound` beaten in 0 of 4 comparisons" in text


def test_the_key_bound_is_the_best_iou_of_any_decisions_one_per_key():
    """Against brute force over every subset of 10 keys with random pixel counts."""
    rng = np.random.default_rng(3)
    robot, world = rng.integers(0, 50, 10).astype(float), rng.integers(0, 50, 10).astype(float)
    total = int(robot.sum()) + 17                      # robot pixels no key covers
    best = best_key_decisions(robot, world, total)
    iou = lambda s: robot[s].sum() / (total + world[s].sum())
    subsets = [np.array([(m >> k) & 1 for k in range(10)], bool) for m in range(1 << 10)]
    assert iou(best) == pytest.approx(max(iou(s) for s in subsets))


def test_key_pixels_sum_the_truth_of_each_patch(dense):
    truth = PixelTruth(dense)
    robot, world = key_pixels(dense, truth)
    masks = cell_masks(dense, np.ones(dense.q, bool))
    assert robot.sum() == truth.robot[masks].sum() and world.sum() == truth.world[masks].sum()
    # a key that is body by majority has more robot than world pixels, and vice versa
    assert ((robot > world) == dense.is_body.astype(bool))[(robot + world) > 0].mean() > 0.95
