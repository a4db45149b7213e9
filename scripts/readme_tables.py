"""The README's generated blocks: the reference-report tables, from the committed report,
and the reliability benchmarks' summary, from their records under reports/bench/.

    python scripts/readme_tables.py            # rewrite the generated blocks of README.md
    python scripts/readme_tables.py --check    # exit 1 when README.md is out of step

Each block sits between `<!-- generated: NAME -->` and `<!-- end: NAME -->` in README.md and
is made here from `reports/paper/ablation.csv` and `run.json` alone (the per-dataset rows are
re-judged by `bodyx_eval.report.claims`, exactly as `claims.md` was written), so a number in
those tables cannot drift from the report it cites. tests/test_readme_tables.py runs the check.
"""
from __future__ import annotations

import argparse
import json
import math
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bodyx_eval.ablation import PAPER_SETS, AblationResult, subset_label  # noqa: E402
from bodyx_eval.report import read_report  # noqa: E402
from bodyx_eval.report.claims import (  # noqa: E402
    CLAIMS_V3,
    CLASSIFIER,
    PRIMARY_MODEL,
    available_models,
    decide,
)

REPORT = ROOT / "reports" / "paper"
README = ROOT / "README.md"
COLUMNS = (("recall_fine_pure", "fine recall"), ("recall_coarse_pure", "coarse recall"),
           ("fpr_pure", "world FPR"), ("balanced_accuracy", "bal. acc."), ("auroc", "AUROC"))
NAMES = {"disparity": "disparity", "luminance": "luminance", "disparity+luminance": "disparity + luminance",
         "disparity+luminance+chroma+edge": "all four"}


def load_result(report: Path = REPORT) -> AblationResult:
    """The report's per-dataset rows and settings (no cell table is read)."""
    return read_report(report)


def _cell(row: dict | None, metric: str) -> str:
    if row is None or metric not in row or row[metric] is None or math.isnan(float(row[metric])):
        return "–"
    low, high = float(row[f"{metric}_ci_low"]), float(row[f"{metric}_ci_high"])
    return f"{float(row[metric]):.2f}" + ("" if math.isnan(low) else f" [{low:.2f}, {high:.2f}]")


def sets_table(result: AblationResult) -> str:
    """The paper's sets under every measurement model (the primary first), classifier
    `paper`, primary normalization: pure-cell recalls and world FPR, balanced accuracy and
    AUROC on all cells, mean [95 % bootstrap interval] over the reference scene's seeds."""
    scene, norm = result.reference_scene, result.settings.normalizations[0]
    agg = {(r["attributes"], r["classifier"], r["failure_policy"], r["normalization"], r["scene"]): r
           for r in result.aggregates}
    lines = ["| model | attributes | " + " | ".join(t for _, t in COLUMNS) + " |",
             "|---|---|" + "---|" * len(COLUMNS)]
    for model in available_models(result):
        for attrs in PAPER_SETS:
            if model.key != PRIMARY_MODEL and "disparity" not in attrs:
                continue   # luminance alone is the same under every model: shown once, with the primary
            row = agg.get((subset_label(model.attributes(attrs)), CLASSIFIER, model.policy_in(result), norm, scene))
            name = f"`{model.key}`" + (" (primary)" if model.key == PRIMARY_MODEL else "")
            lines.append(f"| {name} | {NAMES[subset_label(attrs)]} | "
                         + " | ".join(_cell(row, m) for m, _ in COLUMNS) + " |")
    return "\n".join(lines)


def verdict_table(result: AblationResult) -> str:
    """Claims v3 per model, the primary first, with the Holm-adjusted p."""
    models = available_models(result)
    decided = decide(result, models)
    lines = ["| claim | " + " | ".join(f"`{m.key}`" + (" (primary)" if m.key == PRIMARY_MODEL else "")
                                       for m in models) + " |",
             "|---|" + "---|" * len(models)]
    for claim in CLAIMS_V3:
        cells = []
        for m in models:
            d = decided[("v3", claim.key, m.key)]
            p = "" if math.isnan(d.p_adjusted) else f" ({d.p_adjusted:.2g})"
            cells.append(("**" + d.verdict + "**" if m.key == PRIMARY_MODEL else d.verdict) + p)
        lines.append(f"| {claim.key} | " + " | ".join(cells) + " |")
    family = next((d.family for (v, _, _), d in decided.items() if v == "v3"), 0)
    lines += ["", f"(Holm-adjusted p in brackets; one family of {family} verdicts; n = "
                  f"{sum(1 for d in result.datasets if result.scenes[d] == result.reference_scene)} seeds.)"]
    return "\n".join(lines)


def reliability_benchmarks(_: AblationResult | None = None) -> str:
    """The kill-and-resume and Ctrl-C benchmarks' records (reports/bench/), in two lines."""
    bench = ROOT / "reports" / "bench"
    kills = json.loads((bench / "kill_resume.json").read_text())
    stop = json.loads((bench / "sweep_interrupt.json").read_text())
    worst = max(r["exit_s_max"] for r in stop["results"].values())
    rounds = sum(len(r["rounds"]) for r in stop["results"].values())
    bad = sum(r["rounds_with_traceback"] + r["rounds_with_process_left"] for r in stop["results"].values())
    return "\n".join([
        f"- `benchmarks/kill_resume.py --kills {kills['kills']}`: {kills['passed']}/{kills['kills']} resumed to "
        f"the uninterrupted run's bytes and passed `verify`; {kills['start_up_kills']} kills timed into the pool's "
        f"start-up ({kills['start_up_kills_before_first_shard']} of them before the first shard file); "
        f"{kills['left_alive']} processes left alive in all (`reports/bench/kill_resume.json`).",
        f"- `benchmarks/sweep_interrupt.py`: Ctrl-C of a sweep ({', '.join(stop['results'])}), {rounds} rounds: "
        f"every one exit {'/'.join(map(str, sorted({c for r in stop['results'].values() for c in r['codes']})))}, "
        f"slowest exit {worst:.2f} s ({worst / 2.0:.2f} of the 2 s budget), {bad} rounds with a traceback or a "
        f"process left (`reports/bench/sweep_interrupt.json`).",
    ])


BLOCKS = {"reference-sets": sets_table, "reference-verdicts": verdict_table,
          "reliability-benchmarks": reliability_benchmarks}


def render(text: str, result: AblationResult) -> str:
    for name, make in BLOCKS.items():
        pattern = re.compile(rf"(<!-- generated: {name} -->\n)(?:.*?\n)?(<!-- end: {name} -->)", re.S)
        if not pattern.search(text):
            raise SystemExit(f"README.md: no block '<!-- generated: {name} -->' ... '<!-- end: {name} -->'")
        text = pattern.sub(lambda m: m.group(1) + make(result) + "\n" + m.group(2), text)
    return text


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--check", action="store_true", help="exit 1 when README.md differs from the generated blocks")
    args = p.parse_args(argv)
    text = README.read_text(encoding="utf-8")
    new = render(text, load_result())
    if args.check:
        if new != text:
            print("README.md: the generated reference tables are out of step with reports/paper; "
                  "run python scripts/readme_tables.py", file=sys.stderr)
            return 1
        return 0
    README.write_text(new, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
