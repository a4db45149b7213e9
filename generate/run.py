"""A generation run: check the output directory, write assets, render episodes in a
process pool (one PyBullet client per episode), keep a resume record, write the manifest.
"""
from __future__ import annotations

import json
import multiprocessing as mp
import os
import sys
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict
from pathlib import Path

from tqdm import tqdm

from generate import seeds
from generate.assets import write_assets
from generate.config import ConfigError, GeneratorConfig
from generate.episode import EpisodeResult, generate_episode
from generate.manifest import MANIFEST, PROGRESS, config_hash, header, write_json_atomic
from generate.robot import JOINT_ORDER
from generate.scene import probe_egl
from generate.writers.base import sha256_file


class OutputError(ConfigError):
    """The output directory cannot be used as asked."""


def check_output(out: Path, resume: bool) -> dict | None:
    """Refuse directories that hold something else; return the resume record if resuming."""
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out '{out}' exists and is not a directory")
    entries = set(os.listdir(out)) if out.exists() else set()
    record = None
    for name in (PROGRESS, MANIFEST):
        if name in entries:
            try:
                record = json.loads((out / name).read_text())
            except (OSError, json.JSONDecodeError) as exc:
                raise OutputError(f"'{out / name}' is unreadable ({exc}); remove it or choose another --out") from None
            break
    if entries and record is None:
        raise OutputError(f"--out '{out}' is not empty and is not a bodyx dataset; refusing to write into it")
    if record is not None and not resume:
        what = "a finished bodyx dataset" if MANIFEST in entries else "an unfinished bodyx run"
        raise OutputError(f"--out '{out}' already holds {what}; pass --resume to keep and complete it, or choose another --out")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".bodyx-write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise OutputError(f"--out '{out}' is not writable ({exc.strerror})") from None
    return record


def resolve_renderer(requested: str) -> str:
    if requested == "tiny":
        return "tiny"
    if probe_egl():
        return "egl"
    if requested == "egl":
        raise ConfigError("renderer 'egl' is not available here (PyBullet's EGL plugin failed to load); valid: auto, tiny")
    return "tiny"


def _kept_shards(out: Path, record: dict | None, cfg: GeneratorConfig) -> dict[int, dict]:
    """Episodes from an earlier run whose every shard is present with a matching checksum."""
    if not record:
        return {}
    if record.get("config_sha256") != config_hash(cfg):
        raise OutputError(f"--out '{out}' was generated with a different config; "
                          "use the same preset/options to resume, or choose another --out")
    kept: dict[int, dict] = {}
    episodes = record.get("episodes") or {}
    if not episodes and "shards" in record:  # a finished manifest
        for s in record["shards"]:
            episodes.setdefault(str(s["episode"]), {"shards": [], "frames": s["rows"], "body_at_centre": None})
            episodes[str(s["episode"])]["shards"].append(s)
        for ep, stats in (record.get("totals", {}).get("per_episode_body_at_centre") or {}).items():
            if ep in episodes:
                episodes[ep]["body_at_centre"] = stats
    for ep, info in episodes.items():
        shards = info["shards"]
        if len(shards) == len(cfg.formats) and info.get("body_at_centre") is not None and all(
                (out / s["path"]).is_file() and sha256_file(out / s["path"]) == s["sha256"] for s in shards):
            kept[int(ep)] = info
    return kept


def _worker_init() -> None:
    # Workers print nothing on stdout (the EGL plugin writes there from C).
    os.dup2(2, 1)


def _run_episode(cfg, root, episode, renderer, head, queue) -> EpisodeResult:
    return generate_episode(cfg, root, episode, renderer, head, on_frame=lambda: queue.put(1))


def generate(cfg: GeneratorConfig, out: Path, workers: int = 1, resume: bool = False,
             progress: bool = True, on_frames: Callable[[int], None] | None = None) -> dict:
    """Generate (or complete) the dataset described by `cfg` in `out`; return the manifest.
    `on_frames(n)` (optional) hears of every n frames written, for a caller's own progress
    display (a sweep's bar fed from many datasets)."""
    t0 = time.perf_counter()
    record = check_output(out, resume)
    kept = _kept_shards(out, record, cfg)
    renderer = resolve_renderer(cfg.renderer)
    if record and record.get("pybullet", {}).get("renderer") not in (None, renderer):
        raise OutputError(f"--out '{out}' was rendered with '{record['pybullet']['renderer']}', "
                          f"this machine gives '{renderer}'; images would differ")
    for stale in list(out.rglob("*.tmp")):
        stale.unlink()
    robot, textures = write_assets(cfg, out, seeds.robot_seed(cfg.seed))
    head = header(cfg, robot, list(JOINT_ORDER), renderer, textures)
    episodes: dict[int, dict] = dict(kept)
    todo = [e for e in range(cfg.episodes) if e not in kept]

    def save_progress() -> None:
        write_json_atomic(out / PROGRESS, {**head, "episodes": {str(k): v for k, v in sorted(episodes.items())}})

    save_progress()
    total = cfg.episodes * cfg.frames_per_episode
    bar = tqdm(total=total, initial=len(kept) * cfg.frames_per_episode, unit="frame", desc="generate",
               disable=not progress, file=sys.stderr, dynamic_ncols=True)
    ctx = mp.get_context("spawn")
    try:
        if todo:
            with ctx.Manager() as manager, ProcessPoolExecutor(
                    max_workers=max(1, min(workers, len(todo))), mp_context=ctx, initializer=_worker_init) as pool:
                queue = manager.Queue()  # one item per written frame, for the progress bar
                futures = {pool.submit(_run_episode, cfg, out, e, renderer, head, queue) for e in todo}
                while futures:
                    done, futures = wait(futures, timeout=0.2, return_when=FIRST_COMPLETED)
                    while not queue.empty():
                        n = queue.get()
                        bar.update(n)
                        if on_frames is not None:
                            on_frames(n)
                    for fut in done:
                        res = fut.result()
                        episodes[res.episode] = {"shards": [asdict(s) for s in res.shards], "frames": res.frames,
                                                 "body_at_centre": res.body_at_centre}
                        save_progress()
    finally:
        bar.close()
    shards = [s for e in sorted(episodes) for s in episodes[e]["shards"]]
    frames = sum(episodes[e]["frames"] for e in episodes)
    hits = sum(episodes[e]["body_at_centre"] for e in episodes)
    manifest = {
        **head,
        "shards": shards,
        "totals": {
            "episodes": len(episodes),
            "frames": frames,
            "bytes": sum(s["bytes"] for s in shards),
            "body_at_centre_share": hits / frames if frames else 0.0,
            "per_episode_body_at_centre": {str(e): episodes[e]["body_at_centre"] for e in sorted(episodes)},
            "seconds": round(time.perf_counter() - t0, 3),
        },
    }
    write_json_atomic(out / MANIFEST, manifest)
    (out / PROGRESS).unlink(missing_ok=True)
    return manifest

