"""Do two points of a sweep agree within their intervals? The check that lets a sweep
render at 160 x 120 instead of 320 x 240 (issue "Sweeps on Dask"; sweeps/resolution.toml).

The rule, fixed before any number was looked at: the two points agree when, for the
paper's classifier, every attribute subset, every failure policy and every metric the
regime figures plot (`LINE_METRICS`), the two 95 % intervals over seeds overlap. A
comparison without an interval (fewer than two seeds, or an undefined metric) cannot
show agreement, so it counts as a disagreement. The claims' verdicts of both points are
listed beside it, for information: a verdict can flip on a small shift near its
threshold while every interval overlaps.

    python -m bodyx_sweep.agreement reports/sweeps/resolution [--axis preset --a paper --b paper-160]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from bodyx_eval.errors import BodyxError
from bodyx_eval.report.io import save_figure, write_csv, write_text
from bodyx_sweep.report import LINE_METRICS, point_results, read_rows
from bodyx_sweep.spec import load_spec

CLASSIFIER = "paper"
METRICS = tuple(name for name, _ in LINE_METRICS)
MATCH = ("attributes", "failure_policy", "normalization")


def compare(points: pd.DataFrame, axis: str, a: str, b: str) -> pd.DataFrame:
    """One row per (attribute subset, failure policy, normalization, metric): both points'
    means and intervals and whether the intervals overlap."""
    mine = points[points["classifier"] == CLASSIFIER]
    sides = {v: mine[mine[axis].astype(str) == v].set_index(list(MATCH)) for v in (a, b)}
    for v, side in sides.items():
        if side.empty:
            raise BodyxError(f"points.csv: no `{CLASSIFIER}` rows with {axis} = {v}")
    keys = sides[a].index.intersection(sides[b].index)
    rows = []
    for key in keys:
        for metric in METRICS:
            row = dict(zip(MATCH, key), metric=metric)
            for v, tag in ((a, "a"), (b, "b")):
                s = sides[v].loc[key]
                row.update({f"{tag}_mean": s[metric], f"{tag}_low": s[f"{metric}_ci_low"],
                            f"{tag}_high": s[f"{metric}_ci_high"], f"{tag}_n": s[f"{metric}_n"]})
            row["overlap"] = bool(row["a_low"] <= row["b_high"] and row["b_low"] <= row["a_high"])  # NaN: False
            rows.append(row)
    return pd.DataFrame(rows)


def verdict_table(spec_path: Path, rows: pd.DataFrame, axis: str, a: str, b: str) -> pd.DataFrame:
    """The claims' verdicts of the two points side by side, one row per (version, claim, policy)."""
    spec = load_spec(spec_path)
    by_value: dict[str, dict] = {}
    for pr in point_results(spec, rows):   # one point per value x evaluator choice (e.g. failure policy)
        by_value.setdefault(str(dict(pr.point.values)[axis]), {}).update(pr.verdicts)
    if a not in by_value or b not in by_value:
        raise BodyxError(f"{spec_path}: the sweep has no scored point with {axis} = {a} and one with {b}")
    return pd.DataFrame([{"version": k[0], "claim": k[1], "failure_policy": k[2], a: by_value[a][k],
                          b: by_value[b].get(k, "")} for k in by_value[a]])


def agreement_figure(comparison: pd.DataFrame, a: str, b: str) -> Figure:
    fig = Figure(figsize=(4 * len(METRICS), 4.2))
    axes = fig.subplots(1, len(METRICS), squeeze=False)
    labels = dict(LINE_METRICS)
    for ax, metric in zip(axes[0], METRICS):
        c = comparison[comparison["metric"] == metric]
        for ok, colour in ((True, "#4c72b0"), (False, "#c44e52")):
            s = c[c["overlap"] == ok]
            ax.errorbar(s["a_mean"], s["b_mean"], xerr=_errors(s, "a"), yerr=_errors(s, "b"), fmt="o", ms=3, lw=0.8,
                        color=colour, label="intervals overlap" if ok else "intervals apart")
        ax.plot([0, 1], [0, 1], color="grey", lw=0.8, ls="--")
        ax.set(xlim=(0, 1), ylim=(0, 1), xlabel=a, ylabel=b, title=labels[metric], aspect="equal")
    axes[0][0].legend(loc="upper left", fontsize=8)
    fig.suptitle(f"classifier `{CLASSIFIER}`: every attribute subset and failure policy, mean and 95 % interval")
    fig.tight_layout()
    return fig


def report(sweep_dir: Path, axis: str, a: str, b: str) -> bool:
    """Write agreement.md / .csv / .png into the sweep's directory; True if the points agree."""
    points_path = sweep_dir / "points.csv"
    if not points_path.is_file():
        raise BodyxError(f"{points_path}: missing; run the sweep first")
    comparison = compare(pd.read_csv(points_path), axis, a, b)
    verdicts = verdict_table(sweep_dir / "spec.toml", read_rows(sweep_dir / "sweep.csv"), axis, a, b)
    agree = bool(len(comparison)) and bool(comparison["overlap"].all())
    n_seeds = sorted(set(comparison["a_n"].dropna().astype(int)) | set(comparison["b_n"].dropna().astype(int)))
    apart = comparison[~comparison["overlap"]]
    same = int((verdicts[a] == verdicts[b]).sum())
    lines = [
        f"# Agreement of `{axis} = {b}` with `{axis} = {a}`", "",
        f"Made by `python -m bodyx_sweep.agreement {sweep_dir}` from this directory's `points.csv`. Rule "
        f"(`bodyx_sweep/agreement.py`, fixed before the numbers): for classifier `{CLASSIFIER}`, every attribute "
        f"subset, failure policy and metric of the regime figures ({', '.join(f'`{m}`' for m in METRICS)}), "
        f"the two 95 % intervals over seeds overlap. n = {', '.join(map(str, n_seeds))} seeds per point.", "",
        f"**Verdict: {'they agree' if agree else 'they do not agree'}**: {int(comparison['overlap'].sum())} of "
        f"{len(comparison)} intervals overlap.", "",
        f"How much the rule can see: the mean interval half-width is {_half_width(comparison, 'a'):.2f} at "
        f"`{a}` and {_half_width(comparison, 'b'):.2f} at `{b}`; the largest difference of means is "
        f"{_largest(comparison)}.", "",
        f"Claims' verdicts (information, not the rule): the same in {same} of {len(verdicts)} "
        f"(version, claim, failure policy) cells.", "",
        "![agreement](agreement.png)", "",
    ]
    if len(apart):
        lines += ["## Intervals that do not overlap", "",
                  f"| attributes | failure policy | metric | {a} | {b} |", "|---|---|---|---|---|"]
        lines += [f"| {r['attributes']} | {r['failure_policy']} | {r['metric']} | {_ci(r, 'a')} | {_ci(r, 'b')} |"
                  for _, r in apart.iterrows()]
        lines.append("")
    lines += ["## Claims' verdicts", "", f"| version | claim | failure policy | {a} | {b} |", "|---|---|---|---|---|"]
    lines += [f"| {r['version']} | {r['claim']} | {r['failure_policy']} | {r[a]} | {r[b]} |"
              for r in verdicts.to_dict("records")]
    write_csv(sweep_dir / "agreement.csv", comparison)
    save_figure(agreement_figure(comparison, a, b), sweep_dir / "agreement.png")
    write_text(sweep_dir / "agreement.md", "\n".join(lines) + "\n")
    return agree


def _errors(rows: pd.DataFrame, tag: str) -> list[pd.Series]:
    """Matplotlib's (below, above) error lengths of the intervals."""
    mean = rows[f"{tag}_mean"]
    return [(mean - rows[f"{tag}_low"]).clip(lower=0), (rows[f"{tag}_high"] - mean).clip(lower=0)]


def _half_width(comparison: pd.DataFrame, tag: str) -> float:
    return float(((comparison[f"{tag}_high"] - comparison[f"{tag}_low"]) / 2).mean())


def _largest(comparison: pd.DataFrame) -> str:
    gap = (comparison["b_mean"] - comparison["a_mean"]).abs()
    if gap.isna().all():
        return "undefined"
    r = comparison.loc[gap.idxmax()]
    return (f"{gap.max():.2f} ({r['metric']}, attributes {r['attributes']}, failure policy {r['failure_policy']}: "
            f"{_ci(r, 'a')} vs {_ci(r, 'b')})")


def _ci(row: Any, tag: str) -> str:
    mean, low, high = (row[f"{tag}_{k}"] for k in ("mean", "low", "high"))
    return "undefined" if np.isnan(mean) else f"{mean:.2f} [{low:.2f}, {high:.2f}]"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bodyx_sweep.agreement", description=__doc__.splitlines()[0])
    p.add_argument("sweep", type=Path, help="a sweep's report directory (reports/sweeps/NAME)")
    p.add_argument("--axis", default="preset", help="the axis whose two values are compared (default preset)")
    p.add_argument("--a", default="paper", help="the reference value (default paper)")
    p.add_argument("--b", default="paper-160", help="the value checked against it (default paper-160)")
    args = p.parse_args(argv)
    try:
        agree = report(args.sweep, args.axis, args.a, args.b)
    except BodyxError as exc:
        print(f"bodyx_sweep.agreement: error: {exc}", file=sys.stderr)
        return 2
    print(f"{args.sweep / 'agreement.md'}: {'agree' if agree else 'do not agree'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
