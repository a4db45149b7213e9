"""Expand a spec into tasks and run them: serially in this process, or on Dask.

The graph is flat and known up front: one generate task per distinct (generator point,
seed), one table task per (dataset, table settings: grid bins, centre, episodes), one
score task per (table, failure policy, normalization). Two points that resolve to the
same config share their generate task, and every policy and normalization of a point
shares its table. Datasets go seed-major (seed 0 of every point, then seed 1, ...), so a
sweep stopped early has the same n at every point.

On Dask, a dataset still to render goes to the cluster as one chain (its generate task,
its tables, their scores), and at most one chain per worker thread is in flight: the next
is submitted when one has finished. So a dataset's results arrive as soon as it is
rendered, before the next render starts. Priorities alone do not give this: a scheduler
hands a worker its next root task in the same message batch that brings the finished
dataset's table, and the worker starts whichever comes first (measured: with every
generate task submitted up front, each of two workers rendered a second dataset before
scoring its first). Datasets already in the store go up front, their tasks ahead of any
render by priority.

The rows are independent of where and in which order tasks ran: each task is a pure
function of its arguments (seeded), and the rows are put in point order at the end.
"""
from __future__ import annotations

import json
import logging
import os
import signal
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd
import psutil
from tqdm import tqdm

from bodyx.progress import bar
from bodyx_sweep.spec import GeneratorPoint, Point, SweepSpec
from bodyx_sweep.store import dataset_path, episodes_rendered, is_complete
from bodyx_sweep.tasks import TableRef, build_table, generate_dataset, generate_on_worker, rows_with_axes, score_table
from generate.config import GeneratorConfig
from generate.manifest import MANIFEST

PRIORITY_RESULTS = 10   # a stored dataset's table and score tasks go before any render
POLL_SECONDS = 0.25     # how often the driver updates the bars
CLOSE_SECONDS = 1.0     # a LocalCluster whose workers were killed closes within this (else it is left to exit)


@dataclass(frozen=True)
class DatasetState:
    """One dataset as planning found it: its resolved config (built once, as each build
    validates the whole config), its store path and how many episodes were finished."""

    config: GeneratorConfig
    path: Path
    complete: bool
    episodes_done: int

    @property
    def frames_left(self) -> int:
        """Frames still to draw: a partly rendered dataset resumes at its first unfinished episode."""
        return 0 if self.complete else (self.config.episodes - self.episodes_done) * self.config.frames_per_episode


@dataclass
class SweepPlan:
    """Every task of a sweep, keyed so that shared work appears once.

    The store is read once, when the plan is made (`plan_sweep`): `states` holds each
    dataset's config, path and rendered state from then on, for the plan line, the render
    estimate, the bars and the driver's choice of what to render. A dataset another run
    finishes afterwards is found by its generate task, which looks again before it renders."""

    spec: SweepSpec
    renderer: str
    store: Path
    datasets: list[tuple[GeneratorPoint, int]] = field(default_factory=list)       # seed-major
    tables: set[tuple[GeneratorPoint, int, tuple]] = field(default_factory=set)   # (generator, seed, table build)
    scores: list[tuple[Point, int]] = field(default_factory=list)
    skipped: list[tuple[GeneratorPoint, int]] = field(default_factory=list)       # --only-existing
    states: dict[tuple[GeneratorPoint, int], DatasetState] = field(default_factory=dict, repr=False)

    @property
    def n_tasks(self) -> int:
        return len(self.datasets) + len(self.tables) + len(self.scores)

    def state(self, gen: GeneratorPoint, seed: int) -> DatasetState:
        """The dataset's state as planning found it (read from the store on first use)."""
        key = (gen, seed)
        if key not in self.states:
            cfg = gen.config(seed, self.renderer)
            path = dataset_path(self.store, cfg)
            complete = is_complete(path)
            self.states[key] = DatasetState(cfg, path, complete, 0 if complete else episodes_rendered(path))
        return self.states[key]

    def is_rendered(self, gen: GeneratorPoint, seed: int) -> bool:
        return self.state(gen, seed).complete

    def frames_to_render(self) -> int:
        """The frames still to draw (the render bar's total)."""
        return sum(self.frames_by_resolution().values())

    def frames_by_resolution(self) -> dict[tuple[int, int], int]:
        """The frames still to draw per image size (width, height): what a render costs
        depends on it."""
        totals: dict[tuple[int, int], int] = {}
        for gen, seed in self.datasets:
            state = self.state(gen, seed)
            if not state.complete:
                size = (state.config.camera.width, state.config.camera.height)
                totals[size] = totals.get(size, 0) + state.frames_left
        return totals


def measured_rates(store: Path, renderer: str) -> dict[tuple[int, int], list[float]]:
    """Frames per second of every finished dataset in `store` drawn by `renderer`, per image
    size (width, height): each manifest's `totals.frames` over `totals.seconds`, the wall
    time of the generator run that finished it (a resumed dataset's earlier runs are not
    in it, so its rate reads high). Manifests that cannot be read are passed over."""
    rates: dict[tuple[int, int], list[float]] = {}
    if not store.is_dir():
        return rates
    for entry in sorted(store.iterdir()):
        try:
            manifest = json.loads((entry / MANIFEST).read_text())
            size = (int(manifest["cameras"]["width"]), int(manifest["cameras"]["height"]))
            frames, seconds = float(manifest["totals"]["frames"]), float(manifest["totals"]["seconds"])
            drawn_by = manifest["pybullet"]["renderer"]
        except (OSError, ValueError, KeyError, TypeError):
            continue
        if drawn_by == renderer and frames > 0 and seconds > 0:
            rates.setdefault(size, []).append(frames / seconds)
    return rates


def render_estimate(plan: SweepPlan) -> str:
    """One line before any render: the frames to draw and, per image size, the time they
    take at the mean rate the store's finished datasets of that size (same renderer)
    measured, one render at a time; a size with no such dataset says so instead of
    guessing."""
    frames = plan.frames_by_resolution()
    total = sum(frames.values())
    if total == 0:
        return "bodyx-sweep: 0 frames to render (every dataset is in the store)"
    rates = measured_rates(plan.store, plan.renderer)
    parts = []
    for (width, height), n in sorted(frames.items()):
        measured = rates.get((width, height))
        if measured:
            rate = sum(measured) / len(measured)
            parts.append(f"{width}x{height}: {n} frames, about {_duration(n / rate)} at {rate:.1f} frames/s "
                         f"(mean of {len(measured)} finished dataset(s) in the store)")
        else:
            parts.append(f"{width}x{height}: {n} frames, no measured rate yet (no finished {plan.renderer} dataset "
                         f"of that size in the store)")
    return f"bodyx-sweep: {total} frames to render, one render at a time; " + "; ".join(parts)


def _duration(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 90 * 60:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def plan_sweep(spec: SweepSpec, store: Path, renderer: str, only_existing: bool = False) -> SweepPlan:
    plan = SweepPlan(spec, renderer, store)
    points = list(spec.points())
    generators = list(dict.fromkeys(p.generator for p in points))
    for seed in spec.seeds:
        for gen in generators:
            exists = plan.is_rendered(gen, seed)
            (plan.datasets if exists or not only_existing else plan.skipped).append((gen, seed))
    kept = set(plan.datasets)
    for seed in spec.seeds:
        for point in points:
            if (point.generator, seed) not in kept:
                continue
            plan.tables.add((point.generator, seed, point.table_build))
            plan.scores.append((point, seed))
    return plan


def run_serial(plan: SweepPlan, out: Path, progress: bool = True) -> pd.DataFrame:
    """Every task in this process, in plan order: the reference the Dask path must equal."""
    with _bars(plan, progress) as (frames, tasks):
        datasets = {}
        for gen, seed in plan.datasets:
            datasets[(gen, seed)] = generate_dataset(gen, seed, plan.renderer, str(plan.store), frames.update)
            tasks.update()
        tables: dict[tuple, TableRef] = {}
        frames_of_points = {}
        order = point_order(plan.spec)
        for point, seed in plan.scores:
            key = (point.generator, seed, point.table_build)
            if key not in tables:
                tables[key] = build_table(datasets[(point.generator, seed)], plan.spec.settings(point),
                                          str(plan.store))
                tasks.update()
            frames_of_points[(point, seed)] = rows_with_axes(
                score_table(tables[key], plan.spec.settings(point), str(out)), order[point], dict(point.values), seed)
            tasks.update()
    return _ordered(plan, frames_of_points)


def run_dask(plan: SweepPlan, out: Path, client, progress: bool = True,
             on_start: Callable[[str], None] = lambda link: None) -> pd.DataFrame:
    """Submit the tasks to `client` (a distributed.Client) chain by chain (see the module
    docstring), follow them on the bars. Each result is fetched once, when its task is
    seen finished, and its future dropped then: a score's rows are on disk by the time it
    finishes (`score_table` writes them), so the cluster holds no finished result longer
    than one poll, whatever the sweep's size."""
    from distributed import Queue

    on_start(client.dashboard_link)
    queue_name = f"bodyx-frames-{uuid.uuid4().hex}"
    queue = Queue(queue_name, client=client)
    store = str(plan.store)
    order = point_order(plan.spec)
    score_of: dict[str, tuple[Point, int]] = {}   # a score future's key -> its (point, seed)
    results: dict[tuple[Point, int], pd.DataFrame] = {}
    points_of: dict[tuple[GeneratorPoint, int], list[Point]] = {}
    for point, seed in plan.scores:
        points_of.setdefault((point.generator, seed), []).append(point)

    def submit(dataset: tuple[GeneratorPoint, int], index: int) -> list[Any]:
        """The chain of one dataset: its generate task, tables and scores (their keys name
        the dataset's index in the plan, on the dashboard too)."""
        gen, seed = dataset
        generated = client.submit(generate_on_worker, gen, seed, plan.renderer, store, queue_name,
                                  key=f"generate-{index}-{uuid.uuid4().hex[:8]}", pure=False, priority=-index)
        chain, tables = [generated], {}
        for point in points_of.get(dataset, []):
            if point.table_build not in tables:
                tables[point.table_build] = client.submit(
                    build_table, generated, plan.spec.settings(point), store,
                    key=f"table-{index}-{uuid.uuid4().hex[:8]}", pure=False, priority=PRIORITY_RESULTS)
                chain.append(tables[point.table_build])
            scored = client.submit(
                score_table, tables[point.table_build], plan.spec.settings(point), str(out),
                key=f"score-{index}-{uuid.uuid4().hex[:8]}", pure=False, priority=PRIORITY_RESULTS + 1)
            score_of[scored.key] = (point, seed)
            chain.append(scored)
        return chain

    def reap() -> int:
        """Fetch the result of every finished task once (a task's error is raised here, on
        the driver; a score's becomes its rows with the point's axes) and drop its future,
        so the cluster releases the result. Returns how many finished."""
        nonlocal pending, chains
        done = {f for f in [*pending, *(f for c in chains for f in c)] if f.done()}
        for future in done:
            value = future.result()
            ps = score_of.pop(future.key, None)
            if ps is not None:
                results[ps] = rows_with_axes(value, order[ps[0]], dict(ps[0].values), ps[1])
        pending = [f for f in pending if f not in done]
        chains = [kept for c in chains if (kept := [f for f in c if f not in done])]
        return len(done)

    to_render = [(i, d) for i, d in enumerate(plan.datasets) if not plan.is_rendered(*d)]
    rendering = {i for i, _ in to_render}
    pending = [f for i, d in enumerate(plan.datasets) if i not in rendering for f in submit(d, i)]
    chains: list[list[Any]] = []
    with _bars(plan, progress) as (frames, tasks):
        try:
            while pending or chains or to_render:
                while to_render and len(chains) < max(1, sum(client.nthreads().values())):
                    index, dataset = to_render.pop(0)
                    chains.append(submit(dataset, index))
                time.sleep(POLL_SECONDS)
                frames.update(sum(queue.get(batch=True)))
                tasks.update(reap())
            frames.update(sum(queue.get(batch=True)))
        except BaseException:
            client.cancel([*pending, *(f for c in chains for f in c)])
            raise
    return _ordered(plan, results)


def point_order(spec: SweepSpec) -> dict[Point, int]:
    return {p: i for i, p in enumerate(spec.points())}


def _ordered(plan: SweepPlan, frames: dict[tuple[Point, int], pd.DataFrame]) -> pd.DataFrame:
    """Rows in point order, then seed: the same whatever order the tasks finished in."""
    order = point_order(plan.spec)
    parts = [frames[k] for k in sorted(frames, key=lambda k: (order[k[0]], k[1]))]
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()


@contextmanager
def _bars(plan: SweepPlan, progress: bool) -> Iterator[tuple[tqdm, tqdm]]:
    """Two bars on stderr: frames rendered (the cost, with its ETA) and tasks finished (the
    whole sweep: a table task reads a dataset once, a score task takes seconds)."""
    frames = bar(plan.frames_to_render(), "render", "frame", disable=not progress, position=0)
    tasks = bar(plan.n_tasks, "tasks ", "task", disable=not progress, position=1)
    try:
        yield frames, tasks
    finally:
        tasks.close()
        frames.close()


@contextmanager
def cluster_client(scheduler: str | None, workers: int | None) -> Iterator[Any]:
    """A Client of the cluster at `scheduler`, or of a LocalCluster sized to this machine:
    one single-threaded worker process per core (rendering and stereo matching are
    CPU-bound and hold the GIL in C). Workers are not daemons, because a generate task
    starts the generator's own render processes.

    Ctrl-C is the driver's alone, as in the generator's and the evaluator's pools: the
    worker processes are started with SIGINT ignored (a disposition a spawned Python
    keeps, and hands on to the render processes it starts), so the terminal's Ctrl-C,
    sent to the whole process group, reaches only the driver and no worker prints a
    KeyboardInterrupt traceback. (A Ctrl-C in the second or so the cluster takes to start
    is therefore ignored.) When the block raises, Ctrl-C or a task's error, the worker
    processes and everything they started are SIGKILLed at once and the cluster closed
    with distributed's log handlers silenced: a graceful close would first wait for the
    running render, and each nanny would log its worker's death. Finished tasks' results
    are on disk already; a killed render resumes. On a normal exit the cluster is closed
    as usual. Either way no worker outlives the sweep."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        with Client(scheduler) as client:
            yield client
        return
    n = workers or os.cpu_count() or 1
    with dask.config.set({"distributed.worker.daemon": False, "distributed.scheduler.work-stealing": True}):
        with _sigint_ignored():   # the workers started here keep ignoring it
            _start_resource_tracker_quietly()
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   dashboard_address="127.0.0.1:0", host="127.0.0.1",
                                   silence_logs=logging.CRITICAL)   # a task's error is the driver's to report
        try:
            with Client(cluster) as client:
                yield client
        except BaseException:
            with _sigint_ignored():   # a second Ctrl-C must not cut the killing short
                _stop_now(cluster)
            raise
        cluster.close()


def _start_resource_tracker_quietly() -> None:
    """Start multiprocessing's resource tracker (unless it runs already) with its stderr on
    /dev/null. Spawned workers share the driver's tracker, and so do the render pools
    they start; a worker SIGKILLed by `_stop_now` leaves its queues' semaphores registered,
    and the tracker, which unlinks them when the driver exits, would also print a
    "leaked semaphore objects" warning under the sweep's last line."""
    from multiprocessing import resource_tracker

    devnull = os.open(os.devnull, os.O_WRONLY)
    saved = os.dup(2)
    try:
        os.dup2(devnull, 2)
        resource_tracker.ensure_running()
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


@contextmanager
def _sigint_ignored() -> Iterator[None]:
    """SIGINT ignored for the block (processes it starts start ignoring it, and keep
    doing so); the driver's own handler is back when the block ends. Only the main thread
    may set a handler: from another thread the block runs unchanged."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


async def _no_restarts(cluster: Any) -> None:
    """On the cluster's loop: every nanny closes, instead of starting a new worker, when its
    worker process dies."""
    for nanny in list(cluster.workers.values()):
        nanny.close_gracefully(reason="bodyx-sweep-stopping")


def _stop_now(cluster: Any) -> None:
    """SIGKILL every worker process of `cluster` and its descendants (render processes,
    encoders), then close the cluster with distributed's log handlers silenced."""
    victims: list[psutil.Process] = []
    for nanny in list(cluster.workers.values()):
        pid = getattr(getattr(nanny, "process", None), "pid", None)
        if pid is None:
            continue
        try:
            worker = psutil.Process(pid)
            victims += [*worker.children(recursive=True), worker]
        except psutil.Error:
            continue
    cluster.sync(_no_restarts, cluster)   # a nanny restarts a worker that dies, unless told it is closing
    for process in victims:
        try:
            process.kill()
        except psutil.Error:
            pass
    handlers = [h for h in logging.getLogger("distributed").handlers if isinstance(h, logging.StreamHandler)]
    levels = [h.level for h in handlers]
    for handler in handlers:
        handler.setLevel(logging.CRITICAL + 1)
    try:
        cluster.close(timeout=CLOSE_SECONDS)
    except Exception:   # a close cut short (a timeout): the workers are dead already, the loop thread ends with us
        pass
    finally:
        for handler, level in zip(handlers, levels):
            handler.setLevel(level)
