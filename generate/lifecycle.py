"""How a generation run's processes live and die: workers never outlive the run, Ctrl-C
is the parent's alone, and one live run at a time owns a dataset directory.

- `die_with_parent` (a worker's or encoder's first call): Linux's parent-death signal,
  so a worker whose parent is SIGKILLed is killed too instead of rendering on as an
  orphan (a pool cannot clean up after a parent that got no chance to run). Elsewhere it
  does nothing; there the pool's own shutdown is all there is.
- `ignore_interrupts`: the terminal sends Ctrl-C to the whole process group; workers
  ignore it, so the parent alone decides (it terminates the pool and exits 130) and no
  worker prints a KeyboardInterrupt traceback.
- `DatasetLock`: an exclusive `flock` on `<out>/.lock` held for the run. A second live
  run on the same directory is refused in one line; a dead run's lock dies with it (the
  kernel releases it), so its leftovers (`*.tmp`) can be removed safely by the next run.
"""
from __future__ import annotations

import ctypes
import fcntl
import os
import signal
import sys
from pathlib import Path
from types import TracebackType

PR_SET_PDEATHSIG = 1   # <linux/prctl.h>
LOCK = ".lock"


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


class DatasetLock:
    """`with DatasetLock(out):` — the run's exclusive hold on `out` (see the module
    docstring); raises `busy(message)` if another live process holds it."""

    def __init__(self, out: Path, busy: type[Exception]) -> None:
        self.path = Path(out) / LOCK
        self.busy = busy
        self.fd: int | None = None

    def __enter__(self) -> "DatasetLock":
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise self.busy(f"--out '{self.path.parent}' is being written by another live run (pid {holder}); "
                            f"wait for it to finish or stop it, then --resume") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self.fd = fd
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self.fd is not None:
            os.close(self.fd)   # releases the lock; the file stays (removing it would race a waiter)
            self.fd = None
