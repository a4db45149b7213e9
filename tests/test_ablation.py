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
from bodyx_eval.cells import CellTable, cell_table_key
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


@pytest.mark.filterwarnings("ignore:A single label was found")   # MCC on all-world pure cells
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


def test_ceilings_are_marked_as_using_labels_and_compared_with(ablated):
    md = (ablated / "ablation.md").read_text()
    assert "lda-oracle †" in md and "forest-oracle †" in md and "uses the ground-truth labels" in md
    assert "## Ceilings" in md and "## Is there a separation at all?" in md
    frame = pd.read_csv(ablated / "ablation.csv")
    assert set(frame.loc[frame["uses_labels"], "classifier"]) == {"lda-oracle", "forest-oracle"}
    agg = frame[(frame["dataset"] == AGGREGATE) & ~frame["uses_labels"]]
    ceilings = agg["ceiling"].fillna("")   # empty where no ceiling could be scored (tiny data)
    assert ceilings.isin(["lda-oracle", "forest-oracle", ""]).all() and (ceilings != "").mean() > 0.5
    flagged = agg[agg["beats_ceiling"].astype(bool)]
    assert flagged.empty or "beat the best supervised ceiling" in md
    for column in ("fit_stability", "bic_gain", "separated", "n_pure", "balanced_accuracy_pure"):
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


def test_one_frame_bar_counts_the_frames_of_every_worker(two_datasets, tmp_path, capsys):
    out = tmp_path / "bar"
    assert main(["ablate", *map(str, two_datasets), "--out", str(out), "--quantizer", TINY_GRID,
                 "--classifiers", "paper", "--figures", "none", "--workers", "2", "--attributes", *PAPER4,
                 "--normalization", "minmax"]) == 0
    err = capsys.readouterr().err
    frames = 2 * CellTable.load(next((out / "cache").glob("*.npz"))).n_frames
    final = err.replace("\r", "\n").strip().splitlines()[-2]   # the bar's last state, before "wrote"
    assert final.startswith("ablate: 100%") and f"{frames}/{frames}" in final and "2/2 datasets" in final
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
    from conftest import run_generate

    if "BODYX_PAPER_DATASET" in os.environ:
        dataset = Path(os.environ["BODYX_PAPER_DATASET"])
    else:
        dataset = tmp_path / "paper-8x250"
        run_generate("--preset", "paper", "--out", str(dataset), "--episodes", "8",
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
