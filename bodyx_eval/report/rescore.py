"""A written report's rows scored again, by the current scoring code, on the report's own cell tables.

A report keeps the per-dataset cell tables its rows were scored on (`cache/<dataset>-<key>.npz`,
named in run.json). Scoring a table needs nothing else, so the rows can be checked against the
current classifiers, metrics and `evaluate_table` (and written again) where the datasets are
gone, and where `ablate` would not reuse the tables: their key hashes the table code
(`evaluation_code_version`), and any change to it (a reader's new check) makes `ablate` rebuild
every table from the datasets.

What is scored is exactly what the report names: each table must be the one run.json lists, built
under the run's recorded settings (`load_report_table` refuses any other with one line). The rows
this gives are the rows a fresh `ablate` would give on these tables; the tables themselves stay as
the earlier table code built them, and a rewritten report says so (`provenance`: run.json's
`rescored`, a sentence in ablation.md's header).

`rescore_report` scores every table in a pool (one dataset per worker, bodyx_eval.pool) and keeps
each table's rows under `out/rescore/` as soon as they are made, so an interrupted run resumes
with the tables not yet scored; `check_rows` compares rows with the committed ones.
"""
from __future__ import annotations

import json
import math
import random
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any

import pandas as pd

from bodyx_eval.ablation import (
    AGGREGATE,
    PAPER_SETS,
    AblationResult,
    AblationSettings,
    aggregate,
    dataset_label,
    evaluate_table,
    rows_per_table,
    scoring_code_version,
    variant_sets,
)
from bodyx_eval.cells import CellTable, evaluation_code_version
from bodyx_eval.errors import BodyxError
from bodyx_eval.pool import Count, map_datasets
from bodyx_eval.report import recorded_settings, write_report
from bodyx_eval.report.io import write_text
from bodyx_eval.table_settings import CellTableSettings

ROWS_DIR = "rescore"
"""Under the report directory: each table's rescored rows (`<table stem>.json`), kept until the
report is written so that an interrupted rescoring resumes."""
ROW_KEY = ("dataset", "attributes", "classifier", "failure_policy", "normalization")
ATOL = 1e-9
"""Absolute tolerance of a row comparison. The same code on the same table repeats a row bit for
bit on one machine, and ablation.csv keeps every float's shortest round-trip repr; what a tolerance
must absorb is floating-point noise only (another BLAS or libm rounding an EM likelihood or a BIC
differently, ~1e-12 on values of order 10^2). Any real change moves a metric by far more: one cell
called otherwise moves a balanced accuracy by at least 1 / (2 x cells), about 3e-3 here."""


@dataclass(frozen=True)
class ReportTable:
    """One dataset of a report as its run.json names it: the table file and the key in its name."""

    name: str
    scene: str
    path: Path
    key: str


def read_run(out: Path) -> dict[str, Any]:
    """run.json of the report in `out`, or one BodyxError line."""
    path = Path(out) / "run.json"
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise BodyxError(f"{path}: not a readable report record ({exc}); expected the run.json of an ablate run") \
            from None


def report_tables(out: Path, run: dict[str, Any]) -> list[ReportTable]:
    """The tables run.json names, in its order; the key is the file name's last `-` field
    (`ablation.plan_table` names a table `<dataset>-<key>.npz`)."""
    tables = []
    for entry in run.get("datasets") or []:
        path = Path(out) / str(entry["table"])
        stem = path.name.removesuffix(".npz")
        prefix, _, key = stem.rpartition("-")
        if prefix != entry["name"] or not key:
            raise BodyxError(f"{Path(out) / 'run.json'}: table {entry['table']} of {entry['name']}: expected a file "
                             f"named {entry['name']}-<key>.npz")
        tables.append(ReportTable(str(entry["name"]), str(entry["scene"]), path, key))
    if not tables:
        raise BodyxError(f"{Path(out) / 'run.json'}: names no dataset; nothing to rescore")
    return tables


def settings_mismatch(params: dict[str, Any], table: CellTableSettings) -> tuple[str, Any, Any] | None:
    """The first field where a table's recorded `params` (cells.TablePass.table_fields: the
    settings whole, each attribute's parameters resolved once it met the data) disagree with the
    settings `table`, as (field, the table's, the settings'); None if they agree. An attribute's
    parameter counts where the settings give it: the rest the attribute resolved itself."""
    wanted = json.loads(json.dumps(asdict(table)))
    for name in sorted({*params, *wanted} - {"attribute_params"}):
        if params.get(name) != wanted.get(name):
            return name, params.get(name), wanted.get(name)
    resolved = params.get("attribute_params") or {}
    if sorted(resolved) != sorted(table.attributes):
        return "params.attribute_params", sorted(resolved), sorted(table.attributes)
    for attribute, given in wanted["attribute_params"].items():
        for name, value in given.items():
            if resolved[attribute].get(name) != value:
                return f"attribute_params.{attribute}.{name}", resolved[attribute].get(name), value
    return None


def load_report_table(entry: ReportTable, settings: AblationSettings) -> CellTable:
    """The table, if it is the one the report was scored on: its stored key is the one in its
    file name (which run.json records), it is the named dataset's, and it was built under the
    run's recorded table settings. Anything else is a table of another run: one BodyxError line
    naming the file, the field, what it holds and what the report records."""
    if not entry.path.is_file():
        raise BodyxError(f"{entry.path}: missing; run.json names it as the cell table of {entry.name}")
    table = CellTable.load(entry.path)
    mismatch = (("key", table.key, entry.key) if table.key != entry.key
                else ("dataset", dataset_label(table), entry.name) if dataset_label(table) != entry.name
                else settings_mismatch(table.params, settings.table))
    if mismatch is not None:
        field_name, got, want = mismatch
        raise BodyxError(f"{entry.path}: a cell table of another run: its {field_name} is {json.dumps(got)}, "
                         f"the report's run.json records {json.dumps(want)}; only the report's own tables are rescored")
    return table


def rescore_table(table: CellTable, settings: AblationSettings, scene: str,
                  subsets: Sequence[tuple[str, ...]] = (), classifiers: Sequence[str] = (),
                  on_rows: Callable[[int], None] | None = None) -> list[dict[str, Any]]:
    """`evaluate_table` under the report's settings, on `subsets` and `classifiers` only when
    given (a sample). A row does not depend on which other rows are scored: the evaluations
    keep the report's normalizations in order (the first stays primary), and identical inputs
    are only shared, never changed."""
    narrowed = replace(settings, subsets=tuple(tuple(s) for s in subsets) or settings.subsets,
                       classifiers=tuple(classifiers) or settings.classifiers)
    return evaluate_table(table, narrowed, scene=scene, on_rows=on_rows)


def sample_units(names: Sequence[str], settings: AblationSettings, seed: int,
                 n_units: int = 3) -> list[tuple[str, tuple[str, ...]]]:
    """A seeded sample of (dataset, attribute subset) to rescore with every classifier, which
    scores every failure policy and normalization of the run on each. It covers every classifier:
    the first subset has one attribute (a single-attribute classifier runs there only); the second
    is one of the paper's sets with more than one attribute holding an attribute that can fail
    (the policies differ there, and the separation gates run); the rest are any subsets. The
    datasets are distinct while there are enough."""
    rng = random.Random(seed)
    subsets = settings.scored_subsets()
    singles = [s for s in subsets if len(s) == 1]
    gated = [s for s in subsets if len(s) > 1 and s in set(variant_sets(PAPER_SETS, settings.table.attributes))
             and "disparity" in s] or [s for s in subsets if len(s) > 1] or subsets
    chosen = [rng.choice(singles or subsets), rng.choice(gated)]
    chosen += [rng.choice(subsets) for _ in range(max(0, n_units - 2))]
    datasets = rng.sample(list(names), min(len(names), n_units))
    return [(datasets[i % len(datasets)], subset) for i, subset in enumerate(chosen[:n_units])]


def committed_rows(out: Path) -> pd.DataFrame:
    """The per-dataset rows of the report's ablation.csv (the aggregates left out)."""
    path = Path(out) / "ablation.csv"
    try:
        frame = pd.read_csv(path, low_memory=False)
    except (OSError, ValueError) as exc:
        raise BodyxError(f"{path}: not a readable ablation table ({exc})") from None
    return frame[frame["dataset"] != AGGREGATE]


def _same(now: Any, then: Any, atol: float) -> bool:
    """Numbers within `atol` (NaN equals NaN), anything else as text (an empty cell is "")."""
    def blank(v: Any) -> bool:
        return v is None or (isinstance(v, float) and math.isnan(v))
    if blank(now) and blank(then):
        return True
    if isinstance(now, (int, float)) and isinstance(then, (int, float)) and not blank(now) and not blank(then):
        return abs(float(now) - float(then)) <= atol
    return ("" if blank(now) else str(now)) == ("" if blank(then) else str(then))


def check_rows(rows: Sequence[dict[str, Any]], committed: pd.DataFrame, atol: float = ATOL) -> list[str]:
    """One line per rescored row that is missing from `committed` or differs from its committed
    row in any of the row's columns (first differing column, both values); empty if all agree."""
    index = {tuple(str(r[k]) for k in ROW_KEY): r for r in committed.to_dict("records")}
    problems = []
    for row in rows:
        key = tuple(str(row[k]) for k in ROW_KEY)
        then = index.get(key)
        if then is None:
            problems.append(f"{' / '.join(key)}: not in the committed rows")
            continue
        bad = [c for c in row if c != "scene" and not _same(row[c], then.get(c), atol)]
        if bad:
            problems.append(f"{' / '.join(key)}: {len(bad)} column(s) differ, first {bad[0]}: committed "
                            f"{then.get(bad[0])!r}, now {row[bad[0]]!r}")
    return problems


def provenance(run: dict[str, Any], tables: Sequence[ReportTable], classifiers: Sequence[str]) -> dict[str, Any]:
    """run.json's `rescored`: which code scored the rows and which built the tables (the run's
    recorded table code, each table's key), beside the current table code, which did not."""
    earlier = (run.get("rescored") or {}).get("table_code") or run.get("evaluation_code")
    return {
        "scoring_code": scoring_code_version(classifiers),
        "table_code": earlier,
        "table_keys": {t.name: t.key for t in tables},
        "current_table_code": evaluation_code_version(),
        "note": (f"rows scored again by the current scoring code from the report's committed cell tables; the "
                 f"tables were not rebuilt: they are those built by table code {earlier} (keys in their file names)"),
    }


def header_sentence(rescored: dict[str, Any]) -> str:
    """What ablation.md's header says of the code behind a rescored report."""
    return (f"rows rescored by scoring code {rescored['scoring_code']} from the committed cell tables, which "
            f"were built by the earlier table code {rescored['table_code']} and not rebuilt (the current table "
            f"code is {rescored['current_table_code']}; each table's key is in its file name)")


def mark_header(out: Path, rescored: dict[str, Any]) -> Path:
    """ablation.md's header names the code that built its tables (tables.markdown writes the
    current table code): in a rescored report, the sentence of `header_sentence` instead."""
    return replace_header_code(out, header_sentence(rescored))


def replace_header_code(out: Path, sentence: str) -> Path:
    """ablation.md's header with `sentence` in place of the current table code tables.markdown
    wrote: a report rewritten without rebuilding its tables (`--report-only`, `--rescore`) names
    the code that built them, not the code that rewrote it."""
    path = Path(out) / "ablation.md"
    text = path.read_text(encoding="utf-8")
    written = f"evaluation code {evaluation_code_version()}"
    if written not in text:
        raise BodyxError(f"{path}: no '{written}' in its header to replace with the code that built its tables")
    return write_text(path, text.replace(written, sentence, 1))


def _cached_rows(path: Path, scoring: str, table: ReportTable, settings: AblationSettings) -> list[dict] | None:
    """A table's rows from an earlier, interrupted rescoring under the same code and settings."""
    try:
        kept = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    same = (kept.get("scoring_code") == scoring and kept.get("table_key") == table.key
            and kept.get("settings") == json.loads(json.dumps(asdict(settings), default=str)))
    return kept["rows"] if same else None


def _plain(value: Any) -> Any:
    """A numpy scalar in a row as the Python number it holds (json.dumps' `default`)."""
    if hasattr(value, "item"):
        return value.item()
    raise TypeError(f"a row value of type {type(value).__name__} is not JSON")


def _rescore_task(table: ReportTable, settings: AblationSettings, out: Path, scoring: str,
                  on_rows: Callable[[int], None] | None = None) -> list[dict[str, Any]]:
    """Worker: one table's rows, from `out/rescore/` if an earlier run made them, else scored
    and kept there (with the CPU seconds they took) before they are returned."""
    kept = Path(out) / ROWS_DIR / f"{table.path.name.removesuffix('.npz')}.json"
    rows = _cached_rows(kept, scoring, table, settings)
    if rows is not None:
        if on_rows is not None:
            on_rows(len(rows))
        return rows
    start = time.process_time()
    rows = evaluate_table(load_report_table(table, settings), settings, scene=table.scene, on_rows=on_rows)
    kept.parent.mkdir(parents=True, exist_ok=True)
    write_text(kept, json.dumps({"scoring_code": scoring, "table_key": table.key,
                                 "settings": json.loads(json.dumps(asdict(settings), default=str)),
                                 "cpu_seconds": time.process_time() - start, "rows": rows},
                                default=_plain) + "\n")
    return rows


def rescore_report(out: Path, workers: int | None = None, figures: str = "first",
                   progress: bool = True) -> AblationResult:
    """Score every table of the report in `out` again and write the report from those rows
    (ablation.csv, .md, claims.md, figures, run.json with `rescored`). Every table is checked
    before any is scored; rows kept under `out/rescore/` by an interrupted run are reused."""
    out = Path(out)
    run = read_run(out)
    settings = recorded_settings(run)
    tables = report_tables(out, run)
    for table in tables:
        load_report_table(table, settings)
    scoring = scoring_code_version(settings.classifiers)
    results = map_datasets(partial(_rescore_task, settings=settings, out=out, scoring=scoring), tables,
                           [t.name for t in tables],
                           [Count("rows", "rescore", "row", len(tables) * rows_per_table(settings))], workers, progress)
    rows = [row for table_rows in results for row in table_rows]
    result = AblationResult(settings, [t.name for t in tables], [t.path for t in tables], rows, aggregate(rows),
                            scenes={t.name: t.scene for t in tables},
                            identities={d["name"]: d["identity"] for d in run["datasets"] if "identity" in d})
    rescored = provenance(run, tables, settings.classifiers)
    write_report(result, out, figures=figures)
    record = read_run(out)
    record.update(evaluation_code=rescored["table_code"], rescored=rescored)
    write_text(out / "run.json", json.dumps(record, indent=2, default=str) + "\n")
    mark_header(out, rescored)
    return result


__all__ = ["ATOL", "ReportTable", "check_rows", "committed_rows", "load_report_table", "read_run",
           "report_tables", "rescore_report", "rescore_table", "sample_units"]
