"""How a generation run's processes live and die: workers never outlive the run, Ctrl-C
is the parent's alone, and one live run at a time owns a dataset directory.

- workers call `bodyx.lifecycle.die_with_parent` and `ignore_interrupts` first (shared
  with the evaluator's pools; see there).
- `DatasetLock`: an exclusive `flock` on `<out>/.lock` held for the run. A second live
  run on the same directory is refused in one line; a dead run's lock dies with it (the
  kernel releases it), so its leftovers (`*.tmp`) can be removed safely by the next run.
  A directory on a filesystem without `flock` is refused in one line, not run unlocked.
"""
from __future__ import annotations

import errno
import fcntl
import os
from pathlib import Path
from types import TracebackType

LOCK = ".lock"
# flock's errors that mean "this filesystem cannot lock", not "someone holds the lock".
NO_FLOCK = frozenset({errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOTSUP, errno.EINVAL})


class DatasetLock:
    """`with DatasetLock(out, busy):` — the run's exclusive hold on `out` (see the module
    docstring); raises `busy(message)`, one line naming `out`, if another live process
    holds it or if `out` cannot be locked at all (no lock file, no `flock` support). The
    generator passes its OutputError (exit 2, nothing written): like an unwritable
    `--out`, it is the directory the user chose that cannot be used as asked, and another
    choice of `--out` fixes it; it is not a failure in the middle of a run (exit 1)."""

    def __init__(self, out: Path, busy: type[Exception]) -> None:
        self.path = Path(out) / LOCK
        self.busy = busy
        self.fd: int | None = None

    def __enter__(self) -> "DatasetLock":
        out = self.path.parent
        created = not self.path.exists()   # a refused run removes a lock file it made
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise self.busy(f"--out '{out}': cannot create its lock file {LOCK} ({exc.strerror})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise self.busy(f"--out '{out}' is being written by another live run (pid {holder}); "
                            f"wait for it to finish or stop it, then --resume") from None
        except OSError as exc:
            os.close(fd)
            if created:
                self.path.unlink(missing_ok=True)
            raise self.busy(self.unlockable(out, exc)) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self.fd = fd
        return self

    @staticmethod
    def unlockable(out: Path, exc: OSError) -> str:
        """The one line for a directory that cannot be locked at all: on a filesystem
        without `flock` (an NFS mount without its lock daemon: ENOLCK; some FUSE and
        network filesystems: EOPNOTSUPP, EINVAL) running unlocked would let two runs
        write the same `.tmp` names and delete each other's, so the run is refused."""
        why = ("its filesystem does not support file locks" if exc.errno in NO_FLOCK
               else "it cannot be locked")
        return (f"--out '{out}': {why} (flock on {LOCK}: {exc.strerror or exc}); a run needs an exclusive "
                f"lock on its directory; choose an --out on a local filesystem")

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self.fd is not None:
            os.close(self.fd)   # releases the lock; the file stays (removing it would race a waiter)
            self.fd = None
