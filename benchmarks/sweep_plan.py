"""Sweep planning at scale: how long a 1,000-point x 10-seed sweep (10,000 datasets) takes
before its first task, with an empty store.

A synthetic spec (three generator axes of 10 values each on the tiny preset, one failure
policy, 10 seeds) is written to a temporary directory. Timed, in one run:
- baseline: building the 10,000 datasets' `GeneratorConfig`s once, each from fresh
  (`generate.config.build_config`, what the sweep asks of the generator per dataset);
- `plan_sweep` and `SweepPlan.frames_to_render` on their own (a fresh spec each);
- the CLI's planning path in the order `bodyx-sweep` and the Dask driver call it up to the
  first task: `load_spec` (which checks the whole plan), `resolve_renderer`, `plan_sweep`,
  the plan line (`frames_to_render`), `render_estimate`, the driver's rendered-state of
  every dataset and its render bar's total (`frames_to_render` again);
- `bodyx-sweep SPEC --plan-only` as a user runs it (its own process, imports included),
  when the CLI has that option.

Ratios are over the baseline, so above 1 means slower than building each config once:
`plan_over_configs_time`, `frames_over_configs_time`, `cli_plan_over_configs_time`. The
record goes to reports/bench/sweep_plan.json.

    python benchmarks/sweep_plan.py [--seeds 10] [--values 10]
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _record import ROOT, default_out, write_record
from bodyx_sweep.runner import plan_sweep, render_estimate
from bodyx_sweep.spec import load_spec
from generate.config import build_config
from generate.run import resolve_renderer


def spec_text(values: int, seeds: int) -> str:
    """`values`^3 generator points (coarse block, saturation, object count) x `seeds`."""
    blocks = [8 + 4 * i for i in range(values)]
    saturation = [round(i / max(1, values - 1), 4) for i in range(values)]
    objects = [2 + i for i in range(values)]
    return (f'preset = "tiny"\nseeds = {seeds}\n[axes]\n"texture.coarse_block_px" = {blocks}\n'
            f'"texture.saturation" = {saturation}\n"world.n_objects" = {objects}\n'
            '[evaluate]\nfailure_policy = ["zero"]\n')


def timed(fn):
    t = time.perf_counter()
    value = fn()
    return value, time.perf_counter() - t


def configs_once(spec, renderer: str) -> float:
    """Seconds to build every dataset's config once, each from fresh (the baseline)."""
    generators = list(dict.fromkeys(p.generator for p in spec.points()))
    t = time.perf_counter()
    for seed in spec.seeds:
        for gen in generators:
            build_config(gen.preset, overrides={**dict(gen.overrides), "seed": seed, "renderer": renderer,
                                                "formats": ["parquet"]})
    return time.perf_counter() - t


def cli_path(path: Path, store: Path) -> dict[str, float]:
    """The calls of `bodyx-sweep` and of the Dask driver before the first task, timed in order."""
    times = {}
    spec, times["load_spec_s"] = timed(lambda: load_spec(path))
    renderer, times["resolve_renderer_s"] = timed(lambda: resolve_renderer("auto"))
    plan, times["plan_sweep_s"] = timed(lambda: plan_sweep(spec, store, renderer))
    _, times["plan_line_s"] = timed(lambda: (sum(1 for _ in spec.points()), plan.frames_to_render()))
    _, times["render_estimate_s"] = timed(lambda: render_estimate(plan))
    _, times["driver_rendered_s"] = timed(lambda: [d for d in plan.datasets if not plan.is_rendered(*d)])
    _, times["driver_bar_total_s"] = timed(plan.frames_to_render)
    times["total_s"] = sum(times.values())
    return times


def plan_only(path: Path, store: Path, out: Path) -> float | None:
    """Wall seconds of `bodyx-sweep SPEC --plan-only` in its own process, or None when the
    CLI has no such option."""
    help_text = subprocess.run([sys.executable, "-m", "bodyx_sweep.cli", "--help"], capture_output=True,
                               text=True, cwd=ROOT).stdout
    if "--plan-only" not in help_text:
        return None
    t = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "bodyx_sweep.cli", str(path), "--out", str(out), "--datasets",
                           str(store), "--plan-only", "--quiet"], capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - t
    if proc.returncode != 0:
        raise SystemExit(f"bodyx-sweep --plan-only failed: {proc.stderr[-2000:]}")
    return wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--values", type=int, default=10, help="values per generator axis (points = values^3)")
    ap.add_argument("--out", type=Path, default=default_out(__file__))
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        path, store = tmp / "synthetic.toml", tmp / "store"
        path.write_text(spec_text(args.values, args.seeds))
        renderer = resolve_renderer("auto")
        spec = load_spec(path)
        n_datasets = sum(1 for _ in dict.fromkeys(p.generator for p in spec.points())) * len(spec.seeds)
        baseline = configs_once(spec, renderer)
        plan, plan_s = timed(lambda: plan_sweep(load_spec(path), store, renderer))
        frames, frames_s = timed(plan.frames_to_render)
        cli = cli_path(path, store)
        subprocess_s = plan_only(path, store, tmp / "out")
    print(f"{n_datasets} datasets, {len(plan.scores)} score tasks, {frames} frames; baseline (every config "
          f"built once) {baseline:.2f} s; plan_sweep {plan_s:.2f} s, frames_to_render {frames_s:.2f} s; CLI path "
          f"to the first task {cli['total_s']:.2f} s ("
          + ", ".join(f"{k[:-2]} {v:.2f}" for k, v in cli.items() if k != "total_s") + ")"
          + (f"; bodyx-sweep --plan-only {subprocess_s:.2f} s wall" if subprocess_s is not None else ""))
    write_record(args.out, {
        "points": sum(1 for _ in spec.points()), "seeds": len(spec.seeds), "datasets": n_datasets,
        "score_tasks": len(plan.scores), "frames": frames, "renderer": renderer,
        "configs_once_s": baseline, "plan_sweep_s": plan_s, "frames_to_render_s": frames_s,
        "cli_path": cli, "plan_only_subprocess_s": subprocess_s,
        "plan_over_configs_time": plan_s / baseline, "frames_over_configs_time": frames_s / baseline,
        "cli_plan_over_configs_time": cli["total_s"] / baseline,
    })


if __name__ == "__main__":
    main()
