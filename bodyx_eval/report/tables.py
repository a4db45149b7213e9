"""ablation.csv (every number) and ablation.md (the tables a reader looks at first)."""
from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from bodyx_eval.ablation import PAPER_SETS, AblationResult, dataset_label, subset_label
from bodyx_eval.cells import CellTable
from bodyx_eval.classifiers import get_classifier
from bodyx_eval.metrics import METRICS, texture_of_cells
from bodyx_eval.report.io import write_csv, write_text

HEADERS = {
    "recall_fine": "fine recall", "recall_coarse": "coarse recall", "precision": "precision",
    "recall": "recall", "iou": "IoU", "balanced_accuracy": "bal. acc.", "mcc": "MCC",
    "auroc": "AUROC",
}
MD_METRICS = ("recall_fine", "recall_coarse", "precision", "recall", "iou", "balanced_accuracy",
              "mcc", "auroc")
ORACLE_MARK = " †"
ORACLE_NOTE = "† uses the ground-truth labels (cross-validated): an upper bound, not something the robot could do."


def number(v: Any) -> str:
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.2f}"


def with_interval(row: dict[str, Any], metric: str) -> str:
    """"mean [low, high]" (the bootstrap 95 % interval over datasets), or the mean alone
    when there are too few datasets for an interval."""
    mean, low, high = row[metric], row[f"{metric}_ci_low"], row[f"{metric}_ci_high"]
    if isinstance(low, float) and math.isnan(low):
        return number(mean)
    return f"{number(mean)} [{number(low)}, {number(high)}]"


def classifier_label(name: str) -> str:
    return name + (ORACLE_MARK if get_classifier(name).uses_labels else "")


def ordered_subsets(result: AblationResult) -> list[str]:
    """The paper's attribute sets first (those the run has), then every other subset."""
    present = list(dict.fromkeys(r["attributes"] for r in result.aggregates))
    paper = [subset_label(s) for s in PAPER_SETS if subset_label(s) in present]
    return paper + [s for s in present if s not in paper]


def paper_subsets(result: AblationResult) -> list[str]:
    present = {r["attributes"] for r in result.aggregates}
    return [subset_label(s) for s in PAPER_SETS if subset_label(s) in present]


def md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def write_csv_table(result: AblationResult, path: Path) -> Path:
    """Per-dataset rows, then the aggregate rows (dataset = ALL) with their intervals."""
    per_dataset = pd.DataFrame(result.rows).assign(n_datasets=1)
    frame = pd.concat([per_dataset, pd.DataFrame(result.aggregates)], ignore_index=True)
    first = ["dataset", "attributes", "n_attributes", "classifier", "uses_labels", "n_datasets",
             "n_cells", "n_body", "n_fine", "n_coarse", "predicted_body", *METRICS]
    rest = [c for c in frame.columns if c not in first and c != "note"]
    return write_csv(path, frame[first + rest + ["note"]])


def _lookup(result: AblationResult) -> dict[tuple[str, str], dict[str, Any]]:
    return {(r["attributes"], r["classifier"]): r for r in result.aggregates}


def dataset_summary(tables: Sequence[CellTable]) -> str:
    rows = []
    for t in tables:
        texture = texture_of_cells(t.dominant_part, t.parts)
        body = t.is_body
        fine, coarse = int((body & (texture == "fine")).sum()), int((body & (texture == "coarse")).sum())
        rows.append([dataset_label(t), str(t.n_frames), str(t.q), str(int(body.sum())), str(fine),
                     str(coarse), f"{t.excluded_cells} ({t.excluded_visits} visits)"])
    return md_table(["dataset", "frames", "posture cells", "body cells", "fine part", "coarse part",
                     "cells excluded (too few visits)"], rows)


def markdown(result: AblationResult, tables: Sequence[CellTable], figures: dict[str, list[Path]],
             out: Path) -> str:
    agg = _lookup(result)
    s = result.settings
    n = len(result.datasets)
    parts = [
        f"# Ablation: {out.name}",
        "",
        (f"{n} dataset(s); attributes {', '.join(s.attributes)}; quantizer `{json.dumps(s.quantizer)}`; "
        f"seed {s.seed}. Values are means over the datasets with, for 2 or more datasets, the "
        "bootstrap 95 % interval of the mean in brackets. Every per-dataset number is in "
        "`ablation.csv`; the claims are checked in `claims.md`."),
        "",
        dataset_summary(tables),
        "",
        "Recall on the fine / coarse part counts the true body cells whose dominant robot part "
        "has that texture. " + ORACLE_NOTE,
        "",
        "## Classifiers",
        "",
        md_table(["name", "what it does"],
                 [[f"`{classifier_label(c)}`", get_classifier(c).summary] for c in s.classifiers]),
    ]
    paper_sets = paper_subsets(result)
    if "paper" in s.classifiers and paper_sets:
        parts += ["", "## The paper's attribute sets, classifier `paper`", "",
                  md_table(["attributes", *(HEADERS[m] for m in MD_METRICS)],
                           [[a, *(with_interval(agg[(a, "paper")], m) for m in MD_METRICS)]
                            for a in paper_sets])]
    if paper_sets:
        rows = [[a, f"`{classifier_label(c)}`", *(number(agg[(a, c)][m]) for m in MD_METRICS)]
                for a in paper_sets for c in s.classifiers if (a, c) in agg]
        parts += ["", "## The paper's attribute sets, every classifier (means)", "",
                  md_table(["attributes", "classifier", *(HEADERS[m] for m in MD_METRICS)], rows)]
    subsets = ordered_subsets(result)
    for title, cell in (
        ("balanced accuracy", lambda r: number(r["balanced_accuracy"])),
        ("fine / coarse recall", lambda r: f"{number(r['recall_fine'])} / {number(r['recall_coarse'])}"),
        ("AUROC of the decision score", lambda r: number(r["auroc"])),
    ):
        rows = [[a, *(cell(agg[(a, c)]) if (a, c) in agg else "n/a" for c in s.classifiers)] for a in subsets]
        parts += ["", f"## Every attribute subset: {title} (means)", "",
                  md_table(["attributes", *(f"`{classifier_label(c)}`" for c in s.classifiers)], rows)]
    notes = [f"- {r['attributes']} / `{r['classifier']}` on {r['dataset']}: {r['note']}"
             for r in result.rows if r["note"]]
    if notes:
        parts += ["", "## Notes", "", *notes]
    if figures:
        parts += ["", "## Figures", ""]
        for i, (dataset, paths) in enumerate(figures.items()):
            parts += [f"### {dataset}", ""]
            if i == 0:   # the first dataset's figures inline, the others as links
                parts += [f"![{p.stem}]({p.relative_to(out).as_posix()})" for p in paths]
            else:
                parts += [", ".join(f"[{p.stem}]({p.relative_to(out).as_posix()})" for p in paths)]
            parts += [""]
    return "\n".join(parts).rstrip() + "\n"


def write_markdown(result: AblationResult, tables: Sequence[CellTable], figures: dict[str, list[Path]],
                   path: Path) -> Path:
    return write_text(path, markdown(result, tables, figures, path.parent))
