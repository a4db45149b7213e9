"""The three kinds of sweep task: generate a dataset, build a cell table, score a table.

Each is a plain function of picklable arguments that returns a small picklable value,
so the same call runs in-process (the serial path) or on any Dask worker. Each first
looks for its own result, keyed by content, and returns it if it is there: a killed
sweep rerun redoes only what is missing. Results are written atomically, so a task that
dies leaves nothing half-written under a final name.

A dataset and a cell table in the store are made only under their `StoreLock`, so two
sweeps sharing a store render each dataset once: the second waits for the first (its
bar shows the episodes the first finishes) and then reads what the first made.
"""
from __future__ import annotations

import hashlib
import json
import multiprocessing as mp
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import pandas as pd
from tqdm import tqdm

from bodyx.files import atomic_path
from bodyx_eval.ablation import (AblationSettings, evaluate_table, load_or_build_table, plan_table,
                                 scoring_code_version)
from bodyx_eval.cells import CellTable
from bodyx_eval.errors import BodyxError
from bodyx_sweep.spec import GeneratorPoint, cell_value
from bodyx_sweep.store import (POLL_SECONDS, StoreLock, dataset_path, episodes_rendered, is_complete,
                               written_by_live_run)
from generate.config import GeneratorConfig
from generate.manifest import PROGRESS
from generate.run import generate

ROWS = "rows"
NOTICE_SECONDS = 30.0   # a sweep waiting for another run's dataset says so this often
Report = Callable[[int], None]


def _quiet(n: int) -> None:
    """The default progress sink: drop the counts."""


class _Waiting:
    """While a sweep waits for a dataset another live run is rendering: one line on stderr
    at the start and every NOTICE_SECONDS (naming the holder), and the episodes that run
    finishes counted on this sweep's render bar, so the bar moves while the sweep waits."""

    def __init__(self, out: Path, cfg: GeneratorConfig, on_frames: Report) -> None:
        self.out, self.cfg, self.on_frames = out, cfg, on_frames
        self.seen: int | None = None   # episodes finished when the wait began, then since counted
        self.began: float | None = None   # the wait's own clock: it may span several tries of the lock
        self.said = -NOTICE_SECONDS

    def __call__(self, _tried: float, holder: str) -> None:
        """A `StoreLock` on_wait: `_tried` (this try's seconds) is ignored for the wait's own clock."""
        now = time.monotonic()
        self.began = now if self.began is None else self.began
        waited = now - self.began
        if waited - self.said >= NOTICE_SECONDS:
            self.said = waited
            tqdm.write(f"bodyx-sweep: {self.out.name} is being rendered by {holder}; waiting for it "
                       f"({episodes_rendered(self.out)}/{self.cfg.episodes} episodes, {waited:.0f} s)",
                       file=sys.stderr)
        self.count(episodes_rendered(self.out))

    def count(self, episodes: int) -> None:
        if self.seen is None:
            self.seen = episodes
        elif episodes > self.seen:
            self.on_frames((episodes - self.seen) * self.cfg.frames_per_episode)
            self.seen = episodes

    def finished(self) -> None:
        """The other run finished the dataset: its episodes not yet counted are counted now."""
        if self.seen is not None:
            self.count(self.cfg.episodes)


def generate_dataset(point: GeneratorPoint, seed: int, renderer: str, store: str,
                     on_frames: Report = _quiet) -> str:
    """Render the point's dataset for `seed` into the store unless it is there; return its
    path. It is written only under its StoreLock: a dataset another live sweep is
    rendering is waited for, then used as that sweep left it (finished, or resumed here
    if that sweep died). A killed run's partial dataset is resumed (the generator keeps
    finished episodes); a directory a kill left before the generator's first record is
    removed, only while holding its lock and while no generator holds the directory's own."""
    cfg = point.config(seed, renderer)
    out = dataset_path(Path(store), cfg)
    if is_complete(out):
        return str(out)
    if mp.current_process().daemon:
        raise BodyxError("this Dask worker runs as a daemon process and cannot start the generator's "
                         "render processes; start workers with DASK_DISTRIBUTED__WORKER__DAEMON=False")
    waiting = _Waiting(out, cfg, on_frames)
    while True:
        with StoreLock(Path(store), out.name, on_wait=waiting):
            if is_complete(out):   # another run finished it while this one waited
                waiting.finished()
                return str(out)
            if not written_by_live_run(out):
                if out.is_dir() and not (out / PROGRESS).is_file() and not out.is_symlink():
                    shutil.rmtree(out)
                generate(cfg, out, workers=1, resume=True, progress=False, on_frames=on_frames)
                return str(out)
        # A generator outside the store's locks (bodyx-generate --out into the store) holds the
        # directory: wait for it as for a sweep, with the lock released so it is not held idle.
        waiting(0.0, "a bodyx-generate run outside this sweep")
        time.sleep(POLL_SECONDS)


@dataclass(frozen=True)
class TableRef:
    """A built cell table: where it is and the key it was built under."""

    path: str
    key: str
    scene: str
    dataset: str


def build_table(dataset: str, settings: AblationSettings, store: str) -> TableRef:
    """The dataset's cell table under `settings` (cached in the store, shared by every
    sweep and every failure policy and normalization of this one). A table still to build
    is built under its StoreLock, so a second sweep waits and reads it; a cached one is
    read without the lock (it was written by an atomic rename), so a read-only store
    serves its tables. No bar of its own: the sweep counts tasks."""
    plan = plan_table(Path(dataset), Path(store), settings)
    if plan.table_path.is_file():
        load_or_build_table(plan, settings, _quiet)
    else:
        with StoreLock(Path(store), f"cache-{plan.table_path.name}"):
            load_or_build_table(plan, settings, _quiet)
    return TableRef(str(plan.table_path), plan.key, plan.scene, dataset)


def score_key(table: TableRef, settings: AblationSettings) -> str:
    ident = {"table": table.key, "settings": asdict(settings), "code": scoring_code_version(settings.classifiers)}
    return hashlib.sha256(json.dumps(ident, sort_keys=True, default=str).encode()).hexdigest()[:20]


def score_table(table: TableRef, settings: AblationSettings, out: str) -> pd.DataFrame:
    """Every row (subset x classifier) of one table under one failure policy and
    normalization; cached under `out/rows/` by the table's key, the settings and the
    scoring code."""
    path = Path(out) / ROWS / f"{score_key(table, settings)}.parquet"
    if path.is_file():
        try:
            return pd.read_parquet(path)
        except (OSError, ValueError):
            pass   # unreadable: scored again below
    rows = evaluate_table(CellTable.load(table.path, expect_key=table.key), settings, scene=table.scene)
    frame = pd.DataFrame(rows)
    with atomic_path(path) as tmp:
        frame.to_parquet(tmp, index=False)
    return frame


def frame_reporter(queue_name: str | None) -> Report:
    """Inside a Dask task: a sink that forwards frame counts to the driver's bar through a
    named distributed Queue; outside Dask (`None`): drop them."""
    if queue_name is None:
        return _quiet
    from distributed import Queue

    queue = Queue(queue_name)
    return lambda n: queue.put(int(n))


def generate_on_worker(point: GeneratorPoint, seed: int, renderer: str, store: str, queue: str | None) -> str:
    return generate_dataset(point, seed, renderer, store, frame_reporter(queue))



def rows_with_axes(frame: pd.DataFrame, index: int, values: dict[str, Any], seed: int) -> pd.DataFrame:
    """A score's rows with the point (its index in the spec and its axis values) and the
    dataset seed as columns first. An evaluator axis that is already a row column
    (failure_policy, normalization) is not repeated."""
    axes = {"point": index, **{k: cell_value(v) for k, v in values.items() if k not in frame.columns}}
    head = pd.DataFrame({k: [v] * len(frame) for k, v in axes.items()}, index=frame.index)
    return pd.concat([head, frame.assign(seed=seed)], axis=1)

