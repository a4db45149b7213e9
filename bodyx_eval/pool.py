"""Datasets in parallel: one worker process per dataset at a time, one progress bar.

How the workers live and die (the generator's rules, generate.lifecycle):
- an explicit start method, `fork`: plugins registered at run time (an attribute or a
  classifier added by a script before it calls the ablation) reach the workers, which
  Python 3.14's default `forkserver` would start from a fresh interpreter without them;
- each worker dies with its parent (Linux's parent-death signal), so a SIGKILLed run
  leaves no worker blocked on a queue whose other end is gone;
- workers ignore Ctrl-C; the parent kills them and re-raises, so the command exits 130
  within a second, with its one message and no worker traceback.
Frame counts come back through one queue of the same context (no Manager process to
orphan).
"""
from __future__ import annotations

import multiprocessing
import os
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from queue import Empty
from typing import Any

import psutil
from tqdm import tqdm

from bodyx.lifecycle import die_with_parent, ignore_interrupts

START_METHOD = "fork"
_frames: Any = None   # in a worker: the queue its task reports frames read to


def map_datasets(task: Callable[..., Any], plans: Sequence[Any], labels: Sequence[str], total_frames: int,
                 workers: int | None, progress: bool, desc: str) -> list[Any]:
    """`task(plan, on_frames=...)` for every plan, in a pool of at most one worker per
    core (in this process with one), results in the plans' order. One bar (stderr)
    counts the frames the tasks report through `on_frames` and names the last dataset
    finished."""
    n_workers = max(1, min(len(plans), workers or os.cpu_count() or 1))
    results: dict[int, Any] = {}
    bar = tqdm(total=total_frames, desc=desc, unit="frame", file=sys.stderr, disable=not progress,
               postfix=f"0/{len(plans)} datasets")

    def finished(i: int, result: Any) -> None:
        results[i] = result
        bar.set_postfix_str(f"{len(results)}/{len(plans)} datasets (last: {labels[i]})")

    try:
        if n_workers == 1:
            for i, plan in enumerate(plans):
                finished(i, task(plan, on_frames=bar.update))
        else:
            context = multiprocessing.get_context(START_METHOD)
            queue = context.Queue()
            pool = ProcessPoolExecutor(max_workers=n_workers, mp_context=context, initializer=_start_worker,
                                       initargs=(queue, os.getpid()))
            try:
                futures = {pool.submit(_run, task, plan): i for i, plan in enumerate(plans)}
                pending = set(futures)
                while pending:
                    done, pending = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
                    _drain(queue, bar)
                    for future in done:
                        finished(futures[future], future.result())
                _drain(queue, bar)
            except BaseException:
                _kill_workers(pool)   # Ctrl-C, a worker's error: nothing of this run goes on
                pool.shutdown(wait=False, cancel_futures=True)
                raise
            pool.shutdown()
    finally:
        bar.close()
    return [results[i] for i in range(len(plans))]


def _start_worker(queue: Any, parent_pid: int) -> None:
    """A worker's start: it dies with `parent_pid` (the pool's creator, passed in: a
    worker forked just as its parent was killed would read init's pid from getppid()),
    leaves Ctrl-C to the parent and keeps the queue it reports frames to."""
    global _frames
    die_with_parent(parent_pid)
    ignore_interrupts()
    _frames = queue


def _run(task: Callable[..., Any], plan: Any) -> Any:
    return task(plan, on_frames=_frames.put)


def _kill_workers(pool: ProcessPoolExecutor) -> None:
    """SIGKILL the pool's workers and whatever they started, and wait for them: a worker
    mid-task would otherwise finish its dataset. Only this pool's (CPython keeps them in
    `_processes`): other children of this process (a test's dask cluster) are not ours."""
    procs = []
    for worker in list((getattr(pool, "_processes", None) or {}).values()):
        try:
            parent = psutil.Process(worker.pid)
            procs += [parent, *parent.children(recursive=True)]
        except psutil.NoSuchProcess:
            pass
    for proc in procs:
        try:
            proc.kill()
        except psutil.NoSuchProcess:
            pass
    psutil.wait_procs(procs, timeout=5)


def _drain(queue: Any, bar: tqdm) -> None:
    """Move the frame counts the workers have reported so far onto the bar."""
    while True:
        try:
            bar.update(queue.get_nowait())
        except Empty:
            return
