"""Dense pass vs centre-only pass on the same frames, and the dense pass's peak memory.

    python benchmarks/dense_throughput.py                         # datasets/paper-seed0, 600 frames
    python benchmarks/dense_throughput.py --dataset DIR --frames 1000

1. Throughput, in one process on the same first N frames of one dataset (so both passes
   decode the same images with the same codec, named in the record): the centre-only
   cell-table pass (`build_cell_table`, the paper's four attributes at the centre region,
   with the ablation's default matcher, full-resolution SGBM) against the dense pass
   (`build_dense_table`: the same attributes on every 8x8 patch, one stereo match of the
   whole image per frame) with each matcher `bodyx-eval dense` offers: its default
   (bodyx_eval.dense.evaluate.DENSE_MATCHER), full-resolution SGBM and BM. Alternated
   twice, the best of each kept (the machine is shared). `dense_over_centre_time` (above
   1 = the dense pass is slower); target: <= 3 with the dense default. The whole-image
   match alone (decoded images, per frame) is timed too: it is the part of the dense pass
   the centre pass, matching a small region, does not pay. Both passes run with freed
   memory kept for reuse (bodyx_eval.dense.heap, which the dense pass sets for its process),
   so the centre pass gets the same allocator.
2. Memory: the dense pass (default matcher) on the first N and the first 2N frames, each in
   a fresh process: peak resident memory (sampled every 2 ms) and the Python/numpy heap
   peak (tracemalloc, a separate run). The pass streams: memory grows with posture cells x
   patches, not frames. Target: < 1.2x for twice the frames.

Prints a summary and writes it to reports/bench/dense_throughput.json.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bodyx_eval.attributes import CentreRegion, get_attribute  # noqa: E402
from bodyx_eval.cells import build_cell_table  # noqa: E402
from bodyx_eval.dataset import Dataset  # noqa: E402
from bodyx_eval.dense.evaluate import DENSE_MATCHER  # noqa: E402
from bodyx_eval.dense.heap import keep_freed_memory  # noqa: E402
from bodyx_eval.dense.table import DenseTable, build_dense_table  # noqa: E402
from bodyx_eval.table_settings import CellTableSettings, DenseTableSettings  # noqa: E402
from _record import default_out, relative, write_record  # noqa: E402

PAPER = ["disparity", "luminance", "chroma", "edge"]
CENTRE_MATCHER = "sgbm"   # the disparity attribute's default: the ablation's centre pass
MATCHERS = tuple(dict.fromkeys((DENSE_MATCHER, "sgbm", "bm")))   # the dense pass's, its default first
# the builder and its kind of settings: each pass on the paper's four, every cell kept
PASSES = {"centre": (build_cell_table, CellTableSettings), "dense": (build_dense_table, DenseTableSettings)}


def timed(kind: str, ds: Dataset, frames: int, matcher: str = "sgbm") -> float:
    build, settings = PASSES[kind]
    start = time.perf_counter()
    build(ds, settings(PAPER, {"disparity": {"matcher": matcher}}, max_frames=frames, min_visits=1),
          progress=False)
    return time.perf_counter() - start


def dense_pass(ds: Dataset, frames: int) -> DenseTable:
    return build_dense_table(ds, DenseTableSettings(PAPER, {"disparity": {"matcher": DENSE_MATCHER}},
                                                    max_frames=frames, min_visits=1), progress=False)


def stereo_alone(ds: Dataset, frames: int, matcher: str = "sgbm") -> float:
    """Seconds per frame of the whole-image match alone (images decoded beforehand)."""
    matcher = get_attribute("disparity", matcher=matcher)
    width, height = int(ds.cameras["width"]), int(ds.cameras["height"])
    matcher.prepare(ds.cameras, CentreRegion.centred(width, height, 8))
    decoded = list(ds.iter_frames(["left_rgb", "right_rgb"], max_frames=min(frames, 200)))
    start = time.perf_counter()
    for frame in decoded:
        matcher.disparity_image(frame)
    return (time.perf_counter() - start) / len(decoded)


def memory_child(path: str, frames: int, trace: bool) -> None:
    """One dense pass in this fresh process; its memory figures (bytes) as JSON."""
    import psutil

    ds = Dataset.open(path, verify_checksums=False)
    if trace:
        import tracemalloc

        dense_pass(ds, 8)   # first-use imports
        tracemalloc.start()
        table = dense_pass(ds, frames)
        print(json.dumps({"python_peak": tracemalloc.get_traced_memory()[1], "frames": table.n_frames}))
        return
    proc = psutil.Process()
    baseline = proc.memory_info().rss
    peak = baseline
    done = threading.Event()

    def sample() -> None:
        nonlocal peak
        while not done.is_set():
            peak = max(peak, proc.memory_info().rss)
            time.sleep(0.002)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    table = dense_pass(ds, frames)
    done.set()
    sampler.join()
    print(json.dumps({"baseline": baseline, "peak": max(peak, proc.memory_info().rss), "frames": table.n_frames,
                      "cells": table.n_cells, "keys": table.q}))


def measure_memory(path: Path, frames: int, trace: bool = False) -> dict:
    cmd = [sys.executable, __file__, "--memory-child", str(path), "--frames", str(frames)]
    out = subprocess.run(cmd + (["--trace"] if trace else []), check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", type=Path, default=ROOT / "datasets" / "paper-seed0")
    parser.add_argument("--frames", type=int, default=600)
    parser.add_argument("--out", type=Path, default=default_out(__file__))
    parser.add_argument("--memory-child", help=argparse.SUPPRESS)
    parser.add_argument("--trace", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.memory_child:
        memory_child(args.memory_child, args.frames, args.trace)
        return
    ds = Dataset.open(args.dataset, verify_checksums=False)
    frames = min(args.frames, ds.n_frames)
    if 2 * frames > ds.n_frames:
        raise SystemExit(f"{args.dataset}: {ds.n_frames} frames; the memory part needs 2 x {frames}")
    codec = str(ds.manifest.get("image_codec", "png"))   # absent = PNG (bodyx.contract)
    print(f"dense vs centre pass on {args.dataset} ({ds.cameras['width']}x{ds.cameras['height']}, {frames} frames, "
          f"{codec} images)")
    # The dense pass keeps freed memory for its next temporaries (bodyx_eval.dense.heap), which
    # would speed up a centre pass run after it in this process: set for both from the start.
    heap_kept = keep_freed_memory()
    timed("centre", ds, 16)   # warm the file cache and first-use imports
    centre: list[float] = []
    dense: dict[str, list[float]] = {m: [] for m in MATCHERS}
    for _ in range(2):
        centre.append(timed("centre", ds, frames, CENTRE_MATCHER))
        for matcher in MATCHERS:
            dense[matcher].append(timed("dense", ds, frames, matcher))
    print(f"  centre-only pass ({CENTRE_MATCHER}): {frames / min(centre):6.1f} frames/s "
          f"(runs {', '.join(f'{x:.1f}' for x in centre)} s)")
    throughput = {}
    for matcher in MATCHERS:
        match = min(stereo_alone(ds, frames, matcher) for _ in range(2))
        ratio = min(dense[matcher]) / min(centre)
        throughput[matcher] = {"dense_s": dense[matcher], "dense_over_centre_time": ratio,
                               "match_ms_per_frame": 1000 * match,
                               "match_over_centre_time": match * frames / min(centre)}
        print(f"  dense pass, {matcher:9s}: {frames / min(dense[matcher]):6.1f} frames/s "
              f"(runs {', '.join(f'{x:.1f}' for x in dense[matcher])} s); dense / centre {ratio:.2f}"
              f"{' (target <= 3)' if matcher == DENSE_MATCHER else ''}; the whole-image match alone "
              f"{1000 * match:.1f} ms/frame = {match * frames / min(centre):.2f} x the centre pass")
    mib = 2.0**20
    memory = {}
    for label, n in (("N", frames), ("2N", 2 * frames)):
        r = measure_memory(args.dataset, n)
        r.update(measure_memory(args.dataset, n, trace=True))
        memory[label] = r
        print(f"  {n:5d} frames, {r['cells']} cells, {r['keys']} keys: peak RSS {r['peak'] / mib:7.1f} MiB "
              f"(baseline {r['baseline'] / mib:.1f}); Python/numpy peak {r['python_peak'] / mib:7.1f} MiB")
    growth = memory["2N"]["peak"] / memory["N"]["peak"]
    live = memory["2N"]["python_peak"] / memory["N"]["python_peak"]
    print(f"  frames x2 -> peak RSS x{growth:.3f}, Python/numpy peak x{live:.3f} (target < 1.2)")
    write_record(args.out, {
        "dataset": relative(args.dataset), "frames": frames, "codec": codec, "freed_memory_kept": heap_kept,
        "centre_matcher": CENTRE_MATCHER,
        "centre_s": centre, "dense_matcher": DENSE_MATCHER, "throughput": throughput,
        "dense_over_centre_time": throughput[DENSE_MATCHER]["dense_over_centre_time"], "memory": memory,
        "peak_rss_growth_2x": growth, "python_peak_growth_2x": live})


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    main()
