"""The report (tables, claims, figures) on cell tables whose answer is known.

The tables are synthetic on purpose: their observing variances follow the paper's
story by construction (disparity invariant on the fine part only, luminance on the
coarse part only, edge direction invariant on some of the world too), so the claims
checker must say "holds" for C1-C4 on them and "does not hold" when the story is
broken. The real pipeline on a generated dataset is tests/test_ablation.py.
"""
from __future__ import annotations

import math

import matplotlib.image as mpimg
import numpy as np
import pandas as pd
import pytest

from bodyx_eval.ablation import (
    AGGREGATE,
    PAPER_SETS,
    AblationResult,
    AblationSettings,
    aggregate,
    attribute_subsets,
    evaluate_table,
    subset_label,
)
from bodyx_eval.cells import CellTable
from bodyx_eval.errors import BodyxError
from bodyx_eval.report import write_report
from bodyx_eval.report.claims import CLAIMS, Condition, Term, claims_markdown, judge, verdict
from bodyx_eval.report.figures import EMPTY_CELL, cell_origins, mosaic
from bodyx_eval.report.tables import ordered_subsets

PAPER4 = ("disparity", "luminance", "chroma", "edge")
NX, NY, PATCH = 16, 10, 4
FINE = [(i, j) for i in range(2, 6) for j in range(5, 10)]      # 20 cells, part 1
COARSE = [(i, j) for i in range(9, 13) for j in range(5, 10)]   # 20 cells, part 2
WORLD_EDGE_FP = [(i, 0) for i in range(12)]                     # world cells edge finds invariant


def synthetic_table(seed: int = 0, story: bool = True, drop: tuple[int, int] | None = (15, 0)) -> CellTable:
    """A 16 × 10 grid of posture cells with a fine and a coarse body part.

    story=False makes disparity as variable on the fine part as on the world (C1 must
    then fail). `drop` leaves one grid cell out (an excluded cell, grey in the mosaic).
    """
    rng = np.random.default_rng(seed)
    coords = [(i, j) for j in range(NY) for i in range(NX) if (i, j) != drop]
    q = len(coords)
    part = np.array([1 if c in FINE else 2 if c in COARSE else 0 for c in coords])
    def low(n):    # invariant
        return rng.normal(0.15, 0.05, n)

    def mid(n):    # varies, less than the world
        return rng.normal(0.60, 0.05, n)

    def high(n):   # the world's variation
        return rng.normal(0.75, 0.06, n)

    z = high((q, 4))
    fine, coarse = part == 1, part == 2
    z[fine, 0] = low(fine.sum()) if story else high(fine.sum())       # disparity
    z[coarse, 0] = mid(coarse.sum())
    z[coarse, 1] = low(coarse.sum())                                   # luminance
    z[fine, 1] = mid(fine.sum())
    z[coarse, 2] = low(coarse.sum())                                   # chroma: fine part lost
    z[fine, 2] = mid(fine.sum())
    z[fine | coarse, 3] = low((fine | coarse).sum())                   # edge: the body ...
    edge_fp = np.array([c in WORLD_EDGE_FP for c in coords])
    z[edge_fp, 3] = low(edge_fp.sum())                                 # ... and some world
    z = np.clip(z, 0.0, 1.0)
    colours = np.where(part[:, None] == 1, [200, 40, 40], np.where(part[:, None] == 2, [40, 40, 200], [90, 160, 90]))
    patches = np.broadcast_to(colours[:, None, None, :], (q, PATCH, PATCH, 3)).astype(np.uint8)
    is_body = part > 0
    return CellTable(
        dataset=f"/data/synthetic-seed{seed}", attributes=list(PAPER4),
        quantizer={"name": "grid", "bins": [NX, NY]}, grid_shape=(NX, NY),
        cell_ids=np.arange(q, dtype=np.int64), counts=np.full(q, 12, dtype=np.int64),
        cell_coords=np.array(coords, dtype=np.int64), cell_centres=np.array(coords, dtype=np.float64) * 0.1,
        variance=10.0 ** (3 * z), z=z, failed_match_share=np.zeros(q), body_share=is_body.astype(float),
        is_body=is_body, dominant_part=part.astype(np.int64),
        part_share=np.column_stack([~is_body, fine, coarse]).astype(float),
        mean_patch=np.ascontiguousarray(patches), mean_attribute={a: np.zeros((q, 1)) for a in PAPER4},
        excluded_cells=0 if drop is None else 1, excluded_visits=0 if drop is None else 3,
        parts={1: {"name": "forearm", "texture": "fine"}, 2: {"name": "upper_arm", "texture": "coarse"},
               3: {"name": "base", "texture": "plain"}},
        varying_joints=[4, 5], n_frames=12 * q,
    )


def synthetic_result(tmp_path, seeds=(0, 1, 2), story=True, classifiers=()) -> AblationResult:
    settings = AblationSettings(attributes=PAPER4, classifiers=classifiers)
    paths, rows = [], []
    for s in seeds:
        table = synthetic_table(s, story)
        paths.append(table.save(tmp_path / f"table-{s}.npz"))
        rows += evaluate_table(table, attribute_subsets(PAPER4), settings.classifiers, seed=0)
    return AblationResult(settings, [f"synthetic-seed{s}" for s in seeds], paths, rows, aggregate(rows))


@pytest.fixture(scope="module")
def story(tmp_path_factory) -> AblationResult:
    """Three synthetic datasets that tell the paper's story, every classifier."""
    return synthetic_result(tmp_path_factory.mktemp("story"))


def test_rows_cover_every_subset_and_classifier_once(tmp_path):
    result = synthetic_result(tmp_path, seeds=(0,))
    # 15 subsets × 6 classifiers, + hebbian on the 4 single attributes only
    assert len(result.rows) == 15 * 6 + 4
    keys = [(r["attributes"], r["classifier"]) for r in result.rows]
    assert len(set(keys)) == len(keys)
    assert {r["attributes"] for r in result.rows if r["classifier"] == "hebbian"} == set(PAPER4)
    assert len(result.aggregates) == len(result.rows)


def test_the_paper_story_is_measured(story):
    result = story
    agg = {(r["attributes"], r["classifier"]): r for r in result.aggregates}
    d, lum = agg[("disparity", "paper")], agg[("luminance", "paper")]
    assert d["recall_fine"] > 0.9 and d["recall_coarse"] < 0.2
    assert lum["recall_coarse"] > 0.9 and lum["recall_fine"] < 0.2
    both = agg[("disparity+luminance", "paper")]
    assert both["recall_fine"] > 0.9 and both["recall_coarse"] > 0.9
    chance = agg[("disparity+luminance+chroma+edge", "chance")]
    assert abs(chance["balanced_accuracy"] - 0.5) < 0.15
    assert agg[("disparity+luminance+chroma+edge", "lda-oracle")]["balanced_accuracy"] > 0.9
    assert d["balanced_accuracy_ci_low"] <= d["balanced_accuracy"] <= d["balanced_accuracy_ci_high"]
    assert d["n_datasets"] == 3


def test_claims_hold_when_the_data_tell_the_story(story):
    result = story
    for claim in CLAIMS:
        judged = [judge(result, c) for c in claim.conditions]
        assert verdict(judged).startswith("holds"), (claim.key, judged)
    text = claims_markdown(result)
    assert "| C1 |" in text and "**does not hold" not in text


def test_claim_c1_fails_when_disparity_does_not_find_the_fine_part(tmp_path):
    result = synthetic_result(tmp_path, story=False, classifiers=("paper",))
    c1 = next(c for c in CLAIMS if c.key == "C1")
    judged = [judge(result, c) for c in c1.conditions]
    assert verdict(judged).startswith("does not hold")
    assert judged[0].mean < 0.3 and judged[0].n == 3


def test_claim_needing_a_missing_attribute_is_undetermined(tmp_path):
    settings = AblationSettings(attributes=("disparity", "luminance"), classifiers=("paper",))
    table = synthetic_table(0)
    rows = evaluate_table(table, attribute_subsets(settings.attributes), settings.classifiers)
    result = AblationResult(settings, ["s0"], [table.save(tmp_path / "t.npz")], rows, aggregate(rows))
    c4 = next(c for c in CLAIMS if c.key == "C4")
    judged = [judge(result, c) for c in c4.conditions]
    assert verdict(judged) == "undetermined" and all(j.missing for j in judged)
    assert "not in this run" in claims_markdown(result)


def test_an_interval_containing_the_threshold_is_flagged_not_robust(story):
    result = story
    per_dataset = [r["recall_fine"] for r in result.rows
                   if r["attributes"] == "disparity" and r["classifier"] == "paper"]
    threshold = float(np.mean(per_dataset))
    if np.ptp(per_dataset) == 0:   # identical values: a zero-width interval still contains it
        threshold = per_dataset[0]
    j = judge(result, Condition(Term(("disparity",), "recall_fine"), ">=", threshold))
    assert j.holds and not j.robust
    assert verdict([j]) == "holds (not robust)"


def test_mosaic_puts_each_patch_on_its_grid_cell():
    table = synthetic_table(0, drop=(15, 0))
    image = mosaic(table)
    assert image.shape == (NY * PATCH, NX * PATCH, 3)
    i = int(np.flatnonzero((table.cell_coords == [3, 7]).all(axis=1))[0])
    x, y = cell_origins(table)[i]
    assert (x, y) == (3 * PATCH, 7 * PATCH)
    np.testing.assert_array_equal(image[y:y + PATCH, x:x + PATCH], table.mean_patch[i])
    assert (image[0:PATCH, 15 * PATCH:16 * PATCH] == EMPTY_CELL).all()   # the dropped cell


def test_report_writes_every_file_and_they_read_back(story, tmp_path):
    result = story
    out = tmp_path / "report"
    paths = write_report(result, out)
    assert all(p.is_file() for p in paths)
    for name in ("ablation.csv", "ablation.md", "claims.md", "run.json"):
        assert (out / name).is_file()
    frame = pd.read_csv(out / "ablation.csv")
    assert len(frame) == 3 * 94 + 94
    assert (frame["dataset"] == AGGREGATE).sum() == 94
    assert {"recall_fine_ci_low", "auroc_ci_high", "note"} <= set(frame.columns)
    figures = out / "figures" / "synthetic-seed0"
    expected = {f"hist-{a}" for a in PAPER4} | {"scatter-disparity-luminance", "correction-image", "truth"}
    expected |= {f"extracted-{subset_label(s)}" for s in PAPER_SETS}
    assert {p.stem for p in figures.glob("*.png")} == expected
    for png in figures.glob("*.png"):
        assert mpimg.imread(png).ndim == 3
    md = (out / "ablation.md").read_text()
    first_table = md.split("## The paper's attribute sets, classifier `paper`")[1]
    rows = [line.split("|")[1].strip() for line in first_table.splitlines() if line.startswith("| ")][1:5]
    assert rows == ["disparity", "luminance", "disparity+luminance", "disparity+luminance+chroma+edge"]
    assert "lda-oracle †" in md and "uses the ground-truth labels" in md
    assert not list(out.rglob(".*.tmp-*"))   # no temporary file left behind


def test_ordered_subsets_put_the_papers_sets_first(tmp_path):
    result = synthetic_result(tmp_path, seeds=(0,), classifiers=("paper",))
    order = ordered_subsets(result)
    assert order[:4] == [subset_label(s) for s in PAPER_SETS]
    assert sorted(order) == sorted(subset_label(s) for s in attribute_subsets(PAPER4))


def test_degenerate_table_gives_clear_rows_not_a_crash(tmp_path):
    table = synthetic_table(0)
    table.z[:, 0] = 0.0  # an attribute whose cells all have the same variance
    rows = evaluate_table(table, [("disparity",)], ["paper", "otsu", "hebbian"])
    paper = next(r for r in rows if r["classifier"] == "paper")
    assert paper["predicted_body"] == 0 and "identical observing variances" in paper["note"]
    assert math.isnan(paper["precision"]) and paper["recall"] == 0.0


def test_a_table_with_one_cell_is_a_clear_error():
    table = synthetic_table(0)
    keep = np.zeros(table.q, bool)
    keep[0] = True
    for name in ("cell_ids", "counts", "cell_coords", "cell_centres", "variance", "z", "failed_match_share",
                 "body_share", "is_body", "dominant_part", "part_share", "mean_patch"):
        setattr(table, name, getattr(table, name)[keep])
    with pytest.raises(BodyxError, match="only 1 posture cell.*at least 2"):
        evaluate_table(table, [("disparity",)], ["paper"])
