"""How a generation run's processes live and die: workers never outlive the run, Ctrl-C
is the parent's alone, and one live run at a time owns a dataset directory.

- workers call `bodyx.lifecycle.die_with_parent` and `ignore_interrupts` first (shared
  with the evaluator's pools; see there).
- `DatasetLock`: an exclusive `flock` on `<out>/.lock` held for the run. A second live
  run on the same directory is refused in one line; a dead run's lock dies with it (the
  kernel releases it), so its leftovers (`*.tmp`) can be removed safely by the next run.
"""
from __future__ import annotations

import fcntl
import os
from pathlib import Path
from types import TracebackType

LOCK = ".lock"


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
