"""Sweep overhead: a small sweep through Dask against the same tasks called serially.

In one run, `--rounds` times (the median ratio is the result: two renders sharing 2 cores
make single rounds differ by several per cent), each round on fresh stores (nothing cached):
1. serial: every task of the sweep (generate, build table, score) called one after the
   other in this process, each timed; the CPU time of this process and its children
   gives how many cores one task keeps busy (a render task also runs an encoder process);
2. Dask: the same sweep as `bodyx-sweep` runs it, cluster start-up included: a
   `LocalCluster` of `--workers` workers started, `run_dask`, the cluster closed.

A CPU can feed at most min(workers, cores / cores-per-task) tasks at once, so the target
is: Dask wall time (start-up included) <= 1.10 x serial sum / that number
(`ratio_dask_fed_ideal`). Beside it, the plain speed-up against serial over the workers
(`ratio_dask_over_serial_per_worker` = Dask wall / (serial sum / workers), above 1 slower
than perfect scaling), and what start-up costs: the cluster's start and close, and each
worker's first import of the task modules (`startup` in the record, timed on a cluster of
its own). Also the per-task scheduling overhead of the cluster itself, from `--trivial`
no-op tasks. The record goes to reports/bench/sweep_overhead.json.

    python benchmarks/sweep_overhead.py [--workers 2] [--seeds 4] [--rounds 3] [--trivial 500]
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
    t0 = time.perf_counter()
    with cluster_client(None, workers) as client:
        started = time.perf_counter()
        run_dask(dask_plan, tmp / "dask-out", client, progress=False)
        ran = time.perf_counter()
    dask_wall = time.perf_counter() - t0
    cores_per_task = cpu / serial_wall
    feedable = min(workers, nproc() / cores_per_task)
    target = sum(times) / feedable
    return {"serial_task_s": times, "serial_sum_s": sum(times), "serial_wall_s": serial_wall,
            "cores_per_task": cores_per_task, "feedable_workers": feedable,
            "cluster_start_s": started - t0, "dask_run_s": ran - started, "cluster_close_s": t0 + dask_wall - ran,
            "dask_wall_s": dask_wall, "ratio_dask_fed_ideal": dask_wall / target,
            "ratio_dask_fed_ideal_without_startup": (ran - started) / target,
            "ratio_dask_over_serial_per_worker": dask_wall / (sum(times) / workers),
            "speedup_over_serial": sum(times) / dask_wall,
            "overhead_per_task_ms": (dask_wall - target) / len(times) * 1000,
            "tasks": len(times), "generate_tasks": len(plan.datasets), "table_tasks": len(plan.tables),
            "score_tasks": len(plan.scores)}


def import_tasks() -> float:
    """On a worker: seconds to import what the sweep's tasks need (the first task pays it)."""
    t = time.perf_counter()
    import bodyx_sweep.tasks  # noqa: F401
    import generate.episode  # noqa: F401
    return time.perf_counter() - t


def startup(workers: int, n: int) -> dict:
    """On a cluster of its own: its start, each worker's first import of the task modules,
    the scheduler's cost per no-op task, its close."""
    t0 = time.perf_counter()
    with cluster_client(None, workers) as client:
        started = time.perf_counter()
        imports = list(client.run(import_tasks).values())
        imported = time.perf_counter()
        client.gather(client.map(noop, range(n), pure=False))
        mapped = time.perf_counter()
    closed = time.perf_counter()
    return {"cluster_start_s": started - t0, "worker_import_s": imports, "import_wall_s": imported - started,
            "noop_task_ms": (mapped - imported) / n * 1000, "cluster_close_s": closed - mapped}


MEDIANS = ("ratio_dask_fed_ideal", "ratio_dask_fed_ideal_without_startup", "ratio_dask_over_serial_per_worker",
           "speedup_over_serial", "cluster_start_s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seeds", type=int, default=4, help="seeds per point (2 points: 2 x seeds datasets)")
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
              f"{r['cluster_start_s']:.1f} s, run {r['dask_run_s']:.1f} s, close {r['cluster_close_s']:.1f} s); "
              f"over the fed ideal {r['ratio_dask_fed_ideal']:.3f} ({r['ratio_dask_fed_ideal_without_startup']:.3f} "
              f"without start-up), over serial / {args.workers} workers {r['ratio_dask_over_serial_per_worker']:.3f} "
              f"(speed-up {r['speedup_over_serial']:.2f}x)", flush=True)
    median = {k: statistics.median(r[k] for r in rounds) for k in MEDIANS}
    start = startup(args.workers, args.trivial)
    print(f"median: Dask wall (start-up included) / fed ideal = {median['ratio_dask_fed_ideal']:.3f} (target <= 1.10; "
          f"{median['ratio_dask_fed_ideal_without_startup']:.3f} without start-up); / (serial sum / workers) = "
          f"{median['ratio_dask_over_serial_per_worker']:.3f}, speed-up {median['speedup_over_serial']:.2f}x. "
          f"Start-up alone: cluster {start['cluster_start_s']:.2f} s, each worker's first import of the task "
          f"modules {', '.join(f'{s:.2f}' for s in start['worker_import_s'])} s, close {start['cluster_close_s']:.2f} s; "
          f"scheduler {start['noop_task_ms']:.2f} ms per no-op task ({args.trivial} tasks)")
    write_record(args.out, {
        "workers": args.workers, "seeds": args.seeds, "trivial": args.trivial, "renderer": renderer,
        "rounds": rounds, **{f"median_{k}": v for k, v in median.items()}, "startup": start,
    })


if __name__ == "__main__":
    main()
