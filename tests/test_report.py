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
from bodyx_eval.report.claims import (
    ALPHA,
    CLAIMS_V1,
    CLAIMS_V2,
    CLAIMS_V3,
    MODELS,
    PRIMARY_MODEL,
    Condition,
    Term,
    available_models,
    claims_markdown,
    decide,
    judge,
    verdict,
)
from bodyx_eval.stats import holm
from bodyx_eval.report.figures import EMPTY_CELL, cell_origins, mosaic
from bodyx_eval.report.tables import markdown, not_run, present_subsets, pure_perfect
from bodyx_eval.table_settings import CellTableSettings

PAPER4 = ("disparity", "luminance", "chroma", "edge")
NX, NY, PATCH = 16, 10, 4
FINE = [(i, j) for i in range(2, 6) for j in range(5, 10)]      # 20 cells, part 1
COARSE = [(i, j) for i in range(9, 13) for j in range(5, 10)]   # 20 cells, part 2
WORLD_EDGE_FP = [(i, j) for i in range(10) for j in (0, 1)]     # world cells edge finds invariant
BOUNDARY = [(i, 5) for i in range(2, 6)]                          # fine cells on the outline


def synthetic_table(seed: int = 0, story: bool | None = True, drop: tuple[int, int] | None = (15, 0)) -> CellTable:
    """A 16 × 10 grid of posture cells with a fine and a coarse body part.

    story=False makes disparity as variable on the fine part as on the world (C1 must
    then fail); story=None gives every cell the world's variation in every attribute
    (nothing to separate: a negative control). `drop` leaves one grid cell out (an
    excluded cell, grey in the mosaic). The top row of the fine part are boundary
    cells (body share 0.6). No measurement fails, so every failure policy agrees.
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
    if story is None:
        fine = coarse = np.zeros(q, bool)
    z[fine, 0] = low(fine.sum()) if story else high(fine.sum())       # disparity
    z[coarse, 0] = mid(coarse.sum())
    z[coarse, 1] = low(coarse.sum())                                   # luminance
    z[fine, 1] = mid(fine.sum())
    z[coarse, 2] = low(coarse.sum())                                   # chroma: fine part lost
    z[fine, 2] = mid(fine.sum())
    z[fine | coarse, 3] = low((fine | coarse).sum())                   # edge: the body ...
    edge_fp = np.array([c in WORLD_EDGE_FP for c in coords]) & (story is not None)
    z[edge_fp, 3] = low(edge_fp.sum())                                 # ... and some world
    z = np.clip(z, 0.0, 1.0)
    colours = np.where(part[:, None] == 1, [200, 40, 40], np.where(part[:, None] == 2, [40, 40, 200], [90, 160, 90]))
    patches = np.broadcast_to(colours[:, None, None, :], (q, PATCH, PATCH, 3)).astype(np.uint8)
    is_body = part > 0
    body_share = np.where(np.array([c in BOUNDARY for c in coords]), 0.6, is_body.astype(float))
    variance = 10.0 ** (3 * z)
    return CellTable(
        dataset=f"/data/synthetic-seed{seed}", attributes=list(PAPER4),
        quantizer={"name": "grid", "bins": [NX, NY]}, grid_shape=(NX, NY),
        cell_ids=np.arange(q, dtype=np.int64), counts=np.full(q, 12, dtype=np.int64),
        cell_coords=np.array(coords, dtype=np.int64), cell_centres=np.array(coords, dtype=np.float64) * 0.1,
        valid_counts=np.full((q, 4), 12, dtype=np.int64), valid_variance=variance,
        episode_counts=np.full((q, 4), 4, dtype=np.int64),
        # the world changes between episodes (most of its variance lies between them), the body does not
        within_variance=variance * np.where(is_body[:, None] | (story is None), 0.75, 0.1),
        body_share=body_share, is_body=is_body, dominant_part=part.astype(np.int64),
        part_share=np.column_stack([~is_body, fine, coarse]).astype(float),
        mean_patch=np.ascontiguousarray(patches), mean_attribute={a: np.zeros((q, 1)) for a in PAPER4},
        excluded_cells=0 if drop is None else 1, excluded_visits=0 if drop is None else 3,
        parts={1: {"name": "forearm", "texture": "fine"}, 2: {"name": "upper_arm", "texture": "coarse"},
               3: {"name": "base", "texture": "plain"}},
        varying_joints=[4, 5], n_frames=12 * q, failing=["disparity"], failure_ranges={"disparity": [0.0, 32.0]},
    )


def synthetic_result(tmp_path, seeds=(0, 1, 2), story=True, classifiers=(), control_seeds=(),
                     normalizations=("minmax", "rank")) -> AblationResult:
    """Datasets of the scene `synthetic` (telling `story`), then, with `control_seeds`,
    datasets of a scene `control` with nothing to separate."""
    settings = AblationSettings(table=CellTableSettings(PAPER4), classifiers=classifiers, normalizations=normalizations)
    paths, rows, names, scenes = [], [], [], {}
    for scene, seed_list, kind in (("synthetic", seeds, story), ("control", control_seeds, None)):
        for s in seed_list:
            table = synthetic_table(s, kind)
            table.dataset = f"/data/{scene}-seed{s}"
            paths.append(table.save(tmp_path / f"table-{scene}-{s}.npz"))
            rows += evaluate_table(table, settings, scene=scene)
            names.append(f"{scene}-seed{s}")
            scenes[names[-1]] = scene
    return AblationResult(settings, names, paths, rows, aggregate(rows), scenes=scenes)


def _agg(result, attributes, classifier, policy="zero", normalization="minmax", scene="synthetic"):
    return next(r for r in result.aggregates if (r["attributes"], r["classifier"], r["failure_policy"],
                                                 r["normalization"], r["scene"])
                == (attributes, classifier, policy, normalization, scene))


@pytest.fixture(scope="module")
def story(tmp_path_factory) -> AblationResult:
    """Three synthetic datasets that tell the paper's story and two of a control scene
    with nothing to separate, every classifier."""
    return synthetic_result(tmp_path_factory.mktemp("story"), control_seeds=(0, 1))


@pytest.mark.integration   # a whole command end to end
def test_rows_cover_every_subset_classifier_policy_and_normalization_once(tmp_path):
    result = synthetic_result(tmp_path, seeds=(0,))
    n_classifiers = len(result.settings.classifiers)
    # primary normalization: 15 subsets × every classifier but hebbian, + hebbian on the 4 singles;
    # secondary: the paper's mixture classifiers only; each under 3 failure policies
    assert len(result.rows) == 3 * (15 * (n_classifiers - 1) + 4 + 15 * 2)
    keys = [(r["attributes"], r["classifier"], r["failure_policy"], r["normalization"]) for r in result.rows]
    assert len(set(keys)) == len(keys)
    assert {r["attributes"] for r in result.rows if r["classifier"] == "hebbian"} == set(PAPER4)
    assert len(result.aggregates) == len(result.rows)


@pytest.mark.integration   # a whole command end to end
def test_the_paper_story_is_measured(story):
    result = story
    d, lum = _agg(result, "disparity", "paper"), _agg(result, "luminance", "paper")
    assert d["recall_fine_pure"] > 0.9 and d["recall_coarse_pure"] < 0.2
    assert lum["recall_coarse_pure"] > 0.9 and lum["recall_fine_pure"] < 0.2
    both = _agg(result, "disparity+luminance", "paper")
    assert both["recall_fine_pure"] > 0.9 and both["recall_coarse_pure"] > 0.9
    chance = _agg(result, "disparity+luminance+chroma+edge", "chance")
    assert abs(chance["balanced_accuracy"] - 0.5) < 0.15
    # The ceiling's training folds leave out a one-cell buffer around each test block, so a
    # 4-cell-wide part is learnt from fewer of its cells than without the buffer.
    assert _agg(result, "disparity+luminance+chroma+edge", "forest-oracle")["balanced_accuracy"] > 0.8
    assert d["balanced_accuracy_ci_low"] <= d["balanced_accuracy"] <= d["balanced_accuracy_ci_high"]
    assert d["n_datasets"] == 3 and d["n_pure"] == 3 * (d["n_cells"] // 3 - len(BOUNDARY))


@pytest.mark.integration   # the synthetic story's whole ablation (the story fixture)
def test_pure_cell_scores_leave_the_boundary_out(story):
    table = synthetic_table(0)
    ceiling = pure_perfect(table)
    n_body = int(table.is_body.sum())
    assert ceiling["recall"] == pytest.approx((n_body - len(BOUNDARY)) / n_body)
    assert ceiling["recall_coarse"] == 1.0 and ceiling["recall_fine"] == pytest.approx(16 / 20)
    row = next(r for r in story.rows if (r["attributes"], r["classifier"], r["dataset"], r["failure_policy"],
                                         r["normalization"]) == ("luminance", "paper", "synthetic-seed0", "zero",
                                                                 "minmax"))
    assert row["n_pure_body"] == n_body - len(BOUNDARY)
    # luminance misses the fine part, boundary cells included: on pure cells fewer fine cells are counted
    assert row["recall_fine_pure"] <= 0.2


@pytest.mark.integration   # the synthetic story's whole ablation (the story fixture)
def test_claims_hold_when_the_data_tell_the_story(story):
    """Every v1 claim holds on the story. So does every v2 claim but C4: in the story,
    edge direction is invariant on 20 world cells, which the four-attribute mixture
    takes for body while disparity + luminance does not, so all four fall below the
    best pair, which is exactly what v2's C4 tests and v1's cannot see."""
    for version, claims in (("v1", CLAIMS_V1), ("v2", CLAIMS_V2)):
        for claim in claims:
            for policy in story.settings.failure_policies:
                judged = [judge(story, c, policy) for c in claim.conditions]
                expected = "does not hold" if (version, claim.key) == ("v2", "C4") else "holds"
                assert verdict(judged).startswith(expected), (version, claim.key, policy, judged)
                if expected == "does not hold":
                    assert [j.holds for j in judged] == [False, True, True]
    text = claims_markdown(story)
    v1v2 = text.split("## Earlier rules, kept beside v3", 1)[1].split("\n## ", 1)[0]
    summary = [line for line in v1v2.splitlines() if line.startswith("| C")]
    assert len(summary) == 6 and all(line.count("holds") >= 3 for line in summary)
    assert "v2 · `sgbm-exclude`" in text


def _with_primary(result: AblationResult) -> AblationResult:
    """The result with the primary model's disparity attribute added: every row of a set
    holding `disparity` copied under the primary's attribute name (the same numbers)."""
    primary = next(m for m in MODELS if m.key == PRIMARY_MODEL)
    copies = [{**r, "attributes": r["attributes"].replace("disparity", primary.disparity)} for r in result.rows
              if "disparity" in r["attributes"].split("+")]
    settings = AblationSettings(table=CellTableSettings((*PAPER4, primary.disparity)),
                                classifiers=result.settings.classifiers,
                                normalizations=result.settings.normalizations)
    rows = result.rows + copies
    return AblationResult(settings, result.datasets, result.table_paths, rows, aggregate(rows), scenes=result.scenes)


@pytest.mark.integration   # a whole command end to end
def test_v3_holds_what_survives_holm_over_its_family_and_three_seeds_cannot(tmp_path):
    """v3 decides by exact sign-flip tests with Holm over every (claim, model) of the table:
    with 10 seeds that all meet a condition the smallest p is 1/1024 and survives the
    correction; with 3 seeds the smallest p is 1/8, so a claim whose means hold is only
    "not shown"; a mean that fails a condition is "does not hold" whatever the test."""
    ten = _with_primary(synthetic_result(tmp_path / "ten", seeds=tuple(range(10)), classifiers=("paper",),
                                         normalizations=("minmax",)))
    models = available_models(ten)
    assert models[0].key == PRIMARY_MODEL and len(models) == 4    # bm-raw + the three policies of `disparity`
    decided = decide(ten, models)
    v3 = {k: d for k, d in decided.items() if k[0] == "v3"}
    assert {d.family for d in v3.values()} == {len(CLAIMS_V3) * len(models)}
    keys = sorted(v3)
    np.testing.assert_allclose([v3[k].p_adjusted for k in keys], holm([v3[k].p for k in keys]))
    for claim in ("C1", "C2", "C4a"):
        d = v3[("v3", claim, PRIMARY_MODEL)]
        assert d.verdict == "holds" and d.p_adjusted < ALPHA, (claim, d)
        assert d.p == pytest.approx(2.0 ** -10)
    text = claims_markdown(ten)
    lead = text.split("## Earlier rules", 1)[0]
    assert f"`{PRIMARY_MODEL}` (primary)" in lead and f"{len(CLAIMS_V3) * len(models)} v3 verdicts" in lead

    three = _with_primary(synthetic_result(tmp_path / "three", seeds=(0, 1, 2), classifiers=("paper",),
                                           normalizations=("minmax",)))
    for (version, claim, model), d in decide(three, available_models(three)).items():
        if version == "v3" and all(j.holds for j in d.judged):
            assert d.verdict == "not shown" and d.p >= 1 / 8, (claim, model, d)

    fails = synthetic_result(tmp_path / "fails", seeds=tuple(range(10)), story=False, classifiers=("paper",),
                             normalizations=("minmax",))
    assert decide(fails, available_models(fails))[("v3", "C1", "sgbm-zero")].verdict == "does not hold"


@pytest.mark.integration   # the synthetic story's whole ablation (the story fixture)
def test_claims_without_the_primary_model_say_so(story):
    text = claims_markdown(story)
    assert f"The primary measurement model `{PRIMARY_MODEL}` was not in this run" in text


@pytest.mark.integration   # a whole command end to end
def test_claim_c1_fails_when_disparity_does_not_find_the_fine_part(tmp_path):
    result = synthetic_result(tmp_path, story=False, classifiers=("paper",))
    for claims in (CLAIMS_V1, CLAIMS_V2):
        c1 = next(c for c in claims if c.key == "C1")
        judged = [judge(result, c, "zero") for c in c1.conditions]
        assert verdict(judged).startswith("does not hold")
        assert judged[0].mean < 0.3 and judged[0].n == 3


@pytest.mark.integration   # a whole command end to end
def test_v2_c3_needs_complementarity_not_just_recall(tmp_path):
    """Disparity + luminance no better than disparity alone: v2's C3 must fail on its
    complementarity condition (here luminance carries no information at all)."""
    result = synthetic_result(tmp_path, classifiers=("paper",), normalizations=("minmax",))
    for r in result.rows:
        if r["attributes"] == "disparity+luminance":
            twin = next(x for x in result.rows if (x["attributes"], x["dataset"], x["classifier"],
                                                   x["failure_policy"]) == ("disparity", r["dataset"],
                                                                            r["classifier"], r["failure_policy"]))
            r["balanced_accuracy"] = twin["balanced_accuracy"]
    c3 = next(c for c in CLAIMS_V2 if c.key == "C3")
    assert not judge(result, c3.conditions[0], "zero").holds


def test_claim_needing_a_missing_attribute_is_undetermined(tmp_path):
    settings = AblationSettings(table=CellTableSettings(("disparity", "luminance")), classifiers=("paper",))
    table = synthetic_table(0)
    rows = evaluate_table(table, settings, scene="s")
    result = AblationResult(settings, ["s0"], [table.save(tmp_path / "t.npz")], rows, aggregate(rows),
                            scenes={"s0": "s"})
    c4 = next(c for c in CLAIMS_V1 if c.key == "C4")
    judged = [judge(result, c, "zero") for c in c4.conditions]
    assert verdict(judged) == "undetermined" and all(j.missing for j in judged)
    assert "not in this run" in claims_markdown(result)


@pytest.mark.integration   # the synthetic story's whole ablation (the story fixture)
def test_a_threshold_inside_the_interval_is_not_robust_and_outside_it_is(story):
    """Thresholds placed against the 95 % bootstrap interval of the seeds (at n = 3 it is
    their range, min to max, computed here by hand, not by judge): just inside either end is
    "not robust", just outside is robust either way."""
    candidates = [(tuple(a.split("+")), m) for a in ("disparity", "luminance", "disparity+luminance")
                  for m in ("balanced_accuracy", "mcc", "recall_fine", "auroc")]
    for attributes, metric in candidates:   # the first term whose seeds differ: an interval of width > 0
        per_dataset = [r[metric] for r in story.rows
                       if r["attributes"] == "+".join(attributes) and r["classifier"] == "paper"
                       and r["scene"] == "synthetic" and r["failure_policy"] == "zero" and r["normalization"] == "minmax"]
        if np.ptp(per_dataset) > 1e-6:
            break
    else:
        pytest.fail("no paper row of the synthetic story varies over seeds")
    mean = float(np.mean(per_dataset))
    low, high = min(per_dataset), max(per_dataset)
    step = 1e-3 * (high - low)
    cases = {low + step: (True, False), high - step: (False, False), low - step: (True, True),
             high + step: (False, True)}
    for threshold, (holds, robust) in cases.items():
        j = judge(story, Condition(Term(attributes, metric), ">=", threshold), "zero")
        assert (j.holds, j.robust) == (holds, robust), (threshold, low, high, j)
    inside = judge(story, Condition(Term(attributes, metric), ">=", low + step), "zero")
    assert verdict([inside]) == "holds (not robust)"


@pytest.mark.integration   # the synthetic story's whole ablation (the story fixture)
def test_the_negative_control_shows_no_separation_and_the_story_does(story, tmp_path):
    out = tmp_path / "report"
    write_report(story, out, figures="none")
    md = (out / "ablation.md").read_text()
    section = md.split("## Is there a separation at all?")[1].split("\n## ")[0]
    rows = [line for line in section.splitlines() if line.startswith("| `")]
    story_rows = [r for r in rows if r.startswith("| `synthetic`") and "disparity+luminance+chroma+edge" in r]
    control_rows = [r for r in rows if r.startswith("| `control`") and "disparity+luminance+chroma+edge" in r]
    assert story_rows and all("**separation**" in r for r in story_rows)
    assert control_rows and all("**no separation**" in r for r in control_rows)
    assert _agg(story, "disparity+luminance+chroma+edge", "paper", scene="control")["separation"] < 0.5


def test_mosaic_puts_each_patch_on_its_grid_cell():
    table = synthetic_table(0, drop=(15, 0))
    image = mosaic(table)
    assert image.shape == (NY * PATCH, NX * PATCH, 3)
    i = int(np.flatnonzero((table.cell_coords == [3, 7]).all(axis=1))[0])
    x, y = cell_origins(table)[i]
    assert (x, y) == (3 * PATCH, 7 * PATCH)
    np.testing.assert_array_equal(image[y:y + PATCH, x:x + PATCH], table.mean_patch[i])
    assert (image[0:PATCH, 15 * PATCH:16 * PATCH] == EMPTY_CELL).all()   # the dropped cell


@pytest.mark.integration   # a whole command end to end
def test_report_writes_every_file_and_they_read_back(story, tmp_path):
    result = story
    out = tmp_path / "report"
    paths = write_report(result, out)
    assert all(p.is_file() for p in paths)
    for name in ("ablation.csv", "ablation.md", "claims.md", "run.json"):
        assert (out / name).is_file()
    frame = pd.read_csv(out / "ablation.csv")
    n_rows = len(result.rows) // len(result.datasets)
    assert len(frame) == len(result.rows) + 2 * n_rows     # per dataset, then one aggregate per scene
    assert (frame["dataset"] == AGGREGATE).sum() == 2 * n_rows
    assert {"recall_fine_ci_low", "auroc_ci_high", "fit_stability", "recall_pure", "note"} <= set(frame.columns)
    figures = out / "figures" / "synthetic-seed0"
    expected = ({f"hist-disparity-{p}" for p in ("zero", "exclude", "random")} | {f"hist-{a}" for a in PAPER4[1:]}
                | {"scatter-disparity-luminance", "correction-image", "truth"})
    expected |= {f"extracted-{subset_label(s)}" for s in PAPER_SETS}
    assert {p.stem for p in figures.glob("*.png")} == expected
    assert (out / "figures" / "control-seed0").is_dir()   # the first dataset of each scene
    assert (out / "figures" / "summary-policies.png").is_file() and "summary-policies.png" in (out / "ablation.md").read_text()
    for png in figures.glob("*.png"):
        assert mpimg.imread(png).ndim == 3
    md = (out / "ablation.md").read_text()
    first_table = md.split("## The paper's attribute sets, classifier `paper`")[1]
    rows = [line.split("|")[1].strip() for line in first_table.splitlines() if line.startswith("| ")][1:]
    assert list(dict.fromkeys(rows))[:4] == ["disparity", "luminance", "disparity+luminance",
                                             "disparity+luminance+chroma+edge"]
    assert "lda-oracle †" in md and "uses the ground-truth labels" in md
    assert not list(out.rglob(".*.tmp-*"))   # no temporary file left behind


def test_present_subsets_put_the_papers_sets_first(tmp_path):
    result = synthetic_result(tmp_path, seeds=(0,), classifiers=("paper",))
    order = present_subsets(result)
    assert order[:4] == [subset_label(s) for s in PAPER_SETS]
    assert sorted(order) == sorted(subset_label(s) for s in attribute_subsets(PAPER4))


def test_degenerate_table_gives_clear_rows_not_a_crash(tmp_path):
    table = synthetic_table(0)
    table.valid_variance[:, 0] = 1.0  # an attribute whose cells all have the same variance
    settings = AblationSettings(table=CellTableSettings(("disparity",)), classifiers=("paper", "otsu", "hebbian"),
                                failure_policies=("zero",), normalizations=("minmax",))
    rows = evaluate_table(table, settings)
    paper = next(r for r in rows if r["classifier"] == "paper")
    assert paper["predicted_body"] == 0 and "identical observing variances" in paper["note"]
    assert math.isnan(paper["precision"]) and paper["recall"] == 0.0


def test_a_table_with_one_cell_is_a_clear_error():
    table = synthetic_table(0)
    keep = np.zeros(table.q, bool)
    keep[0] = True
    for name in ("cell_ids", "counts", "cell_coords", "cell_centres", "valid_counts", "valid_variance",
                 "within_variance", "episode_counts", "body_share", "is_body", "dominant_part", "part_share", "mean_patch"):
        setattr(table, name, getattr(table, name)[keep])
    with pytest.raises(BodyxError, match="only 1 posture cell.*at least 2"):
        evaluate_table(table, AblationSettings(table=CellTableSettings(("disparity",)), classifiers=("paper",)))


def _sections(md: str) -> dict[str, str]:
    """ablation.md's sections by heading (text up to the next heading)."""
    parts = md.split("\n## ")
    return {part.split("\n", 1)[0]: part.split("\n", 1)[1] if "\n" in part else "" for part in parts[1:]}


def test_a_run_without_paper_says_what_was_not_run_instead_of_verdicts(tmp_path):
    """No `paper`, no ceiling, one normalization, one scene of one dataset: every section
    that needs the missing piece says so, none prints "undetermined", "n/a" or a ceiling
    verdict about ceilings that were not run."""
    result = synthetic_result(tmp_path, seeds=(0,), classifiers=("kmeans",), normalizations=("minmax",))
    assert set(not_run(result)) == {"paper", "ceiling", "chance", "normalization", "control", "single"}
    claims = claims_markdown(result)
    assert "Claims not judged: they need classifier `paper`" in claims and "--classifiers kmeans" in claims
    assert "undetermined" not in claims
    md = markdown(result, result.tables(), {}, tmp_path / "r")
    sections = _sections(md)
    assert "the claims are not judged" in md.split("\n## ")[0]
    assert "Not tabulated: they need classifier `paper`" in sections["The paper's attribute sets"]
    assert sections["Ceilings"].strip().startswith("No supervised ceiling was run (add `forest-oracle`")
    assert "beats the best supervised ceiling" not in md
    assert "only one normalization (`minmax`) was run" in sections["Sensitivity to the normalization"]
    assert "Not judged: both separation rules read classifier `paper`" in \
        sections["Is there a separation at all? (the negative control)"]
    assert "No `chance` row was run" in sections["Classifiers"]
    assert "have one dataset" in md.split("\n## ")[0]
    assert "n/a" not in md


@pytest.mark.integration   # a whole command end to end
def test_a_run_with_paper_but_no_control_or_second_policy_says_so(tmp_path):
    settings = AblationSettings(table=CellTableSettings(PAPER4), classifiers=("paper", "chance"),
                                normalizations=("minmax",), failure_policies=("zero",))
    paths, rows, names = [], [], []
    for seed in (0, 1):
        table = synthetic_table(seed)
        paths.append(table.save(tmp_path / f"t{seed}.npz"))
        rows += evaluate_table(table, settings, scene="synthetic")
        names.append(f"synthetic-seed{seed}")
    result = AblationResult(settings, names, paths, rows, aggregate(rows), scenes=dict.fromkeys(names, "synthetic"))
    assert set(not_run(result)) == {"ceiling", "normalization", "control"}
    md = markdown(result, result.tables(), {}, tmp_path / "r")
    assert "no control scene beside it" in _sections(md)["Is there a separation at all? (the negative control)"]
    assert "`exclude`: fewer than" not in md   # the exclude policy was not run
    claims = claims_markdown(result)
    skipped = next(line for line in claims.splitlines() if line.startswith("Models not judged in this run: "))
    assert "`sgbm-exclude` (failure policy `exclude` not run" in skipped
    assert "`bm-raw` (attribute `disparity_bm` not computed" in skipped
    assert "With n = 2 dataset(s) no v3 claim can hold" in claims


@pytest.mark.integration   # the synthetic story's whole ablation (the story fixture)
def test_a_run_with_everything_has_no_not_run_lines(story):
    assert not_run(story) == {}
    md = markdown(story, story.tables(), {}, story.table_paths[0].parent / "r")
    assert "Not in this run" not in md and "Not tabulated" not in md
