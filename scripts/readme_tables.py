"""The README's generated blocks: the reference-report tables, from the committed report,
and the reliability benchmarks' summary and the jobs' time and disk, from their records
under reports/bench/.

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
sys.path.insert(0, str(ROOT / "scripts"))

from bench_rows import speed_benchmarks  # noqa: E402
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


JOB_COSTS = ROOT / "reports" / "bench" / "job_costs.json"
REFERENCE_DATASETS = (("paper", 10), ("static", 3))   # `make reference`: REFERENCE_SEEDS, CONTROL_SEEDS


def _duration(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 600:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 60:.0f} min" if seconds < 5400 else f"{seconds / 3600:.1f} h"


def _size(n_bytes: float) -> str:
    return f"{n_bytes / 1e9:.2f} GB" if n_bytes >= 1e9 else f"{n_bytes / 1e6:.0f} MB"


def sweep_plans() -> list[dict]:
    """Per committed sweep spec: its datasets (generator points x seeds), frames, and frames
    per image size, from the spec alone (what `bodyx-sweep` would render into an empty store)."""
    from bodyx_sweep.spec import load_spec
    plans = []
    for path in sorted((ROOT / "sweeps").glob("*.toml")):
        spec = load_spec(path)
        configs = [g.config(seed, "egl") for g in dict.fromkeys(p.generator for p in spec.points())
                   for seed in spec.seeds]
        by_size: dict[tuple[int, int], int] = {}
        for c in configs:
            size = (c.camera.width, c.camera.height)
            by_size[size] = by_size.get(size, 0) + c.episodes * c.frames_per_episode
        plans.append({"name": path.stem, "datasets": len(configs), "by_size": by_size})
    return plans


def job_costs(_: AblationResult | None = None) -> str:
    """`make demo` as measured (benchmarks/job_costs.py demo), and estimates for `make
    reference` and the committed sweeps from the rates that record measured, each labelled."""
    record = json.loads(JOB_COSTS.read_text())
    demo = record["demo"]
    steps = {}
    for step in demo["steps"]:
        cmd = step["command"]
        kind = ("render" if "datasets/paper-seed" in cmd and "bodyx-generate" in cmd else
                "mcap" if "paper-mcap-sample" in cmd else "ablate" if "bodyx-eval ablate" in cmd else
                "view" if "bodyx-eval view" in cmd else "setup")
        steps.setdefault(kind, []).append(step)
    seeds = {k: v for k, v in demo["datasets"].items() if "paper-seed" in k}
    seed_frames = sum(d["frames"] for d in seeds.values())
    seed_bytes = sum(d["bytes"] for d in seeds.values())
    render_wall = sum(s["wall_s"] for s in steps["render"])
    rates = {(320, 240): (seed_frames / render_wall, seed_bytes / seed_frames, "the demo's rendering")}
    measured = {entry["preset"]: entry for key, entry in record.items() if key.startswith("rate:")}
    for entry in measured.values():
        rates.setdefault((entry["width"], entry["height"]),
                         (entry["frames"] / entry["render_s"], entry["bytes"] / entry["frames"],
                          f"`job_costs.py rate {entry['preset']}`, one episode at load "
                          f"{entry['load_avg_1min_after']:.1f}"))
    names = {"render": f"render paper seeds ({len(seeds)} x {seed_frames // len(seeds):,} frames)",
             "mcap": "the MCAP sample (1 episode)", "ablate": f"`bodyx-eval ablate` ({len(seeds)} datasets)",
             "view": "the rerun recording", "setup": "system packages check"}
    rows = [f"| {names[k]} | {_duration(sum(s['wall_s'] for s in v))} | "
            f"{_duration(sum(s['cpu_s'] for s in v))} | {max(s['load_avg_peak'] for s in v):.1f} |"
            for k, v in steps.items() if k != "setup"]
    mcap = demo["datasets"]["datasets/paper-mcap-sample"]["bytes"]
    ablate_wall = sum(s["wall_s"] for s in steps["ablate"])
    per_seed = seed_frames // len(seeds)
    rate, per_frame, _ = rates[(320, 240)]
    ref = []   # (preset, seeds, frames/s, bytes/frame, measured by)
    for preset, n in REFERENCE_DATASETS:
        entry = measured.get(preset)
        ref.append((preset, n, entry["frames"] / entry["render_s"], entry["bytes"] / entry["frames"],
                    f"`job_costs.py rate {preset}`, one episode at load {entry['load_avg_1min_after']:.1f}")
                   if entry else (preset, n, rate, per_frame, "the demo's rendering"))
    n_ref = sum(n for _, n, *_ in ref)
    ref_s = sum(n * per_seed / r for _, n, r, _, _ in ref)
    ref_bytes = sum(n * per_seed * b for _, n, _, b, _ in ref)
    lines = [
        f"Measured by `benchmarks/job_costs.py demo` on a fresh clone (`reports/bench/job_costs.json`: "
        f"{demo['nproc']} cores, {demo['cpu_model']}, {demo['mem_gb']:g} GB; the environment already set up, "
        f"peak 1-minute load {max(s['load_avg_peak'] for s in demo['steps']):.1f}):",
        "",
        "| `make demo` step | wall | CPU | peak load |",
        "|---|---:|---:|---:|",
        *rows,
        f"| **all** | **{_duration(demo['wall_s'])}** | {_duration(demo['cpu_s'])} | |",
        "",
        f"Disk: {_size(seed_bytes / len(seeds))} per paper seed, {_size(seed_bytes + mcap)} of datasets in all "
        f"(the MCAP sample {_size(mcap)}); `reports/demo` {_size(demo['report']['bytes'])}. "
        f"Rendering ran at {rate:.1f} frames/s.",
        "",
        f"`make reference` is not timed here. Estimated, not measured: it renders {n_ref} x {per_seed:,} = "
        f"{n_ref * per_seed:,} frames, about {_duration(ref_s)} ("
        + "; ".join(f"{n} `{p}` seeds at {r:.1f} frames/s, {src}" for p, n, r, _, src in ref)
        + f"), and its ablation scores {n_ref} datasets, about {_duration(ablate_wall * n_ref / len(seeds))} at "
        f"the demo's {_duration(ablate_wall / len(seeds))} a dataset; its datasets take about {_size(ref_bytes)}.",
        "",
        "The committed sweeps (`make sweeps`), rendering into an empty store, estimated, not measured: their "
        "frames from the specs, at the rate and bytes per frame measured at that image size (scoring not "
        "included; a sweep's datasets are shared through the store, so sweeps that share points render less; "
        + "; ".join(f"{w}x{h} at {r:.1f} frames/s, {src}" for (w, h), (r, _, src) in sorted(rates.items(), reverse=True))
        + "):",
        "",
        "| sweep | datasets | frames (image size) | rendering, est. | disk, est. |",
        "|---|---:|---|---:|---:|",
    ]
    for plan in sweep_plans():
        sizes = sorted(plan["by_size"].items(), key=lambda kv: -kv[0][0])
        frames = ", ".join(f"{n:,} ({w}x{h})" for (w, h), n in sizes)
        known = all(size in rates for size, _ in sizes)
        render = (_duration(sum(n / rates[size][0] for size, n in sizes)) if known else
                  "not measured at " + ", ".join(f"{w}x{h}" for (w, h), _ in sizes if (w, h) not in rates))
        disk = _size(sum(n * rates[size][1] for size, n in sizes)) if known else "-"
        lines.append(f"| `{plan['name']}` | {plan['datasets']} | {frames} | {render} | {disk} |")
    return "\n".join(lines)


TIER_TARGETS = {"test": 180, "all": 1200}   # seconds on 2 cores: the fast tier, and .ci/run's tiers together


def test_tiers(_: AblationResult | None = None) -> str:
    """The test tiers' wall times, as benchmarks/test_tiers.py recorded them."""
    record = json.loads((ROOT / "reports" / "bench" / "test_tiers.json").read_text())
    rows = [f"| `make {tier}` | {_duration(r['wall_s'])} | {_duration(r['cpu_s'])} | {r['load_avg_peak']:.1f} | "
            f"{r['pytest']} |" for tier, r in record["tiers"].items()]
    return "\n".join([
        f"Measured by `benchmarks/test_tiers.py` (`reports/bench/test_tiers.json`, commit {record['commit'][:7]}"
        f"{'' if record['clean'] else ', with uncommitted changes'}, {record['nproc']} cores; every tier "
        f"`.ci/run` runs, {_duration(record['wall_s'])} in all):",
        "",
        "| tier | wall | CPU | peak load | pytest |",
        "|---|---:|---:|---:|---|",
        *rows,
        "",
        f"Targets: the fast tier within {_duration(TIER_TARGETS['test'])} "
        f"({'met' if record['tiers']['test']['wall_s'] <= TIER_TARGETS['test'] else 'not met'}), every tier together "
        f"within {_duration(TIER_TARGETS['all'])} "
        f"({'met' if record['wall_s'] <= TIER_TARGETS['all'] else 'not met'}).",
    ])


BLOCKS = {"reference-sets": sets_table, "reference-verdicts": verdict_table,
          "reliability-benchmarks": reliability_benchmarks, "job-costs": job_costs,
          "test-tiers": test_tiers, "speed-benchmarks": speed_benchmarks}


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
