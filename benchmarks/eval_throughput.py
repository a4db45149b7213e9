"""Evaluator throughput per image codec, and memory: attribute extraction vs decoding alone, and peak memory vs length.

    python benchmarks/eval_throughput.py                       # generates small paper-like datasets
    python benchmarks/eval_throughput.py --dataset datasets/_dev-paper --frames 1000

1. Throughput, in one process on the same frames, once per image codec (the same config
   and seed generated with each `--image-codec`): frames/s of decoding the images the
   pass needs (left_rgb, right_rgb, left_mask) alone, against frames/s of the whole
   cell-table pass (the same decoding + every attribute + Welford + truth + mean patch),
   as the time ratio `pass_over_decode_time` (above 1: the pass is slower than decoding
   alone); each codec's pass and decode time over PNG's, measured in the same run
   (`pass_time_over_png`, above 1: slower than PNG), and its shard bytes per frame, per
   image column and over PNG's; plus the cost of each attribute alone on decoded frames.
2. Memory: the same pass on a dataset and on one twice as long (generated with
   `bodyx-generate`, same config and seed, twice the episodes), each in a fresh
   process: peak resident memory (sampled every 2 ms; target: < 1.2x for twice the
   frames), and the live memory behind it (Arrow allocations, Python/numpy heap).
   The pass streams, so all of these should stay near 1x.

Prints a summary and writes it to reports/bench/eval_throughput.json.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import pyarrow.parquet as pq  # noqa: E402

from bodyx.contract import IMAGE_CODECS, IMAGE_COLUMNS, PNG_CODEC  # noqa: E402
from bodyx_eval.attributes import ATTRIBUTES, CentreRegion, get_attribute  # noqa: E402
from bodyx_eval.cells import build_cell_table  # noqa: E402
from bodyx_eval.dataset import Dataset  # noqa: E402
from bodyx_eval.table_settings import CellTableSettings  # noqa: E402
from _record import default_out, relative, write_record  # noqa: E402

PASS_COLUMNS = ["left_rgb", "right_rgb", "left_mask"]
PAPER = ["disparity", "luminance", "chroma", "edge"]


def decode_fps(ds: Dataset, frames: int) -> float:
    start = time.perf_counter()
    n = sum(1 for _ in ds.iter_frames(PASS_COLUMNS, max_frames=frames))
    return n / (time.perf_counter() - start)


def pass_fps(ds: Dataset, attributes: list[str], frames: int) -> float:
    start = time.perf_counter()
    table = build_cell_table(ds, CellTableSettings(attributes, max_frames=frames, min_visits=1), progress=False)
    return table.n_frames / (time.perf_counter() - start)


def attribute_ms(ds: Dataset, frames: int = 50) -> dict[str, float]:
    cameras = ds.cameras
    region = CentreRegion.centred(int(cameras["width"]), int(cameras["height"]), 8)
    decoded = list(ds.iter_frames(PASS_COLUMNS, max_frames=frames))
    out = {}
    for name in sorted(ATTRIBUTES):
        attr = get_attribute(name)
        attr.prepare(cameras, region)
        runs = []
        for _ in range(3):  # best of three: the machine is shared
            start = time.perf_counter()
            for frame in decoded:
                attr.evaluate(frame, region)
            runs.append(1000 * (time.perf_counter() - start) / len(decoded))
        out[name] = min(runs)
    return out


def shard_bytes(path: Path) -> dict:
    """Bytes per frame of a dataset's Parquet shards: in all, and per image column (its
    column chunks' stored size)."""
    manifest = json.loads((path / "manifest.json").read_text())
    shards = [s for s in manifest["shards"] if s["format"] == "parquet"]
    rows = sum(s["rows"] for s in shards)
    per_column = dict.fromkeys(IMAGE_COLUMNS, 0)
    for s in shards:
        meta = pq.ParquetFile(path / s["path"]).metadata
        for g in range(meta.num_row_groups):
            group = meta.row_group(g)
            for c in range(group.num_columns):
                name = group.column(c).path_in_schema
                if name in per_column:
                    per_column[name] += group.column(c).total_compressed_size
    return {"bytes_per_frame": sum(s["bytes"] for s in shards) / rows,
            "image_column_bytes_per_frame": {k: v / rows for k, v in per_column.items()}}


def throughput(paths: list[Path], attributes: list[str], frames: int) -> dict[str, dict]:
    """Per codec (one dataset each): the measurements below, alternated across the datasets
    and between decode and pass, twice, keeping each one's best: the machine is shared, and
    a codec measured after another would otherwise meet other load."""
    sets = {}
    for path in paths:
        ds = Dataset.open(path, verify_checksums=False)
        sets[ds.manifest.get("image_codec", PNG_CODEC)] = (path, ds)
        frames = min(frames, ds.n_frames)
        decode_fps(ds, min(frames, 20))  # warm the file cache and first-use imports
    runs = {codec: ([], []) for codec in sets}
    for _ in range(2):
        for codec, (_, ds) in sets.items():
            runs[codec][0].append(decode_fps(ds, frames))
            runs[codec][1].append(pass_fps(ds, attributes, frames))
    return {codec: report(path, ds, codec, attributes, frames, *runs[codec]) for codec, (path, ds) in sets.items()}


def report(path: Path, ds: Dataset, codec: str, attributes: list[str], frames: int, dec: list[float],
           ext: list[float]) -> dict:
    w, h = ds.cameras["width"], ds.cameras["height"]
    print(f"throughput on {path} ({w}x{h}, image codec {codec}, {frames} frames, attributes: {', '.join(attributes)})")
    d, e = max(dec), max(ext)
    print(f"  decode only ({'+'.join(PASS_COLUMNS)}): {d:8.1f} frames/s   (runs: {', '.join(f'{x:.1f}' for x in dec)})")
    print(f"  cell-table pass (decode + attributes): {e:8.1f} frames/s   (runs: {', '.join(f'{x:.1f}' for x in ext)})")
    print(
        f"  pass time / decode time: {d / e:.2f}  (the attributes cost {1 / e * 1000 - 1 / d * 1000:.2f} ms/frame on top of decoding)"
    )
    size = shard_bytes(path)
    print(f"  shard bytes per frame: {size['bytes_per_frame']:.0f} ("
          + ", ".join(f"{k} {v:.0f}" for k, v in size["image_column_bytes_per_frame"].items()) + ")")
    print("  each attribute alone on decoded frames, ms/frame:")
    per_attribute = attribute_ms(ds)
    for name, ms in per_attribute.items():
        print(f"    {name:18s} {ms:7.3f}")
    return {"dataset": relative(path), "image_codec": codec, "frames": frames, "decode_fps": dec, "pass_fps": ext,
            "pass_over_decode_time": d / e, "attributes_ms_per_frame_over_decode": 1000 / e - 1000 / d,
            **size, "attribute_ms_per_frame": per_attribute}


def against_png(per_codec: dict[str, dict]) -> dict[str, dict]:
    """Each codec's best pass and decode time per frame, and its bytes per frame, over
    PNG's from the same run (above 1: slower, or bigger, than PNG)."""
    png = per_codec[PNG_CODEC]
    out = {}
    for codec, r in per_codec.items():
        out[codec] = {"pass_time_over_png": max(png["pass_fps"]) / max(r["pass_fps"]),
                      "decode_time_over_png": max(png["decode_fps"]) / max(r["decode_fps"]),
                      "bytes_per_frame_over_png": r["bytes_per_frame"] / png["bytes_per_frame"]}
        print(f"  {codec:9s} pass {max(r['pass_fps']):7.1f} frames/s, decode {max(r['decode_fps']):7.1f} frames/s, "
              f"{r['bytes_per_frame'] / 1e3:6.1f} kB/frame; over PNG: pass time x{out[codec]['pass_time_over_png']:.2f}, "
              f"decode time x{out[codec]['decode_time_over_png']:.2f}, bytes x{out[codec]['bytes_per_frame_over_png']:.2f}")
    return out


# ------------------------------------------------------------------------------ memory
def memory_child(path: str, attributes: list[str], trace: bool) -> None:
    """Run one pass in this fresh process and print its memory figures (bytes) as JSON.

    Resident memory (RSS, sampled every 2 ms) includes whatever the allocators keep
    after freeing; the live figures are what the pass actually holds: Arrow's
    allocations (sampled) and, with `trace`, the Python/numpy heap peak (tracemalloc,
    a separate run because tracing slows the pass).
    """
    import psutil
    import pyarrow as pa

    proc = psutil.Process()
    ds = Dataset.open(path, verify_checksums=False)
    if trace:
        import tracemalloc

        build_cell_table(ds, CellTableSettings(attributes, max_frames=8, min_visits=1), progress=False)  # imports
        tracemalloc.start()
        table = build_cell_table(ds, CellTableSettings(attributes, min_visits=1), progress=False)
        print(json.dumps({"python_peak": tracemalloc.get_traced_memory()[1], "frames": table.n_frames}))
        return
    baseline = proc.memory_info().rss
    peak, arrow = baseline, 0
    done = threading.Event()

    def sample() -> None:
        nonlocal peak, arrow
        while not done.is_set():
            peak = max(peak, proc.memory_info().rss)
            arrow = max(arrow, pa.total_allocated_bytes())
            time.sleep(0.002)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    table = build_cell_table(ds, CellTableSettings(attributes, min_visits=1), progress=False)
    done.set()
    sampler.join()
    peak = max(peak, proc.memory_info().rss)
    print(
        json.dumps(
            {"baseline": baseline, "peak": peak, "arrow_peak": arrow, "frames": table.n_frames, "cells": table.q}
        )
    )


def measure_memory(path: Path, attributes: list[str], trace: bool = False) -> dict:
    cmd = [sys.executable, __file__, "--memory-child", str(path), "--attributes", *attributes]
    if trace:
        cmd.append("--trace")
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def generate(out: Path, preset: str, episodes: int, frames_per_episode: int, seed: int,
             image_codec: str = PNG_CODEC) -> Path:
    cmd = [
        sys.executable, "-m", "generate.cli", "--quiet", "--preset", preset, "--seed", str(seed),
        "--episodes", str(episodes), "--frames-per-episode", str(frames_per_episode),
        "--out", str(out), "--resume", "--workers", "2", "--image-codec", image_codec,
    ]  # fmt: skip
    print(f"  generating {out.name}: {preset}, {episodes} x {frames_per_episode} frames, {image_codec}", flush=True)
    subprocess.run(cmd, check=True, cwd=ROOT)
    return out


def memory(short: Path, long: Path, attributes: list[str]) -> dict:
    print(f"peak memory of the cell-table pass (attributes: {', '.join(attributes)})")
    results = {}
    mib = 2.0**20
    for label, path in (("dataset", short), ("twice as long", long)):
        r = measure_memory(path, attributes)
        r.update(measure_memory(path, attributes, trace=True))
        r["growth"] = r["peak"] - r["baseline"]
        results[label] = r
        print(
            f"  {label:14s} {r['frames']:6d} frames, {r['cells']:4d} cells: RSS baseline {r['baseline'] / mib:6.1f} MiB, "
            f"peak {r['peak'] / mib:6.1f} MiB (+{r['growth'] / mib:5.1f}); live: Arrow {r['arrow_peak'] / mib:5.1f} MiB, "
            f"Python/numpy {r['python_peak'] / mib:5.1f} MiB"
        )
    a, b = results["dataset"], results["twice as long"]
    print(
        f"  frames x{b['frames'] / a['frames']:.2f} -> peak RSS x{b['peak'] / a['peak']:.3f} (target < 1.2), "
        f"RSS growth above baseline x{b['growth'] / max(a['growth'], 1):.2f}, "
        f"live Arrow x{b['arrow_peak'] / max(a['arrow_peak'], 1):.2f}, "
        f"live Python/numpy x{b['python_peak'] / max(a['python_peak'], 1):.2f}"
    )
    return {"datasets": [relative(short), relative(long)], "dataset": a, "twice_as_long": b,
            "frames_ratio": b["frames"] / a["frames"], "peak_rss_growth_2x": b["peak"] / a["peak"],
            "rss_above_baseline_growth_2x": b["growth"] / max(a["growth"], 1),
            "arrow_peak_growth_2x": b["arrow_peak"] / max(a["arrow_peak"], 1),
            "python_peak_growth_2x": b["python_peak"] / max(a["python_peak"], 1)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--dataset", type=Path, nargs="+",
        help="datasets for the throughput part, one per codec, PNG's among them (default: the longer generated "
             "one, once per codec)"
    )
    parser.add_argument("--frames", type=int, default=600, help="frames for the throughput part")
    parser.add_argument("--attributes", nargs="+", default=PAPER)
    parser.add_argument("--short", type=Path, help="dataset for the memory part (default: generated)")
    parser.add_argument("--long", type=Path, help="a dataset twice as long as --short (default: generated)")
    parser.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "bodyx-bench")
    parser.add_argument("--preset", default="paper")
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--frames-per-episode", type=int, default=150)
    parser.add_argument("--out", type=Path, default=default_out(__file__))
    parser.add_argument("--memory-child", help=argparse.SUPPRESS)
    parser.add_argument("--trace", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.memory_child:
        memory_child(args.memory_child, args.attributes, args.trace)
        return
    short, long = args.short, args.long
    if short is None or long is None:
        args.work.mkdir(parents=True, exist_ok=True)
        base = f"{args.preset}-{args.frames_per_episode}f"
        short = generate(
            args.work / f"{base}-{args.episodes}ep", args.preset, args.episodes, args.frames_per_episode, 0
        )
        long = generate(
            args.work / f"{base}-{2 * args.episodes}ep", args.preset, 2 * args.episodes, args.frames_per_episode, 0
        )
    datasets = args.dataset
    if datasets is None:
        datasets = [long] + [
            generate(args.work / f"{long.name}-{codec}", args.preset, 2 * args.episodes, args.frames_per_episode, 0,
                     codec)
            for codec in IMAGE_CODECS if codec != PNG_CODEC
        ]
    per_codec = throughput(datasets, args.attributes, args.frames)
    if PNG_CODEC not in per_codec:
        parser.error("--dataset: expected a PNG dataset among them (the baseline of the codec ratios)")
    print("image codecs against PNG (same run, best of each):")
    write_record(args.out, {"attributes": args.attributes, "throughput": per_codec,
                            "codecs_over_png": against_png(per_codec),
                            "memory": memory(short, long, args.attributes)})


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    main()
