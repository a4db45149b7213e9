"""How pool workers live and die, for the generator's and the evaluator's pools alike.

- `die_with_parent` (a worker's or encoder's first call): Linux's parent-death signal,
  so a worker whose parent is SIGKILLed is killed too instead of working on as an
  orphan (a pool cannot clean up after a parent that got no chance to run). Elsewhere it
  does nothing; there the pool's own shutdown is all there is.
- `ignore_interrupts`: the terminal sends Ctrl-C to the whole process group; workers
  ignore it, so the parent alone decides (it stops the pool and exits 130) and no worker
  prints a KeyboardInterrupt traceback.
"""
from __future__ import annotations

import ctypes
import os
import signal
import sys

PR_SET_PDEATHSIG = 1   # <linux/prctl.h>


def die_with_parent() -> None:
    """Ask the kernel to SIGKILL this process when its parent dies (Linux)."""
    if not sys.platform.startswith("linux"):
        return
    parent = os.getppid()
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG) failed")
    if os.getppid() != parent:   # the parent died before the signal was armed
        os._exit(1)


def ignore_interrupts() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
