"""`bodyx-eval ablate` end to end on real generated data: every file written, numbers
consistent with the cached cell tables, resume from the cache, a process pool over
datasets, clear errors for bad input."""
from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bodyx_eval.ablation import AGGREGATE, attribute_subsets, dataset_label, evaluate_table
from bodyx_eval.cells import CellTable
from bodyx_eval.cli import main
from bodyx_eval.metrics import METRICS

PAPER4 = ["disparity", "luminance", "chroma", "edge"]
ROWS_PER_DATASET = 15 * 6 + 4     # 15 subsets × 6 classifiers + hebbian on 4 singles
# the tiny preset has 120 frames: a coarse grid keeps ≥ 5 visits per posture cell
TINY_GRID = '{"name": "grid", "bins": [4, 3]}'
FIGURES = ({f"hist-{a}" for a in PAPER4}
           | {"scatter-disparity-luminance", "correction-image", "truth", "extracted-disparity",
              "extracted-luminance", "extracted-disparity+luminance",
              "extracted-disparity+luminance+chroma+edge"})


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
               "--workers", "2"])
    assert rc == 0
    return out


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


def test_csv_has_every_row_and_matches_the_cached_tables(ablated):
    frame = pd.read_csv(ablated / "ablation.csv", keep_default_na=True)
    per_dataset = frame[frame["dataset"] != AGGREGATE]
    assert len(per_dataset) == 2 * ROWS_PER_DATASET
    assert (frame["dataset"] == AGGREGATE).sum() == ROWS_PER_DATASET
    run = json.loads((ablated / "run.json").read_text())
    table = CellTable.load(ablated / run["datasets"][0]["table"])
    assert table.attributes == PAPER4 and table.q > 0
    recomputed = {(r["attributes"], r["classifier"]): r
                  for r in evaluate_table(table, attribute_subsets(PAPER4), ["paper", "lda-oracle"])}
    for (attributes, classifier), row in recomputed.items():
        written = per_dataset[(per_dataset["dataset"] == "tiny") & (per_dataset["attributes"] == attributes)
                              & (per_dataset["classifier"] == classifier)].iloc[0]
        for m in METRICS:
            np.testing.assert_allclose(written[m], row[m], equal_nan=True, err_msg=f"{attributes} {classifier} {m}")
    # the two datasets are the same data, so the aggregate is their common value
    agg = frame[(frame["dataset"] == AGGREGATE) & (frame["classifier"] == "paper")
                & (frame["attributes"] == "disparity+luminance")].iloc[0]
    one = per_dataset[(per_dataset["classifier"] == "paper")
                      & (per_dataset["attributes"] == "disparity+luminance")]
    assert agg["n_datasets"] == 2
    np.testing.assert_allclose(agg["balanced_accuracy"], one["balanced_accuracy"].iloc[0])
    np.testing.assert_allclose(agg["balanced_accuracy_ci_low"], agg["balanced_accuracy_ci_high"])


def test_lda_oracle_is_marked_as_using_labels(ablated):
    md = (ablated / "ablation.md").read_text()
    assert "lda-oracle †" in md and "uses the ground-truth labels" in md
    frame = pd.read_csv(ablated / "ablation.csv")
    assert set(frame.loc[frame["uses_labels"], "classifier"]) == {"lda-oracle"}


def test_rerun_reuses_the_cached_table_and_gives_the_same_numbers(ablated, tiny_dataset, tmp_path, capsys):
    out = tmp_path / "again"
    shutil.copytree(ablated / "cache", out / "cache")   # as if an earlier run had stopped here
    cached = [p for p in (out / "cache").glob("*.npz") if p.name.startswith("tiny-") and "copy" not in p.name]
    assert len(cached) == 1
    before = cached[0].stat().st_mtime_ns
    rc = main(["ablate", str(tiny_dataset), "--out", str(out), "--quantizer", TINY_GRID, "--figures", "none"])
    assert rc == 0
    assert cached[0].stat().st_mtime_ns == before          # loaded, not rebuilt
    first, second = pd.read_csv(ablated / "ablation.csv"), pd.read_csv(out / "ablation.csv")
    assert len(second) == 2 * ROWS_PER_DATASET             # one dataset's rows + the aggregates
    columns = ["attributes", "classifier", *METRICS]
    pd.testing.assert_frame_equal(second[second["dataset"] == "tiny"].reset_index(drop=True)[columns],
                                  first[first["dataset"] == "tiny"].reset_index(drop=True)[columns])
    assert "ablate" in capsys.readouterr().err               # the progress bar, on stderr


def test_one_frame_bar_counts_the_frames_of_every_worker(two_datasets, tmp_path, capsys):
    out = tmp_path / "bar"
    assert main(["ablate", *map(str, two_datasets), "--out", str(out), "--quantizer", TINY_GRID,
                 "--classifiers", "paper", "--figures", "none", "--workers", "2"]) == 0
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
                 "--quantizer", '{"name": "grid", "bins": 10}', "--figures", "none"]) == 0
    frame = pd.read_csv(out / "ablation.csv")
    def row(classifier):
        return frame[(frame["dataset"] != AGGREGATE) & (frame["classifier"] == classifier)
                     & (frame["attributes"] == "disparity+luminance+chroma+edge")].iloc[0]

    paper, chance = row("paper"), row("chance")
    assert paper["balanced_accuracy"] >= chance["balanced_accuracy"] + 0.15
    assert paper["mcc"] >= 0.3 and paper["auroc"] >= 0.7
