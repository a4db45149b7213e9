"""The ablation report: ablation.csv, ablation.md, claims.md, figures/ and run.json.

    result = run_ablation(dirs, out, settings)
    write_report(result, out)
"""
from __future__ import annotations

import json
import warnings
from pathlib import Path

from sklearn.exceptions import ConvergenceWarning

from bodyx_eval.ablation import AblationResult, settings_record
from bodyx_eval.classifiers._base import DegenerateInputWarning
from bodyx_eval.report.claims import write_claims
from bodyx_eval.report.claims_figure import write_claims_figures
from bodyx_eval.report.figures import write_figures
from bodyx_eval.report.io import write_text
from bodyx_eval.report.summary_figures import write_summary_figures
from bodyx_eval.report.tables import write_csv_table, write_markdown


def write_report(result: AblationResult, out: str | Path, figures: str = "first") -> list[Path]:
    """Write every report file under `out`; returns their paths.

    figures: "first" draws the figures of the first dataset of each scene only (they
    show one dataset each, and the first stands for the others of its scene at a
    fraction of the time), "all" of every dataset, "none" skips them.
    """
    if figures not in ("first", "all", "none"):
        raise ValueError(f"figures must be 'first', 'all' or 'none', got {figures!r}")
    out = Path(out)
    tables = result.tables()
    firsts = {result.scenes[name]: table for name, table in reversed(list(zip(result.datasets, tables)))}
    drawn_tables = {"first": list(reversed(firsts.values())), "all": tables, "none": []}[figures]
    with warnings.catch_warnings():   # already recorded in the rows' notes
        warnings.simplefilter("ignore", DegenerateInputWarning)
        warnings.simplefilter("ignore", ConvergenceWarning)
        drawn = write_figures(result, drawn_tables, out)
        summary = (write_claims_figures(result, out) + write_summary_figures(result, out)
                   if figures != "none" else [])
    paths = [
        write_csv_table(result, out / "ablation.csv"),
        write_markdown(result, tables, drawn, out / "ablation.md", summary),
        write_claims(result, out / "claims.md"),
        write_text(out / "run.json", json.dumps(settings_record(result, out), indent=2, default=str) + "\n"),
    ]
    return paths + summary + [p for ps in drawn.values() for p in ps]


__all__ = ["write_report"]
