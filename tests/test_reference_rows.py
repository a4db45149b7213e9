"""The committed reference report (reports/paper) against the current code: a seeded sample of its
rows scored again on its committed cell tables (bodyx_eval.report.rescore) must equal its
ablation.csv, and its ablation.md must name the table code that built the tables (run.json's), or
the rescore that scored them again. Then: the comparison finds a changed row, and a table of another run is
refused in one line (exit 2)."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from bodyx_eval.ablation import subset_label
from bodyx_eval.cells import CellTable, evaluation_code_version
from bodyx_eval.cli import main
from bodyx_eval.report import recorded_settings
from bodyx_eval.report.rescore import (
    ATOL,
    check_rows,
    committed_rows,
    header_sentence,
    load_report_table,
    read_run,
    report_tables,
    rescore_table,
    sample_units,
)

ROOT = Path(__file__).resolve().parents[1]
REPORTS = [ROOT / "reports" / "paper"]
SAMPLE_SEED = 20261218
UNITS = 3   # (dataset, subset) pairs, each with every classifier, policy and normalization: ~1 min on 2 cores
NAMED = ("paper-seed1", ("disparity", "luminance", "chroma", "match_failure"))
"""Always in the sample of reports/paper: the unit a discrepancy report named (paper, zero, rank:
balanced accuracy 0.361 committed), whose rank-normalized mixture fit turns on the tables' last bits."""

pytestmark = pytest.mark.integration


def _sample_rows(out: Path, seed: int = SAMPLE_SEED, units: int = UNITS) -> tuple[list[dict], list[tuple]]:
    run = read_run(out)
    settings = recorded_settings(run)
    tables = {t.name: t for t in report_tables(out, run)}
    sample = sample_units(list(tables), settings, seed, units)
    sample += [NAMED] if NAMED[0] in tables and NAMED not in sample else []
    rows = []
    for name, subset in sample:
        table = load_report_table(tables[name], settings)
        rows += rescore_table(table, settings, tables[name].scene, subsets=[subset])
    return rows, sample


@pytest.mark.parametrize("out", REPORTS, ids=lambda p: p.name)
def test_committed_rows_are_what_the_current_code_scores_on_the_committed_tables(out):
    """A seeded sample of (dataset, subset) rescored with every classifier, failure policy and
    normalization of the run equals the committed rows within ATOL (floating-point noise only:
    see bodyx_eval.report.rescore.ATOL)."""
    rows, sample = _sample_rows(out)
    committed = committed_rows(out)
    for column in ("classifier", "failure_policy", "normalization"):
        assert {r[column] for r in rows} == set(committed[column]), f"the sample misses some {column}"
    problems = check_rows(rows, committed, ATOL)
    units = ", ".join(f"{d} {subset_label(s)}" for d, s in sample)
    assert not problems, (f"{len(problems)} of {len(rows)} sampled rows ({units}) differ from {out / 'ablation.csv'}; "
                          f"rescore it: bodyx-eval ablate --rescore --out {out.relative_to(ROOT)}\n"
                          + "\n".join(problems[:20]))


@pytest.mark.parametrize("out", REPORTS, ids=lambda p: p.name)
def test_the_report_names_the_code_that_built_its_tables(out):
    """ablation.md's header names the table code run.json records as having built the tables
    (after a rescore: the rescore's sentence naming that code), never merely today's code: the
    tables were not rebuilt by it, and the row check above is what ties the rows to today's
    scoring code."""
    run = read_run(out)
    header = (out / "ablation.md").read_text(encoding="utf-8")
    if run.get("rescored"):
        assert run["rescored"]["table_code"] == run["evaluation_code"]
        assert run["rescored"]["table_keys"] == {t.name: t.key for t in report_tables(out, run)}
        assert header_sentence(run["rescored"]) in header
    else:
        assert f"evaluation code {run['evaluation_code']}" in header, \
            f"{out / 'ablation.md'} does not name the table code {run['evaluation_code']} of {out / 'run.json'}"


def test_a_changed_committed_row_is_found():
    """The comparison is not vacuous: one committed number moved by 10 x ATOL is one problem
    naming its row and column, and moved by ATOL / 10 is none."""
    out = REPORTS[0]
    run = read_run(out)
    settings = recorded_settings(run)
    entry = report_tables(out, run)[0]
    rows = rescore_table(load_report_table(entry, settings), settings, entry.scene,
                         subsets=[("luminance",)], classifiers=["otsu", "chance"])
    committed = committed_rows(out)
    row = committed.index[(committed["dataset"] == entry.name) & (committed["attributes"] == "luminance")
                          & (committed["classifier"] == "otsu") & (committed["failure_policy"] == "zero")][0]
    assert check_rows(rows, committed) == []
    nudged = committed.copy()
    nudged.loc[row, "balanced_accuracy"] += ATOL / 10
    assert check_rows(rows, nudged) == []
    nudged.loc[row, "balanced_accuracy"] += 10 * ATOL
    problems = check_rows(rows, nudged)
    assert len(problems) == 1 and "otsu" in problems[0] and "balanced_accuracy" in problems[0]


def test_a_table_one_bit_off_is_found():
    """Rows scored on a table whose variances are each one ulp above the committed ones are not
    the committed rows: the tolerance does not hide a changed input (chance's coin is a hash of
    each cell's z, so its rows move with any bit)."""
    out = REPORTS[0]
    run = read_run(out)
    settings = recorded_settings(run)
    entry = {t.name: t for t in report_tables(out, run)}[NAMED[0]]
    table = load_report_table(entry, settings)
    table.valid_variance = np.nextafter(table.valid_variance, np.inf)
    rows = rescore_table(table, settings, entry.scene, subsets=[NAMED[1]], classifiers=["chance"])
    assert len(check_rows(rows, committed_rows(out))) == len(rows) == 3


def _report_copy(tmp_path: Path) -> tuple[Path, dict]:
    """reports/paper's run.json, ablation.csv and first table in a directory of their own."""
    out = tmp_path / "report"
    run = read_run(REPORTS[0])
    first = run["datasets"][0]
    (out / "cache").mkdir(parents=True)
    shutil.copy(REPORTS[0] / first["table"], out / first["table"])
    shutil.copy(REPORTS[0] / "ablation.csv", out / "ablation.csv")
    run["datasets"] = [first]
    (out / "run.json").write_text(json.dumps(run))
    return out, first


@pytest.mark.parametrize("change", ["key", "min_visits", "attribute_params"])
def test_a_table_of_another_run_is_refused_in_one_line(tmp_path, capsys, change):
    """A table whose stored key is not the one its file name (run.json) records, or that was
    built under other settings than the run's, is exit 2 with one line naming the file and the
    field; nothing is scored or written."""
    out, first = _report_copy(tmp_path)
    path = out / first["table"]
    table = CellTable.load(path)
    if change == "key":
        table.key = "0123456789abcdef"
    elif change == "min_visits":
        table.params = {**table.params, "min_visits": 3}
    else:
        table.params = {**table.params, "attribute_params": {**table.params["attribute_params"],
                                                             "disparity": {"matcher": "bm"}}}
    table.save(path)
    if change == "attribute_params":   # the run asked for a matcher the table was not built with
        run = json.loads((out / "run.json").read_text())
        run["settings"]["table"]["attribute_params"] = {"disparity": {"matcher": "sgbm"}}
        (out / "run.json").write_text(json.dumps(run))
    capsys.readouterr()
    assert main(["ablate", "--rescore", "--out", str(out), "--figures", "none"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert str(path) in err and "another run" in err
    assert {"key": "its key", "min_visits": "min_visits", "attribute_params": "disparity.matcher"}[change] in err
    assert not (out / "ablation.md").exists() and not (out / "rescore").exists()


def test_rescore_writes_the_report_says_how_and_resumes_from_kept_rows(tmp_path, capsys):
    """`ablate --rescore` on a one-dataset copy (two subsets, two classifiers): ablation.csv holds
    the rows the committed report has for them, run.json's `rescored` and ablation.md's header
    name the table code that built the table; the rows kept per table are what a second run
    reuses (a mark put in them shows up), and `--report-only` keeps the record and the header."""
    out, first = _report_copy(tmp_path)
    run = json.loads((out / "run.json").read_text())
    run["settings"].update(classifiers=["otsu", "chance"], subsets=[["luminance"], ["disparity", "luminance"]])
    (out / "run.json").write_text(json.dumps(run))
    args = ["ablate", "--rescore", "--out", str(out), "--figures", "none"]
    assert main(args) == 0
    rows = committed_rows(out).to_dict("records")
    assert len(rows) == 2 * 2 * 3 and check_rows(rows, committed_rows(REPORTS[0])) == []
    record = read_run(out)
    entry = report_tables(out, record)[0]
    assert record["evaluation_code"] == run["evaluation_code"]
    assert record["rescored"]["table_code"] == run["evaluation_code"]
    assert record["rescored"]["table_keys"] == {entry.name: entry.key}
    assert header_sentence(record["rescored"]) in (out / "ablation.md").read_text()

    kept = out / "rescore" / entry.path.name.replace(".npz", ".json")
    held = json.loads(kept.read_text())
    held["rows"][0]["note"] = "kept row"
    kept.write_text(json.dumps(held))
    assert main(args) == 0
    assert "kept row" in set(committed_rows(out)["note"].dropna())

    assert main(["ablate", "--report-only", "--out", str(out), "--figures", "none"]) == 0
    after = read_run(out)
    assert after["rescored"] == record["rescored"]
    assert header_sentence(after["rescored"]) in (out / "ablation.md").read_text()
