"""Sweep overhead: a small sweep through Dask against the same tasks called serially.

In one run, `--rounds` times (the median ratio is the result: two renders sharing 2 cores
make single rounds differ by several per cent), each round on fresh stores (nothing cached):
1. serial: every task of the sweep (generate, build table, score) called one after the
   other in this process, each timed; the CPU time of this process and its children
   gives how many cores one task keeps busy (a render task also runs an encoder process);
2. Dask: the same sweep through `run_dask` on a `LocalCluster` of `--workers` workers.

A CPU can feed at most min(workers, cores / cores-per-task) tasks at once, so the target
is: Dask wall time <= 1.10 x serial sum / that number. Also printed: the per-task
scheduling overhead of the cluster itself, from `--trivial` no-op tasks. The record goes to
reports/bench/sweep_overhead.json.

    python benchmarks/sweep_overhead.py [--workers 2] [--seeds 2] [--rounds 3] [--trivial 500]
"""
from __future__ import annotations

import argparse
import resource
import statistics
import tempfile
import time
from pathlib import Path

from bodyx_sweep.runner import cluster_client, plan_sweep, run_dask
from bodyx_sweep.spec import parse_spec
from bodyx_sweep.tasks import build_table, generate_dataset, score_table
from generate.run import resolve_renderer

from _record import default_out, nproc, write_record


def spec(seeds: int):
    return parse_spec({
        "preset": "tiny", "seeds": seeds,
        "set": {"robot.postures": "lattice", "robot.lattice": [4, 3]},
        "axes": {"robot.gaze_jitter_px": [0, 6]},
        "evaluate": {"attributes": ["disparity", "luminance", "chroma", "edge"], "classifiers": ["paper", "chance"],
                     "subsets": [["disparity"], ["luminance"], ["disparity", "luminance"]],
                     "failure_policy": ["zero", "exclude"], "grid_bins": [[4, 3]]},
    }, Path("benchmark.toml"))


def cpu_seconds() -> float:
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def serial(plan, out: Path) -> tuple[list[float], float, float]:
    """Each task's seconds, the wall time and the CPU seconds of the whole serial run."""
    times, datasets, tables = [], {}, {}
    cpu0, wall0 = cpu_seconds(), time.perf_counter()
    for gen, seed in plan.datasets:
        t = time.perf_counter()
        datasets[(gen, seed)] = generate_dataset(gen, seed, plan.renderer, str(plan.store))
        times.append(time.perf_counter() - t)
    for point, seed in plan.scores:
        key = (point.generator, seed, point.table_build)
        if key not in tables:
            t = time.perf_counter()
            tables[key] = build_table(datasets[(point.generator, seed)], plan.spec.settings(point), str(plan.store))
            times.append(time.perf_counter() - t)
        t = time.perf_counter()
        score_table(tables[key], plan.spec.settings(point), str(out))
        times.append(time.perf_counter() - t)
    return times, time.perf_counter() - wall0, cpu_seconds() - cpu0


def noop(i: int) -> int:
    return i


def one_round(sweep, renderer: str, workers: int, tmp: Path) -> dict:
    """Serial, then Dask, each on its own fresh store: the times of one round."""
    plan = plan_sweep(sweep, tmp / "serial-store", renderer)
    times, serial_wall, cpu = serial(plan, tmp / "serial-out")
    dask_plan = plan_sweep(sweep, tmp / "dask-store", renderer)
    t = time.perf_counter()
    with cluster_client(None, workers) as client:
        startup = time.perf_counter() - t
        t = time.perf_counter()
        run_dask(dask_plan, tmp / "dask-out", client, progress=False)
        dask_wall = time.perf_counter() - t
    cores_per_task = cpu / serial_wall
    feedable = min(workers, nproc() / cores_per_task)
    target = sum(times) / feedable
    return {"serial_task_s": times, "serial_sum_s": sum(times), "serial_wall_s": serial_wall,
            "cores_per_task": cores_per_task, "feedable_workers": feedable, "dask_wall_s": dask_wall,
            "cluster_start_s": startup, "ratio_dask_fed_ideal": dask_wall / target,
            "overhead_per_task_ms": (dask_wall - target) / len(times) * 1000,
            "tasks": len(times), "generate_tasks": len(plan.datasets), "table_tasks": len(plan.tables),
            "score_tasks": len(plan.scores)}


def scheduler_overhead(workers: int, n: int) -> float:
    """Seconds per no-op task: the cluster's own cost per task."""
    with cluster_client(None, workers) as client:
        t = time.perf_counter()
        client.gather(client.map(noop, range(n), pure=False))
        return (time.perf_counter() - t) / n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=3, help="serial + Dask rounds; the median ratio is the result")
    ap.add_argument("--trivial", type=int, default=500, help="no-op tasks to time the scheduler's own overhead")
    ap.add_argument("--out", type=Path, default=default_out(__file__))
    args = ap.parse_args()
    sweep = spec(args.seeds)
    renderer = resolve_renderer("auto")
    rounds = []
    for i in range(args.rounds):
        with tempfile.TemporaryDirectory() as tmp:
            r = one_round(sweep, renderer, args.workers, Path(tmp))
        rounds.append(r)
        print(f"round {i}: {r['tasks']} tasks ({r['generate_tasks']} generate, {r['table_tasks']} table, "
              f"{r['score_tasks']} score); serial sum {r['serial_sum_s']:.1f} s, {r['cores_per_task']:.2f} cores "
              f"busy per task, so the CPU feeds min({args.workers}, {nproc()} / {r['cores_per_task']:.2f}) = "
              f"{r['feedable_workers']:.2f} workers; Dask wall {r['dask_wall_s']:.1f} s (cluster start "
              f"{r['cluster_start_s']:.1f} s, not counted); ratio {r['ratio_dask_fed_ideal']:.3f}, "
              f"{r['overhead_per_task_ms']:.0f} ms per task over the fed ideal")
    ratio = statistics.median(r["ratio_dask_fed_ideal"] for r in rounds)
    per_trivial = scheduler_overhead(args.workers, args.trivial)
    print(f"median ratio: dask wall / (serial sum / fed workers) = {ratio:.3f} (target <= 1.10); "
          f"scheduler alone {per_trivial * 1000:.2f} ms per no-op task ({args.trivial} tasks)")
    write_record(args.out, {
        "workers": args.workers, "seeds": args.seeds, "trivial": args.trivial, "renderer": renderer,
        "rounds": rounds, "median_ratio_dask_fed_ideal": ratio, "noop_task_ms": per_trivial * 1000,
    })

if __name__ == "__main__":
    main()
