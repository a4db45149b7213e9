"""The IoU cost of the dense pass's stereo matchers: `bodyx-eval dense` reports on the same
datasets, one per matcher, side by side, each against full-resolution SGBM.

    for m in sgbm sgbm-half bm; do
        bodyx-eval dense datasets/paper-seed0 datasets/paper-seed1 datasets/paper-seed2 \
            --out reports/dense-matchers/$m --matcher $m --classifiers paper --no-figures
    done
    python scripts/dense_matchers.py --out reports/dense-matchers \
        --runs sgbm=reports/dense-matchers/sgbm sgbm-half=reports/dense-matchers/sgbm-half bm=reports/dense-matchers/bm

(each run's cached tables, its cache/, are git-ignored; its dense.md, dense.csv, dense.json
and body3d.csv are committed beside the comparison.)

Reads each run's dense.csv (its per-dataset rows) and writes matchers.csv (one row per
matcher, attribute subset, method and metric) and matchers.md. The classifier is the
unsupervised `paper`, failures `zero` (the dense report's first table), so the runs need
only `--classifiers paper`. Per cell: the
mean over datasets with the dense report's interval (bodyx_eval.metrics.mean_and_ci, the
seed-level percentile bootstrap), and the paired difference to the reference matcher on
the same datasets with the same interval. A run on other datasets than the reference's
is refused (a difference is paired by dataset).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bodyx_eval.metrics import mean_and_ci  # noqa: E402

REFERENCE = "sgbm"
CLASSIFIER, POLICY = "paper", "zero"
# (method, metric): what the dense report's first table shows, per method
COLUMNS = (("dense", "iou_interior"), ("dense", "iou_band"), ("dense", "iou"),
           ("dense-per-row", "iou_interior"), ("centre", "iou_centre"))


def load(run: Path) -> pd.DataFrame:
    path = run / "dense.csv"
    if not path.is_file():
        raise SystemExit(f"--runs: {run} has no dense.csv (expected a `bodyx-eval dense` report directory)")
    rows = pd.read_csv(path)
    return rows[(rows["dataset"] != "ALL") & (rows["classifier"] == CLASSIFIER) & (rows["failure_policy"] == POLICY)]


def compare(runs: dict[str, Path]) -> pd.DataFrame:
    if REFERENCE not in runs:
        raise SystemExit(f"--runs: the reference matcher {REFERENCE} is needed (the differences are to it)")
    tables = {m: load(p) for m, p in runs.items()}
    ref = tables[REFERENCE]
    out = []
    for matcher, rows in tables.items():
        if set(rows["dataset"]) != set(ref["dataset"]):
            raise SystemExit(f"--runs: {matcher} ran on {sorted(set(rows['dataset']))}, {REFERENCE} on "
                             f"{sorted(set(ref['dataset']))}: the differences are paired by dataset")
        for subset in ref["attributes"].drop_duplicates():
            for method, metric in COLUMNS:
                pick = lambda t: t[(t["attributes"] == subset) & (t["method"] == method)].set_index("dataset")[metric]
                values, base = pick(rows), pick(ref)
                mean, low, high, n = mean_and_ci(values.to_numpy())
                d_mean, d_low, d_high, _ = mean_and_ci((values - base.reindex(values.index)).to_numpy())
                out.append({"matcher": matcher, "attributes": subset, "method": method, "metric": metric, "n": n,
                            "mean": mean, "ci_low": low, "ci_high": high,
                            f"minus_{REFERENCE}": d_mean, f"minus_{REFERENCE}_ci_low": d_low,
                            f"minus_{REFERENCE}_ci_high": d_high})
    return pd.DataFrame(out)


def markdown(table: pd.DataFrame, runs: dict[str, Path]) -> str:
    n = int(table["n"].max())
    datasets = ", ".join(sorted(load(runs[REFERENCE])["dataset"].unique()))
    lines = [
        "# Dense pass: IoU per stereo matcher",
        "",
        f"`bodyx-eval dense --classifiers {CLASSIFIER}` (otherwise the default settings) on {datasets} "
        f"(n = {n}), once per matcher (`--matcher`), failures `{POLICY}`. Each cell: the mean over datasets "
        f"[95 % seed-level bootstrap interval, as dense.md gives it; at n = 3 it is about the seeds' range], "
        f"then the paired difference to full-resolution `{REFERENCE}` on the same datasets, same interval. "
        f"The committed reference report (reports/paper/dense, n = 10, `{REFERENCE}`) was not rerun for this.",
        "",
    ]
    matchers = list(runs)
    for method, metric in COLUMNS:
        lines += [f"## {method}: `{metric}`", "",
                  "| attributes | " + " | ".join(f"`{m}`" for m in matchers) + " |",
                  "|---|" + "---|" * len(matchers)]
        sel = table[(table["method"] == method) & (table["metric"] == metric)]
        for subset in sel["attributes"].drop_duplicates():
            cells = []
            for m in matchers:
                r = sel[(sel["attributes"] == subset) & (sel["matcher"] == m)].iloc[0]
                cell = f"{r['mean']:.3f} [{r['ci_low']:.3f}, {r['ci_high']:.3f}]"
                if m != REFERENCE:
                    d = f"minus_{REFERENCE}"
                    cell += f"; Δ {r[d]:+.3f} [{r[d + '_ci_low']:+.3f}, {r[d + '_ci_high']:+.3f}]"
                cells.append(cell)
            lines.append(f"| {subset} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", nargs="+", required=True, metavar="MATCHER=DIR")
    parser.add_argument("--out", type=Path, default=ROOT / "reports" / "dense-matchers")
    args = parser.parse_args()
    runs = {}
    for item in args.runs:
        matcher, sep, path = item.partition("=")
        if not sep or not matcher or not path:
            print(f"--runs: expected MATCHER=DIR, got {item!r}", file=sys.stderr)
            raise SystemExit(2)
        runs[matcher] = Path(path)
    table = compare(runs)
    args.out.mkdir(parents=True, exist_ok=True)
    table.to_csv(args.out / "matchers.csv", index=False)
    (args.out / "matchers.md").write_text(markdown(table, runs) + "\n")
    print(f"wrote {args.out / 'matchers.csv'}, {args.out / 'matchers.md'}")


if __name__ == "__main__":
    main()
