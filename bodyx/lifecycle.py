"""How pool workers live and die, for the generator's and the evaluator's pools alike.

- `die_with_parent(parent_pid)` (a worker's or encoder's first call, with the pid of the
  process that created the pool): Linux's parent-death signal, so a worker whose parent
  is SIGKILLed is killed too instead of working on as an orphan (a pool cannot clean up
  after a parent that got no chance to run), and a worker whose parent died before the
  signal was armed exits by itself. Elsewhere it does nothing; there the pool's own
  shutdown is all there is.
- `ignore_interrupts`: the terminal sends Ctrl-C to the whole process group; workers
  ignore it, so the parent alone decides (it stops the pool and exits 130) and no worker
  prints a KeyboardInterrupt traceback.
- `children_ignore_interrupts`: a spawned worker runs its imports for seconds before its
  initializer can call `ignore_interrupts`; processes started inside this block begin
  with SIGINT blocked (a signal mask survives fork and exec), so no Ctrl-C reaches one
  mid-import, while the parent's own Ctrl-C is only held back until the block ends.
"""
from __future__ import annotations

import ctypes
import os
import signal
import sys
from collections.abc import Iterator
from contextlib import contextmanager

PR_SET_PDEATHSIG = 1   # <linux/prctl.h>


def die_with_parent(parent_pid: int) -> None:
    """Ask the kernel to SIGKILL this process when its parent dies (Linux), and exit at
    once if `parent_pid` (the pool's creator, passed in by it) is already gone.

    The pid is the caller's, not `os.getppid()` read here: a worker whose parent died
    before this call (a spawned worker spends seconds importing before its initializer
    runs; a forked encoder is created while its worker may be killed) has already been
    re-parented to init or a subreaper, and `getppid()` would name that one, so a check
    against it would pass and the orphan would take the queued work and render on. The
    check comes after arming the signal: a parent that dies before it is seen here, one
    that dies after is the kernel's to signal; no moment is uncovered. Everything a
    worker does before this call (unpickling its arguments, importing modules) ends on
    its own, so nothing waits forever before the check.

    The kernel ties the signal to the *thread* that created the child: pools are created
    from a thread that outlives them (the main thread, or a Dask task thread blocked in
    the generator until the pool is gone)."""
    if not sys.platform.startswith("linux"):
        return
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG) failed")
    if os.getppid() != parent_pid:   # the parent died before the signal was armed
        os._exit(1)


def ignore_interrupts() -> None:
    """Leave Ctrl-C (sent to the whole process group) to the parent, which stops the pool."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextmanager
def children_ignore_interrupts() -> Iterator[None]:
    """Start processes inside this block with SIGINT blocked from their first instruction.

    The block blocks SIGINT in this thread; a process forked (and exec'd) here inherits
    the blocked mask, so a Ctrl-C never reaches a worker that is still importing, before
    its initializer has run `ignore_interrupts`. This process loses nothing: a Ctrl-C
    that arrives while the block runs (the few milliseconds of fork and exec, since a
    pool starts its workers as work is submitted) stays pending and is delivered, as
    KeyboardInterrupt, when the block ends. Where signal masks do not exist the block
    does nothing.
    """
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)
