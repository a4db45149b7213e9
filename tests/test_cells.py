"""The one streaming pass: its cell table equals a direct batch computation on the same frames."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from bodyx_eval.attributes import CentreRegion, get_attribute
from bodyx_eval.cells import PROGRESS_EVERY, CellTable, build_cell_table
from bodyx_eval.dataset import Dataset
from bodyx_eval.errors import BodyxError
from bodyx_eval.quantizer import get_quantizer
from bodyx_eval.table_settings import CellTableSettings

ATTRS = ["disparity", "luminance", "chroma", "edge", "lbp", "match_failure"]
QUANT = {"name": "grid", "bins": 3}


@pytest.fixture(scope="module")
def table(tiny_dataset) -> CellTable:
    return build_cell_table(tiny_dataset, CellTableSettings(ATTRS, quantizer=QUANT, min_visits=3), progress=False)


@pytest.fixture(scope="module")
def batch(tiny_dataset) -> dict:
    """Every frame's attributes, cell and centre mask, kept in memory (what the pass avoids)."""
    ds = Dataset.open(tiny_dataset, verify_checksums=False)
    w, h = ds.cameras["width"], ds.cameras["height"]
    region, patch = CentreRegion.centred(w, h, 8), CentreRegion.centred(w, h, 16)
    attrs = [get_attribute(a) for a in ATTRS]
    for a in attrs:
        a.prepare(ds.cameras, region)
    cells = get_quantizer(QUANT).fit_transform(ds.joints())
    values = {a.name: [] for a in attrs}
    failed, masks, patches, episodes = [], [], [], []
    for frame in ds.iter_frames(["left_rgb", "right_rgb", "left_mask"]):
        for a in attrs:
            values[a.name].append(a.evaluate(frame, region)[0])
        failed.append(attrs[0].evaluate(frame, region)[1])
        episodes.append(frame["episode"])
        masks.append(region.crop(frame["left_mask"]).copy())
        patches.append(patch.crop(frame["left_rgb"]).astype(np.float64))
    return {
        "cells": cells,
        "values": {k: np.stack(v) for k, v in values.items()},
        "failed": np.array(failed),
        "episodes": np.array(episodes),
        "masks": np.stack(masks),
        "patches": np.stack(patches),
    }


def test_table_shapes_and_bookkeeping(table, tiny_dataset):
    q, d = table.q, len(ATTRS)
    assert table.attributes == ATTRS and table.valid_variance.shape == (q, d) and table.normalized().shape == (q, d)
    assert table.grid_shape == (3, 3) and table.cell_coords.shape == (q, 2)
    assert table.varying_joints == [0, 1]  # the head; found from the data, the arm is held still
    assert table.counts.min() >= 3
    assert table.counts.sum() + table.excluded_visits == table.n_frames == Dataset.open(tiny_dataset).n_frames
    assert table.mean_patch.shape == (q, 16, 16, 3) and table.mean_patch.dtype == np.uint8
    assert {k: v.shape for k, v in table.mean_attribute.items()} == {
        "disparity": (q, 1),
        "luminance": (q, 64),
        "chroma": (q, 2),
        "edge": (q, 2),
        "lbp": (q, 10),
        "match_failure": (q, 1),
    }
    z = table.normalized()
    assert ((z >= 0) & (z <= 1)).all()
    assert table.failing == ["disparity"] and table.failure_ranges["disparity"][0] == 0.0
    assert np.all(np.diff(table.cell_ids) > 0)


def test_streaming_variance_and_means_equal_the_batch_computation(table, batch):
    for i, cell in enumerate(table.cell_ids):
        visits = batch["cells"] == cell
        assert table.counts[i] == visits.sum()
        for k, name in enumerate(ATTRS):
            valid = visits & ~batch["failed"] if name == "disparity" else visits
            x = batch["values"][name][valid]
            assert table.valid_counts[i, k] == valid.sum()
            if not valid.any():
                assert np.isnan(table.valid_variance[i, k]) and np.isnan(table.mean_attribute[name][i]).all()
                continue
            assert table.valid_variance[i, k] == pytest.approx(np.var(x, axis=0).sum(), rel=1e-9, abs=1e-12)
            np.testing.assert_allclose(table.mean_attribute[name][i], x.mean(axis=0), rtol=1e-9, atol=1e-12)
            # within-episode part: squared distances to each episode's own mean
            within = sum(((x[e == batch["episodes"][valid]] - x[e == batch["episodes"][valid]].mean(axis=0)) ** 2).sum()
                         for e in np.unique(batch["episodes"][valid])) / valid.sum()
            assert table.within_variance[i, k] == pytest.approx(within, rel=1e-9, abs=1e-12)
        assert table.failed_match_share[i] == pytest.approx(batch["failed"][visits].mean())
        f = batch["failed"][visits].mean()
        assert table.valid_variance[i, ATTRS.index("match_failure")] == pytest.approx(f * (1 - f))
        mean_patch = np.clip(np.rint(batch["patches"][visits].mean(axis=0)), 0, 255)
        np.testing.assert_array_equal(table.mean_patch[i], mean_patch)


def test_ground_truth_is_the_share_of_mostly_robot_visits(table, batch):
    robot_visit = (batch["masks"] > 0).mean(axis=(1, 2)) > 0.5
    for i, cell in enumerate(table.cell_ids):
        visits = batch["cells"] == cell
        share = robot_visit[visits].mean()
        assert table.body_share[i] == pytest.approx(share)
        assert table.is_body[i] == (share > 0.5)
        if table.is_body[i]:
            pixels = np.bincount(batch["masks"][visits].ravel(), minlength=table.part_share.shape[1])
            assert table.dominant_part[i] == 1 + np.argmax(pixels[1:])
        else:
            assert table.dominant_part[i] == 0
    assert set(np.unique(table.dominant_part)) <= {0, *table.parts}
    assert table.is_body.any() and not table.is_body.all()  # the tiny scene has both


def test_cells_below_min_visits_are_excluded_and_counted(tiny_dataset, batch):
    _, counts = np.unique(batch["cells"], return_counts=True)
    threshold = int(np.median(counts)) + 1
    t = build_cell_table(tiny_dataset, CellTableSettings(["chroma"], quantizer=QUANT, min_visits=threshold),
                         progress=False)
    assert t.q == (counts >= threshold).sum()
    assert t.excluded_cells == (counts < threshold).sum()
    assert t.excluded_visits == counts[counts < threshold].sum()
    with pytest.raises(BodyxError, match="no posture cell"):
        build_cell_table(tiny_dataset, CellTableSettings(["chroma"], quantizer=QUANT, min_visits=10_000),
                         progress=False)


def test_save_load_round_trip(table, tmp_path):
    path = table.save(tmp_path / "cells.npz")
    back = CellTable.load(path)
    for name, value in vars(table).items():
        other = getattr(back, name)
        if isinstance(value, np.ndarray):
            np.testing.assert_array_equal(value, other)
            assert value.dtype == other.dtype
        elif isinstance(value, dict) and name == "mean_attribute":
            assert value.keys() == other.keys()
            for k in value:
                np.testing.assert_array_equal(value[k], other[k])
        else:
            assert value == other, name
    assert not list(tmp_path.glob("*.tmp"))


def test_the_zero_policy_equals_the_variance_with_failures_as_zero(table, batch):
    zero = table.observing_variance("zero")[:, 0]
    for i, cell in enumerate(table.cell_ids):
        x = np.where(batch["failed"], 0.0, batch["values"]["disparity"][:, 0])[batch["cells"] == cell]
        assert zero[i] == pytest.approx(np.var(x), rel=1e-9, abs=1e-12)


def test_policies_only_change_the_attributes_that_can_fail(table):
    zero, exclude, rand = (table.observing_variance(p) for p in ("zero", "exclude", "random"))
    np.testing.assert_array_equal(zero[:, 1:], exclude[:, 1:])
    np.testing.assert_array_equal(zero[:, 1:], rand[:, 1:])
    few = table.valid_counts[:, 0] < 5
    assert np.array_equal(np.isnan(exclude[:, 0]), few)
    # `random` is expected moments, not draws: deterministic, and the seed (still accepted) changes nothing
    np.testing.assert_array_equal(table.observing_variance("random", seed=1), table.observing_variance("random", seed=0))
    np.testing.assert_array_equal(table.normalized("random", seed=3), table.normalized("random"))


def test_random_and_random_at_a_width_follow_the_failure_range(table, batch):
    """`random` = `random@(high - low)` of disparity's failure range, and each is the
    closed form of bodyx_eval.variance on the cell's own valid visits and failures."""
    low, high = table.failure_ranges["disparity"]
    rand = table.observing_variance("random")[:, 0]
    np.testing.assert_allclose(table.observing_variance(f"random@{high - low:g}")[:, 0], rand, rtol=1e-12)
    for i, cell in enumerate(table.cell_ids):
        here = batch["cells"] == cell
        x = batch["values"]["disparity"][here, 0][~batch["failed"][here]]
        n_v, n_f = x.size, int(batch["failed"][here].sum())
        n, mu, s2 = n_v + n_f, (low + high) / 2, (high - low) ** 2 / 12
        e_ss = ((x - x.mean()) ** 2).sum() + (n_v * n_f / n) * (x.mean() - mu) ** 2 if n_v else 0.0
        e_ss += n_f * s2 * (1 - 1 / n)
        assert rand[i] == pytest.approx(e_ss / n, rel=1e-9, abs=1e-12)
    with pytest.raises(ValueError, match="random@W"):
        table.observing_variance("random@0")


def test_subset_picks_z_columns_and_failed_share_needs_disparity(table, tiny_dataset):
    np.testing.assert_array_equal(table.subset(["edge", "disparity"]), table.normalized()[:, [3, 0]])
    with pytest.raises(BodyxError, match="no attribute"):
        table.subset(["depth"])
    without = build_cell_table(tiny_dataset, CellTableSettings(["luminance"], quantizer=QUANT, min_visits=3),
                               progress=False)
    assert np.isnan(without.failed_match_share).all()
    np.testing.assert_allclose(without.normalized()[:, 0], table.subset(["luminance"])[:, 0])


def test_joint_names_do_not_change_the_result(table, tiny_dataset, tmp_path):
    renamed = Path(shutil.copytree(tiny_dataset, tmp_path / "renamed"))
    manifest = json.loads((renamed / "manifest.json").read_text())
    for j, joint in enumerate(manifest["robot"]["joints"][::-1]):
        joint["name"] = f"j{j}"  # the head joints now carry arm-like names and vice versa
    (renamed / "manifest.json").write_text(json.dumps(manifest))
    other = build_cell_table(renamed, CellTableSettings(ATTRS, quantizer=QUANT, min_visits=3), progress=False)
    np.testing.assert_array_equal(other.cell_ids, table.cell_ids)
    np.testing.assert_array_equal(other.valid_variance, table.valid_variance)


def test_progress_goes_to_the_callback_in_steps_and_adds_up(tiny_dataset, capsys):
    calls: list[int] = []
    t = build_cell_table(tiny_dataset, CellTableSettings(["luminance"], quantizer=QUANT, min_visits=1, max_frames=37),
                         on_frames=calls.append)
    assert t.n_frames == sum(calls) == 37
    assert calls == [PROGRESS_EVERY] * (37 // PROGRESS_EVERY) + [37 % PROGRESS_EVERY]
    assert t.shard_formats == ["parquet"]
    assert capsys.readouterr().err == ""  # with a callback, no bar of its own


def test_bad_attribute_requests_are_refused(tiny_dataset):
    with pytest.raises(BodyxError, match="twice"):
        CellTableSettings(["chroma", "chroma"])
    with pytest.raises(BodyxError, match="not requested"):
        CellTableSettings(["chroma"], attribute_params={"disparity": {}})


def test_world_change_is_the_between_episode_share_beyond_chance(table, batch):
    """The median over cells of 1 - within/total minus (k - 1)/(n - 1), by hand."""
    k = ATTRS.index("chroma")
    excess = []
    for i, cell in enumerate(table.cell_ids):
        visits = batch["cells"] == cell
        x, ep = batch["values"]["chroma"][visits], batch["episodes"][visits]
        total = ((x - x.mean(axis=0)) ** 2).sum()
        within = sum(((x[ep == e] - x[ep == e].mean(axis=0)) ** 2).sum() for e in np.unique(ep))
        if total > 0:
            excess.append(1 - within / total - (len(np.unique(ep)) - 1) / (len(x) - 1))
        assert table.episode_counts[i, k] == len(np.unique(ep))
    assert table.world_change()[k] == pytest.approx(np.median(excess))
