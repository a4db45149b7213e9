"""Datasets in parallel: one worker process per dataset at a time, one bar per kind of work.

How the workers live and die (the generator's rules, generate.lifecycle):
- an explicit start method, `fork`: plugins registered at run time (an attribute or a
  classifier added by a script before it calls the ablation) reach the workers, which
  Python 3.14's default `forkserver` would start from a fresh interpreter without them;
- each worker dies with its parent (Linux's parent-death signal), so a SIGKILLed run
  leaves no worker blocked on a queue whose other end is gone;
- workers ignore Ctrl-C; the parent kills them and re-raises, so the command exits 130
  within a second, with its one message and no worker traceback.
Progress comes back through one queue of the same context (no Manager process to
orphan): a task reports each kind of work it does (frames read, rows scored, ...) through
its own callback, and the parent moves every report onto that kind's bar, whose total the
caller counted before any work.
"""
from __future__ import annotations

import multiprocessing
import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from queue import Empty
from typing import Any

import psutil
from tqdm import tqdm

from bodyx.lifecycle import die_with_parent, ignore_interrupts
from bodyx.progress import bar

START_METHOD = "fork"
_reports: Any = None   # in a worker: the queue its task reports progress to


@dataclass(frozen=True)
class Count:
    """One kind of work of a pool run and its bar: a task reports `n` units done through
    its keyword argument `on_<name>` (so `name="frames"` is `on_frames(n)`); `total` is
    every unit the run will report, counted before any work; `idle` says why a total of
    0 has nothing to do."""

    name: str
    desc: str
    unit: str
    total: int
    idle: str = "nothing to do"


def map_datasets(task: Callable[..., Any], plans: Sequence[Any], labels: Sequence[str], counts: Sequence[Count],
                 workers: int | None, progress: bool) -> list[Any]:
    """`task(plan, on_<name>=...)` for every plan and every count, in a pool of at most
    one worker per core (in this process with one), results in the plans' order. One bar
    (stderr) per count with a total, each in its units, reports moved onto it as they
    arrive; the last bar also counts the datasets finished and names the last one. A
    count with nothing to do is one line saying so, not a bar."""
    n_workers = max(1, min(len(plans), workers or os.cpu_count() or 1))
    results: dict[int, Any] = {}
    for count in counts:
        if progress and count.total == 0:
            print(f"{count.desc}: no {count.unit}s to do ({count.idle})", file=sys.stderr)
    active = [c for c in counts if c.total > 0]
    bars = {c.name: bar(c.total, c.desc, c.unit, disable=not progress, position=i) for i, c in enumerate(active)}
    for c in counts:   # a count without work still gets a callback: a task may call it with 0
        bars.setdefault(c.name, bar(0, c.desc, c.unit, disable=True))
    last = bars[active[-1].name] if active else None
    if last is not None:
        last.set_postfix_str(f"0/{len(plans)} datasets", refresh=False)

    def finished(i: int, result: Any) -> None:
        results[i] = result
        if last is not None:
            last.set_postfix_str(f"{len(results)}/{len(plans)} datasets (last: {labels[i]})",
                                 refresh=len(results) < len(plans))   # the last one: the bar's close shows it

    names = [c.name for c in counts]
    try:
        if n_workers == 1:
            for i, plan in enumerate(plans):
                finished(i, task(plan, **{f"on_{name}": partial(_advance, bars[name], bars[name] is not last)
                                     for name in names}))
        else:
            context = multiprocessing.get_context(START_METHOD)
            queue = context.Queue()
            pool = ProcessPoolExecutor(max_workers=n_workers, mp_context=context, initializer=_start_worker,
                                       initargs=(queue, os.getpid()))
            try:
                futures = {pool.submit(_run, task, plan, names): i for i, plan in enumerate(plans)}
                pending = set(futures)
                while pending:
                    done, pending = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
                    _drain(queue, bars, last)
                    for future in done:
                        finished(futures[future], future.result())
                _drain(queue, bars, last)
            except BaseException:
                _kill_workers(pool)   # Ctrl-C, a worker's error: nothing of this run goes on
                pool.shutdown(wait=False, cancel_futures=True)
                raise
            pool.shutdown()
    finally:
        for b in reversed(list(bars.values())):
            b.close()
    return [results[i] for i in range(len(plans))]


def _start_worker(queue: Any, parent_pid: int) -> None:
    """A worker's start: it dies with `parent_pid` (the pool's creator, passed in: a
    worker forked just as its parent was killed would read init's pid from getppid()),
    leaves Ctrl-C to the parent and keeps the queue it reports progress to."""
    global _reports
    die_with_parent(parent_pid)
    ignore_interrupts()
    _reports = queue


def _run(task: Callable[..., Any], plan: Any, names: Sequence[str]) -> Any:
    return task(plan, **{f"on_{name}": _Reporter(name) for name in names})


@dataclass(frozen=True)
class _Reporter:
    """In a worker: `on_<name>(n)` puts (name, n) on the parent's queue."""

    name: str

    def __call__(self, n: int) -> None:
        if n:
            _reports.put((self.name, n))


def _kill_workers(pool: ProcessPoolExecutor) -> None:
    """SIGKILL the pool's workers and whatever they started, and wait for them: a worker
    mid-task would otherwise finish its dataset. Only this pool's (CPython keeps them in
    `_processes`): other children of this process (a test's dask cluster) are not ours."""
    workers = list((getattr(pool, "_processes", None) or {}).values())
    procs = []
    for worker in workers:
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
    # A worker is reaped by its own multiprocessing handle, never by psutil: a worker reaped
    # behind the executor's back reads as alive to it for ever (waitpid's ECHILD), and its
    # manager thread then blocks the interpreter's exit.
    for worker in workers:
        worker.join(timeout=5)
    worker_pids = {w.pid for w in workers}
    psutil.wait_procs([p for p in procs if p.pid not in worker_pids], timeout=5)


def _drain(queue: Any, bars: dict[str, tqdm], last: tqdm | None) -> None:
    """Move the counts the workers have reported so far onto their bars."""
    while True:
        try:
            name, n = queue.get_nowait()
        except Empty:
            return
        _advance(bars[name], bars[name] is not last, n)


def _advance(bar: tqdm, close_at_total: bool, n: int) -> None:
    """`n` more units on `bar`; with `close_at_total`, closed once it reaches its total (its
    last line then says when that phase ended, not when the run did). The bar that counts
    the datasets finished stays open until the last one's result is back."""
    bar.update(n)
    if close_at_total and bar.total and bar.n >= bar.total:
        bar.close()
