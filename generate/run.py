"""A generation run: check and lock the output directory, write assets, render episodes
(one PyBullet client per episode), keep a resume record, write the manifest.

With one worker's worth of episodes to render (`--workers 1`, or a single episode left) the
episodes render in this process: a pool of one would only add a spawned worker's start-up
(seconds of imports) to the run. With more, they render in a process pool whose workers die
with the run, however it ends (generate.lifecycle). Either way an episode's shards and
their bytes are the same: they depend on the seeds, never on where they were rendered.
"""
from __future__ import annotations

import functools
import json
import multiprocessing as mp
import os
import signal
import sys
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict
from pathlib import Path

import psutil
from tqdm import tqdm

from bodyx.contract import dataset_schema_version, shard_path
from bodyx.errors import InputError
from bodyx.files import sha256_file
from bodyx.lifecycle import children_ignore_interrupts, die_with_parent, ignore_interrupts
from generate import seeds
from generate.assets import write_assets
from generate.config import ConfigError, GeneratorConfig
from generate.episode import EpisodeResult, generate_episode
from generate.lifecycle import LOCK, DatasetLock
from generate.manifest import (MANIFEST, PROGRESS, WRITE_PROBE, config_hash, header, links_outside,
                               read_resume_record, run_leftovers, write_json_atomic)
from generate.robot import JOINT_ORDER
from generate.scene import probe_egl, quiet_stdout


class OutputError(ConfigError):
    """The output directory cannot be used as asked."""


def check_output(out: Path, resume: bool) -> dict | None:
    """Refuse directories that hold something else; return the resume record if resuming.

    The record (`.progress.json`, else `manifest.json`) is read through the shared schema
    (generate.manifest.read_resume_record): one that is not UTF-8 JSON or breaks it is
    refused naming the field, because nothing it lists can be trusted. A directory
    holding only what a run writes before its first record (generate.manifest
    `run_leftovers`: a write failed that early) is that run: `--resume` starts it over,
    removing only those files. A symlink out of the directory is refused: the run would
    write outside --out."""
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out '{out}' exists and is not a directory")
    try:
        entries = set(os.listdir(out)) - {LOCK} if out.exists() else set()
        outside = links_outside(out) if entries else []
    except OSError as exc:
        raise OutputError(f"--out '{out}' cannot be read ({exc.strerror or exc})") from None
    if outside:
        link, target = outside[0]
        raise OutputError(f"--out '{out}': '{link.relative_to(out)}' is a symlink to '{target}', outside the "
                          f"dataset directory, and a run writes only inside --out; replace the link by what it "
                          f"points to, or choose another --out")
    record = None
    for name in (PROGRESS, MANIFEST):
        if name in entries:
            try:
                record = read_resume_record(out / name, out)
            except OSError as exc:
                raise OutputError(f"'{out / name}' is unreadable ({exc.strerror or exc}); "
                                  "remove it or choose another --out") from None
            except InputError as exc:
                raise OutputError(f"{exc}; this record cannot be trusted: remove it and --resume renders every "
                                  "episode again, or choose another --out") from None
            break
    if entries and record is None:
        leftovers = run_leftovers(out)
        if leftovers is None:
            raise OutputError(f"--out '{out}' is not empty and is not a bodyx dataset; refusing to write into it")
        if not resume:
            raise OutputError(f"--out '{out}' holds only what a bodyx run writes before its first resume record "
                              "(it stopped that early); pass --resume to start it over, or choose another --out")
        with DatasetLock(out, OutputError):   # not while a live run owns these files
            for path in leftovers:
                if path.name != LOCK:   # held right now; removing it would race a waiter
                    path.rmdir() if path.is_dir() else path.unlink()
    if record is not None and not resume:
        what = "a finished bodyx dataset" if MANIFEST in entries else "an unfinished bodyx run"
        raise OutputError(f"--out '{out}' already holds {what}; pass --resume to keep and complete it, or choose another --out")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / WRITE_PROBE
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise OutputError(f"--out '{out}' is not writable ({exc.strerror})") from None
    return record


@functools.cache
def _egl_available() -> bool:
    """`probe_egl`, once per process: whether the plugin loads does not change while a process
    runs, and each probe costs a throw-away client with the plugin loaded (0.3-0.6 s here), paid
    again by every dataset a sweep's worker generates and by every caller that resolves it."""
    return probe_egl()


def resolve_renderer(requested: str) -> str:
    if requested == "tiny":
        return "tiny"
    if _egl_available():
        return "egl"
    if requested == "egl":
        raise ConfigError("renderer 'egl' is not available here (PyBullet's EGL plugin failed to load); valid: auto, tiny")
    return "tiny"


def _check_same_config(out: Path, record: dict | None, cfg: GeneratorConfig) -> None:
    """Refuse to resume a record made with another config (its shards would be another
    dataset's) or under another schema version (kept shards would keep their layout)."""
    if record and record.get("config_sha256") != config_hash(cfg):
        raise OutputError(f"--out '{out}' was generated with a different config; "
                          "use the same preset/options to resume, or choose another --out")
    version = dataset_schema_version(cfg.image_codec)
    if record and record.get("schema_version") != version:
        raise OutputError(f"--out '{out}' was written under dataset schema {record.get('schema_version')}; this "
                          f"generator writes {version} and its shards would mix the two layouts: finish it with "
                          "the release that started it, or choose another --out")


def _kept_shards(out: Path, record: dict | None, cfg: GeneratorConfig) -> dict[int, dict]:
    """Episodes from an earlier run whose every shard (one per configured format) is
    present under the contract's name with a matching checksum. Paths are rebuilt from
    the contract (`shard_path`), never copied from the record, and a shard that is a
    symlink is redone: a kept shard is a file of this dataset."""
    if not record:
        return {}
    if "episodes" in record:   # a resume record (schema-checked: bodyx.schema.manifest.Progress)
        episodes = {int(k): dict(v) for k, v in record["episodes"].items()}
    else:                      # a finished manifest
        hits = record["totals"]["per_episode_body_at_centre"]
        episodes = {}
        for s in record["shards"]:
            info = episodes.setdefault(s["episode"], {"shards": [], "frames": s["rows"],
                                                      "body_at_centre": hits.get(str(s["episode"]))})
            info["shards"].append(s)
    kept: dict[int, dict] = {}
    for ep, info in sorted(episodes.items()):
        by_format = {s["format"]: s for s in info["shards"]}
        if ep >= cfg.episodes or sorted(by_format) != sorted(cfg.formats) or info.get("body_at_centre") is None:
            continue
        shards = []
        for fmt in cfg.formats:
            rel = shard_path(fmt, ep)
            file = out / rel
            if file.is_symlink() or not file.is_file() or sha256_file(file) != by_format[fmt]["sha256"]:
                break
            shards.append({**by_format[fmt], "path": rel, "episode": ep, "bytes": file.stat().st_size})
        else:
            kept[ep] = {"shards": shards, "frames": info["frames"], "body_at_centre": info["body_at_centre"]}
    return kept


_frames_queue = None   # a worker's end of the parent's queue (set by _worker_init)


def _worker_init(queue, parent_pid: int) -> None:
    """A worker's start: it dies with the parent (`parent_pid`, the run's own pid, passed
    in because a worker started after the parent died could not learn it), leaves Ctrl-C
    to it, and tells it its pid (so the parent can stop it at once: the pool itself would
    first drain its work)."""
    global _frames_queue
    die_with_parent(parent_pid)
    ignore_interrupts()
    # Workers print nothing: the EGL plugin chatters on stdout and stderr from C, which would
    # bury the run's one line; a worker's errors reach the parent as exceptions anyway.
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.dup2(devnull, 2)
    _frames_queue = queue
    queue.put(("pid", os.getpid()))


def _run_episode(cfg, root, episode, renderer, head) -> EpisodeResult:
    return generate_episode(cfg, root, episode, renderer, head, on_frame=lambda: _frames_queue.put(1))


def generate(cfg: GeneratorConfig, out: Path, workers: int = 1, resume: bool = False,
             progress: bool = True, on_frames: Callable[[int], None] | None = None) -> dict:
    """Generate (or complete) the dataset described by `cfg` in `out`; return the manifest.
    `on_frames(n)` (optional) hears of every n frames written, for a caller's own progress
    display (a sweep's bar fed from many datasets)."""
    t0 = time.perf_counter()
    record = check_output(out, resume)
    _check_same_config(out, record, cfg)   # before the lock: a refused run writes nothing, not even .lock
    with DatasetLock(out, OutputError):
        head, episodes = _render(cfg, out, record, workers, progress, on_frames)
        manifest = _manifest(head, episodes, time.perf_counter() - t0)
        write_json_atomic(out / MANIFEST, manifest)
        (out / PROGRESS).unlink(missing_ok=True)
        (out / LOCK).unlink(missing_ok=True)   # a finished dataset keeps no lock file
    return manifest


def _render(cfg: GeneratorConfig, out: Path, record: dict | None, workers: int, progress: bool,
            on_frames: Callable[[int], None] | None) -> tuple[dict, dict[int, dict]]:
    """The manifest's header and every episode's shards and statistics: kept ones, and the rest rendered here (one
    worker's worth) or in a pool that is terminated (not drained) if anything, Ctrl-C included, interrupts it."""
    kept = _kept_shards(out, record, cfg)
    renderer = resolve_renderer(cfg.renderer)
    if record and record.get("pybullet", {}).get("renderer") not in (None, renderer):
        raise OutputError(f"--out '{out}' was rendered with '{record['pybullet']['renderer']}', "
                          f"this machine gives '{renderer}'; images would differ")
    for stale in list(out.rglob("*.tmp")):   # a dead run's: the lock says no live run owns them
        stale.unlink()
    robot, textures = write_assets(cfg, out, seeds.robot_seed(cfg.seed))
    head = header(cfg, robot, list(JOINT_ORDER), renderer, textures)
    episodes: dict[int, dict] = dict(kept)
    todo = [e for e in range(cfg.episodes) if e not in kept]

    def save_progress() -> None:
        write_json_atomic(out / PROGRESS, {**head, "episodes": {str(k): v for k, v in sorted(episodes.items())}})

    workers_pids: set[int] = set()

    def count(queue) -> None:
        while not queue.empty():
            n = queue.get()
            if isinstance(n, tuple):
                workers_pids.add(n[1])
                continue
            bar.update(n)
            if on_frames is not None:
                on_frames(n)

    def finished(res: EpisodeResult) -> None:
        episodes[res.episode] = {"shards": [asdict(s) for s in res.shards], "frames": res.frames,
                                 "body_at_centre": res.body_at_centre}
        save_progress()

    save_progress()
    total = cfg.episodes * cfg.frames_per_episode
    here = bool(todo) and min(workers, len(todo)) == 1
    stream = _bar_stream() if here and progress else sys.stderr
    bar = tqdm(total=total, initial=len(kept) * cfg.frames_per_episode, unit="frame", desc="generate",
               disable=not progress, file=stream, dynamic_ncols=True)

    def frame_written() -> None:
        bar.update(1)
        if on_frames is not None:
            on_frames(1)

    ctx = mp.get_context("spawn")
    try:
        if here:
            for e in todo:
                # A worker's silence, here: PyBullet prints from C on fds 1 and 2 (the bar has its own fd)
                with quiet_stdout():
                    res = generate_episode(cfg, out, e, renderer, head, on_frame=frame_written)
                finished(res)
        elif todo:
            queue = ctx.Queue()   # one item per written frame (the progress bar), and the workers' pids
            pool = ProcessPoolExecutor(max_workers=max(1, min(workers, len(todo))), mp_context=ctx,
                                       initializer=_worker_init, initargs=(queue, os.getpid()))
            try:
                with children_ignore_interrupts():   # the pool spawns its workers as episodes are submitted
                    futures = {pool.submit(_run_episode, cfg, out, e, renderer, head) for e in todo}
                while futures:
                    done, futures = wait(futures, timeout=0.2, return_when=FIRST_COMPLETED)
                    count(queue)
                    for fut in done:
                        finished(fut.result())
            except BaseException:
                count(queue)
                _stop(workers_pids)   # now, not after the queued episodes: their shards stay .tmp
                pool.shutdown(wait=True, cancel_futures=True)
                raise
            pool.shutdown(wait=True)
            count(queue)
    finally:
        bar.close()
        if stream is not sys.stderr:
            stream.close()
    return head, episodes


def _bar_stream():
    """A stream on this process's stderr that stays open while an in-process episode sends
    fd 2 to /dev/null (generate.scene.quiet_stdout); sys.stderr itself where it has no fd."""
    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):   # a test's capture, a closed stream
        return sys.stderr
    return os.fdopen(os.dup(fd), "w", buffering=1, encoding=sys.stderr.encoding or "utf-8",
                     errors="backslashreplace")


def _stop(pids: set[int]) -> None:
    """SIGKILL the workers (their encoders follow: bodyx.lifecycle.die_with_parent):
    those that reported their pid, and any spawned child that had not yet (an interrupt in
    the pool's first second). The spawn context's resource tracker is left alone."""
    spawned = {c.pid for c in psutil.Process().children() if "spawn_main" in " ".join(_cmdline(c))}
    for pid in pids | spawned:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def _cmdline(process: psutil.Process) -> list[str]:
    try:
        return process.cmdline()
    except psutil.Error:
        return []


def _manifest(head: dict, episodes: dict[int, dict], seconds: float) -> dict:
    shards = [s for e in sorted(episodes) for s in episodes[e]["shards"]]
    frames = sum(episodes[e]["frames"] for e in episodes)
    hits = sum(episodes[e]["body_at_centre"] for e in episodes)
    return {
        **head,
        "shards": shards,
        "totals": {
            "episodes": len(episodes),
            "frames": frames,
            "bytes": sum(s["bytes"] for s in shards),
            "body_at_centre_share": hits / frames if frames else 0.0,
            "per_episode_body_at_centre": {str(e): episodes[e]["body_at_centre"] for e in sorted(episodes)},
            "seconds": round(seconds, 3),
        },
    }
