"""`bodyx-eval ablate` end to end on real generated data: every file written, numbers
consistent with the cached cell tables, resume from the cache, a process pool over
datasets, clear errors for bad input."""
from __future__ import annotations

import json
import os
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from sklearn.metrics import matthews_corrcoef, roc_auc_score

import bodyx_eval.cells
from bodyx_eval.ablation import AGGREGATE, AblationSettings, attribute_subsets, dataset_label
from bodyx_eval.ablation import plan_table as plan_dataset
from bodyx_eval.cells import CellTable, cell_table_key, evaluation_code_version
from bodyx_eval.classifiers import classifier_names, get_classifier
from bodyx_eval.classifiers.protocol import score_cells
from bodyx_eval.cli import main
from bodyx_eval.dataset import Dataset
from bodyx_eval.errors import BodyxError
from bodyx_eval.metrics import METRICS
from bodyx_eval.table_settings import CellTableSettings

PAPER4 = ["disparity", "luminance", "chroma", "edge"]
# what the `ablated` fixture runs: the paper's four, every failure policy, two normalizations
NORMS = ["minmax", "rank"]
SETTINGS = AblationSettings(table=CellTableSettings(PAPER4, quantizer={"name": "grid", "bins": [4, 3]}),
                            normalizations=tuple(NORMS))
ROWS_PER_DATASET = sum(
    1 for _, _, classifiers in SETTINGS.evaluations() for subset in attribute_subsets(PAPER4)
    for c in classifiers if len(subset) == 1 or not get_classifier(c).single_attribute)
# the tiny preset has 120 frames: a coarse grid keeps ≥ 5 visits per posture cell
TINY_GRID = '{"name": "grid", "bins": [4, 3]}'
FIGURES = ({f"hist-disparity-{p}" for p in ("zero", "exclude", "random")}
           | {f"hist-{a}" for a in PAPER4[1:]}
           | {"scatter-disparity-luminance", "correction-image", "truth", "extracted-disparity",
              "extracted-luminance", "extracted-disparity+luminance",
              "extracted-disparity+luminance+chroma+edge"})


def confusion_metrics(is_body: np.ndarray, predicted: np.ndarray, score: np.ndarray) -> dict[str, float]:
    """The metrics that follow from the confusion counts, by their textbook formulas (NaN
    where a denominator is 0; balanced accuracy over the classes present), MCC and AUROC
    by scikit-learn: independent of bodyx_eval.metrics."""
    tp, fp = int((predicted & is_body).sum()), int((predicted & ~is_body).sum())
    fn, tn = int((~predicted & is_body).sum()), int((~predicted & ~is_body).sum())
    def ratio(num: int, den: int) -> float:
        return num / den if den else float("nan")

    recall, fpr = ratio(tp, tp + fn), ratio(fp, fp + tn)
    both = 0 < is_body.sum() < len(is_body)
    return {"recall": recall, "fpr": fpr, "precision": ratio(tp, tp + fp), "iou": ratio(tp, tp + fp + fn),
            "balanced_accuracy": float(np.nanmean([recall, 1 - fpr])),   # the classes present
            "mcc": matthews_corrcoef(is_body, predicted),
            "auroc": roc_auc_score(is_body, score) if both else float("nan")}


def test_every_nonempty_subset_once_smallest_first():
    subsets = attribute_subsets(PAPER4)
    assert len(subsets) == 15 and len(set(subsets)) == 15
    assert subsets[:4] == [(a,) for a in PAPER4] and subsets[-1] == tuple(PAPER4)
    assert [len(s) for s in subsets] == sorted(len(s) for s in subsets)


@pytest.fixture(scope="module")
def two_datasets(tiny_dataset, tmp_path_factory) -> list[Path]:
    """The tiny dataset and a linked copy under another name (two rows per subset)."""
    link = tmp_path_factory.mktemp("linked") / "tiny-copy"
    link.symlink_to(tiny_dataset, target_is_directory=True)
    return [tiny_dataset, link]


@pytest.fixture(scope="module")
def ablated(two_datasets, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("reports") / "tiny"
    rc = main(["ablate", *map(str, two_datasets), "--out", str(out), "--quantizer", TINY_GRID,
               "--attributes", *PAPER4, "--normalization", *NORMS, "--workers", "2"])
    assert rc == 0
    return out


def test_settings_run_every_classifier_under_the_primary_normalization_only():
    runs = SETTINGS.evaluations()
    assert [(p, n) for p, n, _ in runs] == [(p, n) for p in ("zero", "exclude", "random") for n in NORMS]
    assert all(set(c) == set(classifier_names()) for _, n, c in runs if n == "minmax")
    assert all(c == ("paper", "gmm-map") for _, n, c in runs if n == "rank")


@pytest.mark.integration   # a whole ablation (the ablated fixture)
def test_ablate_writes_every_file(ablated, two_datasets):
    for name in ("ablation.csv", "ablation.md", "claims.md", "run.json"):
        assert (ablated / name).stat().st_size > 0
    figures = ablated / "figures" / dataset_label(two_datasets[0])
    assert {p.stem for p in figures.glob("*.png")} == FIGURES
    run = json.loads((ablated / "run.json").read_text())
    assert [d["name"] for d in run["datasets"]] == ["tiny", "tiny-copy"]
    assert all((ablated / d["table"]).is_file() for d in run["datasets"])
    claims = (ablated / "claims.md").read_text()
    for key in ("C1", "C2", "C3", "C4"):
        assert f"| {key} |" in claims


@pytest.mark.integration   # a whole ablation (the ablated fixture)
def test_report_only_rewrites_the_same_report_from_its_files(ablated, tmp_path):
    """`ablate --report-only` reads run.json, ablation.csv and the cached tables back and
    writes the same claims and tables, without the datasets (they are not given)."""
    copy = tmp_path / "copy"
    shutil.copytree(ablated, copy)
    for name in ("claims.md", "ablation.md"):
        (copy / name).unlink()
    assert main(["ablate", "--report-only", "--out", str(copy), "--figures", "none"]) == 0
    assert (copy / "claims.md").read_text() == (ablated / "claims.md").read_text()
    before = pd.read_csv(ablated / "ablation.csv")
    after = pd.read_csv(copy / "ablation.csv")
    pd.testing.assert_frame_equal(before, after)


@pytest.mark.integration   # a whole ablation (the ablated fixture)
def test_report_only_names_the_code_that_built_the_tables(ablated, tmp_path):
    """A report rewritten by `--report-only` after the table code changed keeps naming the code
    that built its tables (run.json's `evaluation_code`), not the code that rewrote it."""
    copy = tmp_path / "copy"
    shutil.copytree(ablated, copy)
    run = json.loads((copy / "run.json").read_text())
    run["evaluation_code"] = "0123456789ab"
    (copy / "run.json").write_text(json.dumps(run))
    assert main(["ablate", "--report-only", "--out", str(copy), "--figures", "none"]) == 0
    header = (copy / "ablation.md").read_text().split("\n\n")[1]
    assert "evaluation code 0123456789ab" in header
    assert evaluation_code_version() not in header
    assert json.loads((copy / "run.json").read_text())["evaluation_code"] == "0123456789ab"


@pytest.mark.integration   # a whole ablation (the ablated fixture)
def test_run_json_records_the_environment_the_rows_were_scored_under(ablated, tmp_path):
    """run.json names the libraries and CPU that scored the rows; `--report-only` keeps the
    scoring run's, not the rewriting machine's."""
    from bodyx_eval.environment import environment
    run = json.loads((ablated / "run.json").read_text())
    assert run["environment"] == json.loads(json.dumps(environment()))
    assert run["environment"]["libraries"]["numpy"] == np.__version__
    copy = tmp_path / "copy"
    shutil.copytree(ablated, copy)
    run["environment"] = {"libraries": {"numpy": "0.0"}, "cpu": "elsewhere"}
    (copy / "run.json").write_text(json.dumps(run))
    assert main(["ablate", "--report-only", "--out", str(copy), "--figures", "none"]) == 0
    assert json.loads((copy / "run.json").read_text())["environment"] == run["environment"]


@pytest.mark.filterwarnings("ignore:A single label was found")   # MCC on all-world pure cells
@pytest.mark.integration   # a whole ablation (the ablated fixture)
def test_csv_has_every_row_and_matches_the_cached_tables(ablated):
    frame = pd.read_csv(ablated / "ablation.csv", keep_default_na=True)
    per_dataset = frame[frame["dataset"] != AGGREGATE]
    assert len(per_dataset) == 2 * ROWS_PER_DATASET
    assert (frame["dataset"] == AGGREGATE).sum() == ROWS_PER_DATASET
    run = json.loads((ablated / "run.json").read_text())
    table = CellTable.load(ablated / run["datasets"][0]["table"])
    assert table.attributes == PAPER4 and table.q > 0
    # A second route to the `paper` rows, not through evaluate_table or cell_metrics: the
    # classifier alone on the subset's columns, then the confusion counts by hand (pure
    # cells: body share >= 0.9 or <= 0.1) and scikit-learn's AUROC.
    pure = (table.body_share >= 0.9) | (table.body_share <= 0.1)
    for policy in ("zero", "random"):   # (`exclude` leaves cells without a value)
        z_all = table.normalized(policy, "minmax", seed=SETTINGS.seed, min_valid=SETTINGS.min_valid)
        for subset in attribute_subsets(PAPER4):
            scores = score_cells("paper", z_all[:, [PAPER4.index(a) for a in subset]], table.is_body,
                                 table.cell_coords, random_state=SETTINGS.seed)
            written = per_dataset[(per_dataset["dataset"] == "tiny") & (per_dataset["classifier"] == "paper")
                                  & (per_dataset["attributes"] == "+".join(subset))
                                  & (per_dataset["failure_policy"] == policy)
                                  & (per_dataset["normalization"] == "minmax")].iloc[0]
            for suffix, cells in (("", np.ones(table.q, bool)), ("_pure", pure)):
                expected = confusion_metrics(table.is_body[cells], scores.predicted[cells], scores.score[cells])
                for m, value in expected.items():
                    np.testing.assert_allclose(written[m + suffix], value, equal_nan=True,
                                               err_msg=f"{subset} {policy} {m}{suffix}")
    # every row, every classifier: balanced accuracy is the mean of recall and 1 - FPR
    both = per_dataset[["recall", "fpr", "balanced_accuracy"]].dropna()
    np.testing.assert_allclose(both["balanced_accuracy"], (both["recall"] + 1 - both["fpr"]) / 2)
    assert set(per_dataset["scene"]) == {"tiny"}
    # the two datasets are the same data, so the aggregate is their common value
    agg = frame[(frame["dataset"] == AGGREGATE) & (frame["classifier"] == "paper")
                & (frame["attributes"] == "disparity+luminance") & (frame["failure_policy"] == "zero")
                & (frame["normalization"] == "minmax")].iloc[0]
    one = per_dataset[(per_dataset["classifier"] == "paper") & (per_dataset["attributes"] == "disparity+luminance")
                      & (per_dataset["failure_policy"] == "zero") & (per_dataset["normalization"] == "minmax")]
    assert agg["n_datasets"] == 2
    np.testing.assert_allclose(agg["balanced_accuracy"], one["balanced_accuracy"].iloc[0])
    np.testing.assert_allclose(agg["balanced_accuracy_ci_low"], agg["balanced_accuracy_ci_high"])


@pytest.mark.integration   # a whole ablation (the ablated fixture)
def test_ceilings_are_marked_as_using_labels_and_compared_with(ablated):
    md = (ablated / "ablation.md").read_text()
    assert "lda-oracle †" in md and "forest-oracle †" in md and "uses the ground-truth labels" in md
    assert "## Ceilings" in md and "## Is there a separation at all?" in md
    frame = pd.read_csv(ablated / "ablation.csv")
    assert set(frame.loc[frame["uses_labels"], "classifier"]) == {"lda-oracle", "forest-oracle"}
    agg = frame[(frame["dataset"] == AGGREGATE) & ~frame["uses_labels"]]
    ceilings = agg["ceiling"].astype(object).fillna("")   # empty where no ceiling could be scored
    assert ceilings.isin(["lda-oracle", "forest-oracle", ""]).all()
    # A row is compared with a ceiling exactly where some ceiling was scored on its subset and
    # failure policy. On the tiny data's 4 × 3 grid (one spatial block per cell) the one-cell
    # buffer of the ceilings' folds (protocol.BUFFER_CELLS) may leave a training fold without
    # a class: such oracle rows are NaN and say why in their note.
    oracles = frame[(frame["dataset"] == AGGREGATE) & frame["uses_labels"]]
    scored = {(a, p) for a, p, ba in zip(oracles["attributes"], oracles["failure_policy"],
                                         oracles["balanced_accuracy"]) if not np.isnan(ba)}
    for attributes, policy, ceiling in zip(agg["attributes"], agg["failure_policy"], ceilings):
        assert (ceiling != "") == ((attributes, policy) in scored)
    unscored = frame[frame["uses_labels"] & (frame["dataset"] != AGGREGATE) & frame["balanced_accuracy"].isna()]
    assert (unscored["note"].fillna("").str.len() > 0).all()
    flagged = agg[agg["beats_ceiling"].astype(bool)]
    assert flagged.empty or "beat the best supervised ceiling" in md
    for column in ("fit_stability", "bic_gain", "separated", "n_pure", "balanced_accuracy_pure",
                   "boot_ari", "invariance_gap", "separation_v2", "balanced_accuracy_pure_fit"):
        assert column in frame.columns
    paper = frame[(frame["classifier"] == "paper") & (frame["dataset"] != AGGREGATE)]
    assert paper["fit_stability"].dropna().between(0, 1).all() and paper["fit_stability"].notna().any()


def test_cache_key_ignores_wall_clock_totals_but_not_data_or_code(tiny_dataset, tmp_path, monkeypatch):
    manifest = Dataset.open(tiny_dataset, verify_checksums=False).manifest
    build = SETTINGS.table
    key = cell_table_key(manifest, ["parquet"], build)
    resumed = json.loads(json.dumps(manifest))
    resumed["totals"]["seconds"] = 12345.0          # a --resume rerun rewrites the manifest's totals
    assert cell_table_key(resumed, ["parquet"], build) == key
    changed = json.loads(json.dumps(manifest))
    changed["shards"][0]["sha256"] = "0" * 64       # other data
    assert cell_table_key(changed, ["parquet"], build) != key
    assert cell_table_key(manifest, ["parquet"], replace(build, max_frames=10)) != key
    monkeypatch.setattr(bodyx_eval.cells, "evaluation_code_version", lambda: "another-version")
    assert cell_table_key(manifest, ["parquet"], build) != key   # an attribute / quantizer / truth changed


@pytest.mark.integration   # a whole command end to end
def test_a_stale_cache_is_rejected_and_rebuilt(tiny_dataset, tmp_path):
    out = tmp_path / "stale"
    plan = plan_dataset(tiny_dataset, out, SETTINGS)
    assert main(["ablate", str(tiny_dataset), "--out", str(out), "--quantizer", TINY_GRID, "--attributes", *PAPER4,
                 "--classifiers", "paper", "--normalization", "minmax", "--figures", "none"]) == 0
    table = CellTable.load(plan.table_path, expect_key=plan.key)
    table.key = "0123456789abcdef"                   # e.g. a committed cache from older evaluation code
    table.save(plan.table_path)
    with pytest.raises(BodyxError, match="stale"):
        CellTable.load(plan.table_path, expect_key=plan.key)
    assert main(["ablate", str(tiny_dataset), "--out", str(out), "--quantizer", TINY_GRID, "--attributes", *PAPER4,
                 "--classifiers", "paper", "--normalization", "minmax", "--figures", "none"]) == 0
    assert CellTable.load(plan.table_path).key == plan.key


@pytest.mark.integration   # a whole command end to end
def test_a_cache_is_used_only_while_the_shards_match_and_a_damaged_one_says_rebuild(tiny_dataset, tmp_path, capsys):
    data = Path(shutil.copytree(tiny_dataset, tmp_path / "tiny"))
    out = tmp_path / "r"
    args = ["ablate", str(data), "--out", str(out), "--quantizer", TINY_GRID, "--attributes", *PAPER4,
            "--classifiers", "paper", "--normalization", "minmax", "--figures", "none"]
    assert main(args) == 0
    shard = data / "frames" / "episode-000001.parquet"
    good = shard.read_bytes()
    shard.write_bytes(good[: len(good) // 2])             # truncated after the table was cached
    capsys.readouterr()
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "episode-000001.parquet" in err[-1] and "sha256 differs" in err[-1]
    shard.write_bytes(good)
    cache = next((out / "cache").glob("tiny-*.npz"))
    cache.write_bytes(b"not a table")
    assert main(args) == 0
    err = capsys.readouterr().err
    assert f"{cache}: not a readable cell table" in err and "--rebuild" in err
    assert CellTable.load(cache).n_frames > 0             # rebuilt


@pytest.mark.integration   # a whole ablation (the ablated fixture)
def test_rerun_reuses_the_cached_table_and_gives_the_same_numbers(ablated, tiny_dataset, tmp_path, capsys):
    out = tmp_path / "again"
    shutil.copytree(ablated / "cache", out / "cache")   # as if an earlier run had stopped here
    cached = [p for p in (out / "cache").glob("*.npz") if p.name.startswith("tiny-") and "copy" not in p.name]
    assert len(cached) == 1
    before = cached[0].stat().st_mtime_ns
    rc = main(["ablate", str(tiny_dataset), "--out", str(out), "--quantizer", TINY_GRID, "--figures", "none",
               "--attributes", *PAPER4, "--normalization", *NORMS])
    assert rc == 0
    assert cached[0].stat().st_mtime_ns == before          # loaded, not rebuilt
    first, second = pd.read_csv(ablated / "ablation.csv"), pd.read_csv(out / "ablation.csv")
    assert len(second) == 2 * ROWS_PER_DATASET             # one dataset's rows + the aggregates
    columns = ["attributes", "classifier", "failure_policy", "normalization", *METRICS]
    pd.testing.assert_frame_equal(second[second["dataset"] == "tiny"].reset_index(drop=True)[columns],
                                  first[first["dataset"] == "tiny"].reset_index(drop=True)[columns])
    assert "ablate" in capsys.readouterr().err               # the progress bar, on stderr


@pytest.mark.integration   # a pool of two workers
def test_one_frame_bar_counts_the_frames_of_every_worker(two_datasets, tmp_path, capsys):
    out = tmp_path / "bar"
    assert main(["ablate", *map(str, two_datasets), "--out", str(out), "--quantizer", TINY_GRID,
                 "--classifiers", "paper", "--figures", "none", "--workers", "2", "--attributes", *PAPER4,
                 "--normalization", "minmax"]) == 0
    err = capsys.readouterr().err
    frames = 2 * CellTable.load(next((out / "cache").glob("*.npz"))).n_frames
    lines = err.replace("\r", "\n").splitlines()
    read = [line for line in lines if line.startswith("ablate read:")][-1]     # the bars' last states
    score = [line for line in lines if line.startswith("ablate score:")][-1]
    assert read.startswith("ablate read: 100%") and f"{frames}/{frames}" in read
    assert score.startswith("ablate score: 100%") and "2/2 datasets" in score
    assert "cells " not in err                                 # no per-dataset bars under it


def test_unknown_names_are_one_line_listing_the_valid_ones(tiny_dataset, tmp_path, capsys):
    assert main(["ablate", str(tiny_dataset), "--out", str(tmp_path), "--attributes", "disparity", "smell"]) == 2
    err = capsys.readouterr().err
    assert "unknown attribute(s) smell" in err and "luminance" in err and len(err.strip().splitlines()) == 1
    assert main(["ablate", str(tiny_dataset), "--out", str(tmp_path), "--classifiers", "paper", "svm"]) == 2
    err = capsys.readouterr().err
    assert "unknown classifier 'svm'" in err and "gmm-map" in err and "lda-oracle" in err


def test_a_directory_that_is_not_a_dataset_is_a_clear_error(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["ablate", str(empty), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "manifest.json" in err and "error" in err
    assert not (tmp_path / "out" / "ablation.csv").exists()


@pytest.mark.slow
def test_paper_scale_data_finds_the_body_far_better_than_chance(tmp_path):
    """On a generated dataset of paper scale (the paper preset at 320x240, 8 episodes x 250
    frames, ~3 min) the method must find the body far better than the floor. The tiny preset
    is too small for that: with 120 frames a posture cell spans too much gaze jitter and too
    few world changes for any attribute to be invariant on the body (measured: AUROC < 0.6
    for every attribute). BODYX_PAPER_DATASET may name an existing dataset instead."""
    from conftest import generate_dataset

    if "BODYX_PAPER_DATASET" in os.environ:
        dataset = Path(os.environ["BODYX_PAPER_DATASET"])
    else:
        dataset = tmp_path / "paper-8x250"
        generate_dataset("--preset", "paper", "--out", str(dataset), "--episodes", "8",
                     "--frames-per-episode", "250", "--workers", "2")
    out = tmp_path / "paper"
    assert main(["ablate", str(dataset), "--out", str(out), "--classifiers", "paper", "chance",
                 "--quantizer", '{"name": "grid", "bins": 10}', "--figures", "none", "--attributes", *PAPER4,
                 "--failure-policy", "zero", "--normalization", "minmax"]) == 0
    frame = pd.read_csv(out / "ablation.csv")
    def row(classifier):
        return frame[(frame["dataset"] != AGGREGATE) & (frame["classifier"] == classifier)
                     & (frame["attributes"] == "disparity+luminance+chroma+edge")].iloc[0]

    paper, chance = row("paper"), row("chance")
    assert paper["balanced_accuracy"] >= chance["balanced_accuracy"] + 0.15
    assert paper["mcc"] >= 0.3 and paper["auroc"] >= 0.7


def synthetic_rows(gaps: dict[tuple[str, str, str], list[float]], ceiling: float = 0.8) -> list[dict]:
    """Per-dataset rows for bodyx_eval.ablation.aggregate: per (scene, attributes, classifier)
    the per-dataset differences in balanced accuracy to a ceiling `forest-oracle` row of
    the same scene and attributes (balanced accuracy `ceiling` + a per-dataset offset);
    classifier "" stands for no ceiling on that subset (its rows are NaN)."""
    from bodyx_eval.ablation import DIAGNOSTICS, ROW_METRICS, SEPARATION

    def row(scene, dataset, attributes, classifier, uses_labels, ba):
        out = {"scene": scene, "dataset": dataset, "attributes": attributes, "n_attributes": 1,
               "classifier": classifier, "uses_labels": uses_labels, "failure_policy": "zero",
               "normalization": "minmax", "note": "",
               **{k: 1 for k in ("n_cells", "n_body", "n_fine", "n_coarse", "n_pure", "n_pure_body",
                                 "n_no_value", "predicted_body")},
               **{m: 0.5 for m in (*ROW_METRICS, *DIAGNOSTICS, *SEPARATION)}}
        out["balanced_accuracy"] = ba
        return out

    rows, ceilings = [], set()
    for (scene, attributes, classifier), diffs in gaps.items():
        for i, gap in enumerate(diffs):
            base = ceiling + 0.01 * np.sin(i) if classifier else float("nan")
            if (scene, attributes, i) not in ceilings:
                ceilings.add((scene, attributes, i))
                rows.append(row(scene, f"{scene}-d{i}", attributes, "forest-oracle", True, base))
            rows.append(row(scene, f"{scene}-d{i}", attributes, classifier or "paper", False,
                            (ceiling if not classifier else base) + gap))
    return rows


def test_compare_with_ceiling_is_one_holm_family_per_scene():
    from bodyx_eval.ablation import ALPHA, aggregate

    rng = np.random.default_rng(5)
    gaps = {("s", "winner", "u1"): list(0.05 + 0.01 * rng.random(10))}   # above the ceiling on all 10
    for k in range(20):                                                     # null rows: differences around 0
        gaps[("s", f"null{k // 4}", f"u{k % 4 + 1}")] = list(rng.normal(0.0, 0.03, 10))
    gaps[("s", "null0", "u1")] = [0.04] * 7 + [-0.01, -0.02, -0.01]         # uncorrected rule only
    gaps[("s", "none", "")] = list(rng.normal(0.0, 0.03, 10))                # no ceiling on this subset
    gaps[("t", "winner", "u1")] = [0.05, 0.06, 0.07]                          # 3 seeds: p ≥ 1/8
    gaps[("t", "winner", "u2")] = [0.05, 0.02, 0.03]
    aggregates = aggregate(synthetic_rows(gaps))
    by = {(a["scene"], a["attributes"], a["classifier"]): a for a in aggregates}

    winner = by[("s", "winner", "u1")]
    assert winner["ceiling"] == "forest-oracle" and winner["ceiling_gap"] > 0.04
    assert winner["ceiling_gap_p"] == 1 / 1024 and winner["ceiling_family"] == 21
    assert winner["ceiling_gap_p_holm"] == pytest.approx(21 / 1024) and winner["ceiling_gap_p_holm"] < ALPHA
    assert winner["beats_ceiling"] and winner["beats_ceiling_interval"]
    family = [a for a in aggregates if a["scene"] == "s" and a["ceiling_family"]]
    assert len(family) == 21 and all(a["ceiling_family"] == 21 for a in family)
    nulls = [a for a in family if a is not winner]
    assert not any(a["beats_ceiling"] for a in nulls)
    assert all(a["ceiling_gap_p_holm"] >= a["ceiling_gap_p"] for a in family)
    uncorrected = by[("s", "null0", "u1")]
    assert uncorrected["beats_ceiling_interval"] and uncorrected["ceiling_gap_p"] < ALPHA
    assert not uncorrected["beats_ceiling"]
    none = by[("s", "none", "paper")]
    assert none["ceiling"] == "" and none["ceiling_family"] == 0 and np.isnan(none["ceiling_gap_p"])
    oracle = by[("s", "winner", "forest-oracle")]
    assert oracle["ceiling_family"] == 0 and not oracle["beats_ceiling"]
    for c in ("u1", "u2"):                         # the other scene is its own family of 2
        t = by[("t", "winner", c)]
        assert t["ceiling_family"] == 2 and t["ceiling_gap_p"] == 1 / 8 and t["ceiling_gap_p_holm"] == 0.25
        assert t["beats_ceiling_interval"] and not t["beats_ceiling"]


def test_aggregate_shows_median_min_max_beside_the_interval():
    from bodyx_eval.ablation import ROW_METRICS, aggregate

    gaps = {("s", "a", "u1"): [0.1, -0.05, 0.02, 0.3]}
    rows = synthetic_rows(gaps)
    rows[-1]["mcc"] = float("nan")
    agg = next(a for a in aggregate(rows) if a["classifier"] == "u1")
    values = [r["balanced_accuracy"] for r in rows if r["classifier"] == "u1"]
    assert agg["balanced_accuracy_median"] == pytest.approx(np.median(values))
    assert (agg["balanced_accuracy_min"], agg["balanced_accuracy_max"]) == (min(values), max(values))
    assert min(values) <= agg["balanced_accuracy_ci_low"] < agg["balanced_accuracy_ci_high"] <= max(values)
    assert agg["mcc_n"] == 3 and agg["mcc_median"] == agg["mcc_min"] == agg["mcc_max"] == 0.5
    assert all(f"{m}_{s}" in agg for m in ROW_METRICS for s in ("median", "min", "max", "ci_low", "n"))


def test_ceiling_report_states_the_family_test_and_correction():
    from types import SimpleNamespace

    from bodyx_eval.ablation import aggregate
    from bodyx_eval.report.tables import _ceiling_flags

    gaps = {("s", "winner", "u1"): [0.05 + 0.001 * i for i in range(10)],
            ("s", "null", "u1"): [0.04] * 7 + [-0.01, -0.02, -0.01],     # p = 0.0146: the interval rule only
            **{("s", "null", f"u{k}"): [0.01 * (-1) ** (i + k) for i in range(10)] for k in range(2, 6)},
            ("t", "winner", "u1"): [0.05, 0.06, 0.07]}
    aggregates = aggregate(synthetic_rows(gaps))
    scenes = {**{f"s-d{i}": "s" for i in range(10)}, **{f"t-d{i}": "t" for i in range(3)}}
    result = SimpleNamespace(aggregates=aggregates, datasets=list(scenes), scenes=scenes)
    text = "\n".join(_ceiling_flags(result))
    assert ("one family per scene: `s`: 6 comparisons over n = 10 datasets (smallest attainable p 1/1024); "
            "`t`: 1 comparison over n = 3") in text
    assert "one-sided exact sign-flip test over the per-dataset differences" in text and "Holm at 0.05" in text
    assert "**1 unsupervised row(s) beat the best supervised ceiling after Holm's correction**" in text
    assert "3 row(s) by the uncorrected rule" in text
    flagged = text.split("lower bound only:")[1]
    assert "winner, `u1`" in flagged and "null" not in flagged and "scene `t`" not in flagged
