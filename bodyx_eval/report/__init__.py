"""The ablation report: ablation.csv, ablation.md, claims.md, figures/ and run.json.

    result = run_ablation(dirs, out, settings)
    write_report(result, out)
"""
from __future__ import annotations

import json
import warnings
from pathlib import Path

import pandas as pd
from sklearn.exceptions import ConvergenceWarning

from bodyx.progress import stage
from bodyx_eval.ablation import AGGREGATE, AblationResult, AblationSettings, aggregate, settings_record
from bodyx_eval.classifiers._base import DegenerateInputWarning
from bodyx_eval.environment import environment
from bodyx_eval.errors import BodyxError
from bodyx_eval.report.claims import write_claims
from bodyx_eval.report.claims_figure import write_claims_figures
from bodyx_eval.report.figures import write_figures
from bodyx_eval.report.io import write_text
from bodyx_eval.report.summary_figures import write_summary_figures
from bodyx_eval.report.tables import write_csv_table, write_markdown
from bodyx_eval.table_settings import CellTableSettings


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
    with stage("ablate: figures", enabled=figures != "none"), warnings.catch_warnings():
        # already recorded in the rows' notes
        warnings.simplefilter("ignore", DegenerateInputWarning)
        warnings.simplefilter("ignore", ConvergenceWarning)
        drawn = write_figures(result, drawn_tables, out)
        summary = (write_claims_figures(result, out) + write_summary_figures(result, out)
                   if figures != "none" else [])
    with stage("ablate: writing ablation.csv, ablation.md, claims.md, run.json"):
        paths = [
            write_csv_table(result, out / "ablation.csv"),
            write_markdown(result, tables, drawn, out / "ablation.md", summary),
            write_claims(result, out / "claims.md"),
            write_text(out / "run.json", json.dumps({**settings_record(result, out), "environment": environment()},
                                                    indent=2, default=str) + "\n"),
        ]
    return paths + summary + [p for ps in drawn.values() for p in ps]


def read_report(out: str | Path) -> AblationResult:
    """A written report read back as the AblationResult that made it: the settings from
    `run.json`, the per-dataset rows from `ablation.csv` (the aggregates are computed again
    from them, by the current statistics), the cached tables `run.json` names. Lets
    `ablate --report-only` (and the README's generated tables) rewrite a report under the
    current report code without scoring anything again."""
    out = Path(out)
    try:
        run = json.loads((out / "run.json").read_text(encoding="utf-8"))
        frame = pd.read_csv(out / "ablation.csv", low_memory=False)
    except (OSError, ValueError) as exc:
        raise BodyxError(f"{out}: not a readable report ({exc}); run `bodyx-eval ablate` first") from None
    settings = recorded_settings(run)
    # the aggregate rows' own columns (intervals, ceiling comparisons) are empty on the
    # per-dataset rows: dropped, so the rows are the ones scoring produced
    per_dataset = frame[frame["dataset"] != AGGREGATE]
    own = [c for c in per_dataset.columns if c.startswith(("ceiling", "beats_ceiling"))
           or c.endswith(("_ci_low", "_ci_high", "_n", "_median", "_min", "_max"))]
    per_dataset = per_dataset.drop(columns=[c for c in own if per_dataset[c].isna().all()])
    rows = per_dataset.assign(note=per_dataset["note"].fillna("") if "note" in per_dataset else "").to_dict("records")
    datasets = [d["name"] for d in run["datasets"]]
    return AblationResult(settings, datasets, [out / d["table"] for d in run["datasets"]], rows, aggregate(rows),
                          scenes={d["name"]: d["scene"] for d in run["datasets"]},
                          identities={d["name"]: d["identity"] for d in run["datasets"] if "identity" in d})


def recorded_settings(run: dict) -> AblationSettings:
    """The AblationSettings a report's run.json records (`settings_record`), so that what
    reads a report back (read_report, a rescoring) scores under the run's own choices."""
    s = run["settings"]
    # a run.json of the earlier layout kept the table's settings at the top level
    table = s["table"] if "table" in s else {"attributes": s["attributes"], "quantizer": s["quantizer"],
                                               "max_frames": s.get("max_frames"), **(s.get("build") or {})}
    table = {k: tuple(v) if isinstance(v, list) and k in ("attributes", "episodes") else v
             for k, v in table.items()}
    subsets = tuple(tuple(x) for x in s.get("subsets") or ())
    settings = AblationSettings(
        table=CellTableSettings(**table), classifiers=tuple(s["classifiers"]), seed=int(s["seed"]),
        prefer_format=s["prefer_format"], failure_policies=tuple(s["failure_policies"]),
        normalizations=tuple(s["normalizations"]), min_valid=int(s["min_valid"]), subsets=subsets)
    return settings


__all__ = ["read_report", "recorded_settings", "write_report"]
