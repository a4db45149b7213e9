"""The README's performance table, made from the speed benchmarks' records under reports/bench/.

Each row is one record (`benchmarks/<name>.py` writes `reports/bench/<name>.json`): what was
measured, the ratios against the baseline measured in the same run (named so that above 1 means
slower), the target where issue 22 set one, and whether the record meets it. The targets live
here, beside the rows that judge them, so a record that moves changes the verdict with it.
scripts/readme_tables.py writes the table into README.md's block `speed-benchmarks`, and
tests/test_readme_tables.py keeps the two in step.
"""
from __future__ import annotations

import json
import statistics
import sys
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from generate.config import PRESETS  # noqa: E402

BENCH = ROOT / "reports" / "bench"

# The targets (seconds, frames/s or time ratios), each judged on its record below.
TARGETS = {
    "answer_s": 1.0,            # --help or a refused argument, any command
    "tiny_generate_s": 3.0,     # the whole `tiny` preset, worker start-up included
    "plan_10k_s": 10.0,         # planning 10,000 datasets, before the first task
    "generator_over_bare": 1.15,    # with the cheap codec
    "centre_pass_fps": 600.0,   # with the cheap codec
    "memory_2x": 1.2,           # peak RSS for twice the frames
    "sweep_fed_ideal": 1.10,    # Dask wall (start-up included) over the fed ideal
    "dense_over_centre": 3.0,   # with the dense default matcher
}
CHEAP_CODEC = "raw-zstd"


def _load(name: str) -> dict:
    return json.loads((BENCH / f"{name}.json").read_text())


def _met(ok: bool) -> str:
    return "**met**" if ok else "**not met**"


def _made(record: dict) -> str:
    """Where the row's numbers come from: the record, its command, its commit and date."""
    commit = record.get("commit")
    code = f", commit {commit[:7]}{'' if record.get('clean', True) else ' + changes'}" if commit else ""
    return f"`{record['command']}` ({record['utc'][:10]}{code})"


def startup() -> str:
    r = _load("startup")
    med = r["median_seconds"]
    answers = {k: v for k, v in med.items() if k.split("_")[0] in {"generate", "eval", "sweep"}
               and "tiny" not in k}
    slowest = max(answers, key=answers.get)
    tiny, tiny6 = med["generate_tiny_workers1"], med["generate_tiny6_workers1"]
    preset = PRESETS["tiny"]
    limit = TARGETS["tiny_generate_s"]
    return (f"| start-up: `--help` and a refused argument of every command ({len(answers)} cases), a tiny "
            f"generation, in fresh processes; {_made(r)} | slowest answer {answers[slowest]:.2f} s (`{slowest}`, "
            f"×{answers[slowest] / med['bare_python']:.1f} a bare interpreter's {med['bare_python']:.3f} s): "
            f"target ≤ {TARGETS['answer_s']:g} s {_met(answers[slowest] <= TARGETS['answer_s'])}. A tiny generation "
            f"with `--workers 1`, target ≤ {limit:g} s: one episode of 6 frames ({r['tiny6_args']}) {tiny6:.2f} s "
            f"{_met(tiny6 <= limit)}; the whole `tiny` preset ({preset['episodes']} × {preset['frames_per_episode']} "
            f"frames) {tiny:.2f} s {_met(tiny <= limit)}, with `--workers 2` {med['generate_tiny_workers2']:.2f} s. "
            f"A render worker's imports {med['worker_imports']:.2f} s |")


def sweep_plan() -> str:
    r = _load("sweep_plan")
    cli = r["cli_path"]["total_s"]
    return (f"| sweep planning: {r['points']:,} points × {r['seeds']} seeds ({r['datasets']:,} datasets), the CLI's "
            f"path to its first task; {_made(r)} | {cli:.1f} s (`plan_sweep` {r['plan_sweep_s']:.1f} s, frames to "
            f"render {r['frames_to_render_s']:.2f} s), ×{r['cli_plan_over_configs_time']:.2f} building the "
            f"{r['datasets']:,} configs once: target ≤ {TARGETS['plan_10k_s']:g} s {_met(cli <= TARGETS['plan_10k_s'])}; "
            f"`bodyx-sweep --plan-only` as a subprocess {r['plan_only_subprocess_s']:.1f} s |")


def generate_overhead() -> str:
    r = _load("generate_overhead")
    med = r["median_generator_over_bare_time"]
    cheap = med[CHEAP_CODEC]
    per_codec = ", ".join(
        f"{codec} ×{med[codec]:.2f} (rounds {', '.join(f'{x:.2f}' for x in r['generator_over_bare_time'][codec])}; "
        f"{r['bytes_per_frame'][codec] / 1e3:.0f} kB/frame)" for codec in med)
    return (f"| generator: the whole generator against bare PyBullet rendering of the same {r['frames']} stereo "
            f"frames ({r['width']}×{r['height']}, {r['renderer']}), {r['repeats']} alternated rounds per "
            f"`--image-codec`; {_made(r)} | generator / bare rendering time, median: {per_codec}. Target with "
            f"{CHEAP_CODEC} ≤ {TARGETS['generator_over_bare']:.2f}: {_met(cheap <= TARGETS['generator_over_bare'])} |")


def eval_throughput() -> list[str]:
    r = _load("eval_throughput")
    parts = []
    for codec, t in r["throughput"].items():
        over = r["codecs_over_png"][codec]
        parts.append(f"{codec}: pass {max(t['pass_fps']):.0f} frames/s, decoding alone {max(t['decode_fps']):.0f}, "
                     f"pass / decode time ×{t['pass_over_decode_time']:.2f}, pass time over PNG's "
                     f"×{over['pass_time_over_png']:.2f}, {t['bytes_per_frame'] / 1e3:.0f} kB/frame "
                     f"(×{over['bytes_per_frame_over_png']:.2f} PNG's)")
    cheap = max(r["throughput"][CHEAP_CODEC]["pass_fps"])
    mem = r["memory"]
    return [
        (f"| centre pass: the cell-table pass against decoding the same images alone, "
         f"{r['throughput']['png']['frames']} frames of a `paper` dataset generated per image codec, best of "
         f"{len(r['throughput']['png']['pass_fps'])} alternated runs; {_made(r)} | {'; '.join(parts)}. Target with "
         f"{CHEAP_CODEC} ≥ {TARGETS['centre_pass_fps']:.0f} frames/s: {_met(cheap >= TARGETS['centre_pass_fps'])} |"),
        (f"| same, peak memory for a dataset and one twice as long (PNG, each in a fresh process) | "
         f"{mem['dataset']['frames']} → {mem['twice_as_long']['frames']} frames: peak RSS "
         f"×{mem['peak_rss_growth_2x']:.2f}, live Arrow ×{mem['arrow_peak_growth_2x']:.2f}, Python/numpy heap "
         f"×{mem['python_peak_growth_2x']:.2f}: target < {TARGETS['memory_2x']:g} "
         f"{_met(mem['peak_rss_growth_2x'] < TARGETS['memory_2x'])} |"),
    ]


def sweep_overhead() -> str:
    r = _load("sweep_overhead")
    rounds = r["rounds"]
    first = rounds[0]
    if "median_ratio_dask_fed_ideal_without_startup" not in r:
        return (f"| sweep overhead; {_made(r)} | recorded by an earlier script that left the cluster's start-up "
                f"out: rerun `python benchmarks/sweep_overhead.py` |")
    fed = r["median_ratio_dask_fed_ideal"]
    cores = statistics.median(x["cores_per_task"] for x in rounds)
    each = ", ".join(f"{x['ratio_dask_fed_ideal']:.2f}" for x in rounds)
    # the cluster's start and close, as a share of the fed ideal (dask wall / its ratio)
    fixed = statistics.median((x["cluster_start_s"] + x["cluster_close_s"]) * x["ratio_dask_fed_ideal"] / x["dask_wall_s"]
                              for x in rounds)
    return (f"| sweep overhead: a sweep of {first['generate_tasks']} datasets ({first['tasks']} tasks: "
            f"{first['generate_tasks']} generate, {first['table_tasks']} table, {first['score_tasks']} score) through "
            f"a `LocalCluster` of {r['workers']} workers, its start-up included, against the same tasks called "
            f"serially, fresh stores, {len(rounds)} rounds; {_made(r)} | a serial task keeps {cores:.2f} cores busy, "
            f"so the CPU feeds min({r['workers']}, {r['nproc']} / {cores:.2f}) workers; Dask wall over that fed ideal "
            f"×{fed:.2f} (rounds {each}; "
            f"×{r['median_ratio_dask_fed_ideal_without_startup']:.2f} without the start-up; the cluster's start and "
            f"close alone are {fixed:.2f} of the fed ideal): target ≤ "
            f"{TARGETS['sweep_fed_ideal']:.2f} {_met(fed <= TARGETS['sweep_fed_ideal'])}. Against perfect "
            f"scaling (serial sum / workers) ×{r['median_ratio_dask_over_serial_per_worker']:.2f} (a speed-up of "
            f"×{r['median_speedup_over_serial']:.2f} over serial); the cluster's start "
            f"{r['median_cluster_start_s']:.1f} s; the scheduler's own cost {r['startup']['noop_task_ms']:.2f} ms a "
            f"no-op task |")


def dense_throughput() -> list[str]:
    r = _load("dense_throughput")
    t = r["throughput"]
    default = r["dense_matcher"]
    per = ", ".join(f"`{m}` ×{x['dense_over_centre_time']:.2f} (its whole-image match {x['match_ms_per_frame']:.1f} "
                    f"ms/frame)" for m, x in t.items())
    n, n2 = r["memory"]["N"], r["memory"]["2N"]
    return [
        (f"| dense pass: every 8 × 8 patch against the centre-only pass (full-resolution SGBM) on the same "
         f"{r['frames']} {r['codec'].upper()} frames of `{r['dataset']}`, best of 2 alternated runs per dense "
         f"matcher; {_made(r)} | dense / centre time: {per}. Target with the default `{default}` ≤ "
         f"{TARGETS['dense_over_centre']:g}: {_met(t[default]['dense_over_centre_time'] <= TARGETS['dense_over_centre'])} |"),
        (f"| same, peak memory of the dense pass, {n['frames']} → {n2['frames']} frames, each in a fresh process | "
         f"peak RSS ×{r['peak_rss_growth_2x']:.2f}, Python/numpy peak ×{r['python_peak_growth_2x']:.2f} (posture "
         f"cells {n['cells']} → {n2['cells']}): target < {TARGETS['memory_2x']:g} "
         f"{_met(r['peak_rss_growth_2x'] < TARGETS['memory_2x'])} |"),
    ]


def mixture_restarts() -> str:
    r = _load("mixture_restarts")
    return (f"| mixture restarts: the guarded mixture's {r['restarts']} EM restarts run together against "
            f"{r['restarts']} `GaussianMixture(n_init=1)` fits, {r['cells']} synthetic cells × {r['attributes']} "
            f"attributes, {r['threads']} thread, median of {r['rounds']} alternated rounds; {_made(r)} | batched / "
            f"scikit-learn time ×{r['ratio_batched_sklearn']:.3f}, the same best log-likelihood "
            f"({'equal' if r['same_best_fit'] else 'different'}: {r['batched_best_loglik']:.4f}) |")


ROWS: tuple[Callable[[], str | list[str]], ...] = (
    startup, sweep_plan, generate_overhead, eval_throughput, sweep_overhead, dense_throughput, mixture_restarts)


def speed_benchmarks(_: object = None) -> str:
    """The README's performance table, one row (or two) per record."""
    lines = ["| measured; record's command (date, commit) | result |", "|---|---|"]
    for row in ROWS:
        made = row()
        lines += made if isinstance(made, list) else [made]
    return "\n".join(lines)
