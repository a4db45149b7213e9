"""The content-addressed dataset store shared by every sweep.

A dataset's address is the sha256 of its fully resolved generator config (seed and
renderer included, since images differ between renderers), so two sweeps, or two points
of one sweep, that resolve to the same config share one dataset and it is rendered once.
The directory name is readable (`<preset>-seed<k>-<hash12>`); the hash is what decides.

Datasets made with `bodyx-generate` can be adopted: their manifest's config is resolved
again through today's config (fields added since take their defaults, which reproduce
what the generator did before they existed) and linked into the store under that address.
Cell tables are cached beside the datasets, under `cache/` (as `bodyx-eval ablate`
caches them under its report), keyed by `bodyx_eval.cells.cell_table_key`, so sweeps over
the same data share them too.

Two sweeps may share a store at once. Whatever writes or clears an entry (a dataset
directory, an adopted link, a cell table) first takes that entry's `StoreLock`: an
exclusive `flock` on `<store>/.locks/<name>.lock`. The lock file lives beside the entry,
not in it, so clearing or replacing the entry never drops the lock a waiter is queued
on; the lock files are never removed (an unlinked lock file would let a late waiter lock
a file nobody else sees). A second sweep that needs an entry another live run holds
waits for it (a poll, naming the holder), then finds it finished; a dead holder's lock
is released by the kernel, so the waiter takes over and resumes what is left.
"""
from __future__ import annotations

import fcntl
import hashlib
import json
import os
import socket
import time
from collections.abc import Callable
from pathlib import Path
from types import TracebackType

from bodyx_eval.errors import BodyxError
from generate.config import ConfigError, GeneratorConfig, build_config, flatten, to_dict
from generate.lifecycle import LOCK
from generate.manifest import MANIFEST, PROGRESS

LOCKS = ".locks"
POLL_SECONDS = 0.2   # how often a waiter tries a held lock again
Waiting = Callable[[float, str], None]   # (seconds waited so far, the holder's "pid N on HOST")


def dataset_key(cfg: GeneratorConfig) -> str:
    """The address of the dataset `cfg` makes: sha256 of the whole resolved config."""
    return hashlib.sha256(json.dumps(to_dict(cfg), sort_keys=True).encode()).hexdigest()


def dataset_name(cfg: GeneratorConfig) -> str:
    return f"{cfg.preset}-seed{cfg.seed}-{dataset_key(cfg)[:12]}"


def dataset_path(store: Path, cfg: GeneratorConfig) -> Path:
    return store / dataset_name(cfg)


def is_complete(path: Path) -> bool:
    """A dataset is finished when its manifest exists (the generator writes it last)."""
    return (path / MANIFEST).is_file()


def episodes_rendered(path: Path) -> int:
    """How many episodes a partly rendered dataset has finished (its progress record; 0 when
    there is none or it cannot be read): a rerun renders only the others."""
    try:
        return len(json.loads((path / PROGRESS).read_text())["episodes"])
    except (OSError, ValueError, KeyError, TypeError):
        return 0


class StoreLock:
    """`with StoreLock(store, name):` — this process's exclusive hold on the store entry
    `name` (see the module docstring). A held lock is waited for: it is tried every
    `POLL_SECONDS`, and `on_wait(seconds, holder)` hears of every try, so a caller can
    show progress; with `timeout` (seconds), a lock still held then raises BodyxError
    naming its holder. The holder is recorded in the lock file as "pid N on HOST"."""

    def __init__(self, store: Path, name: str, on_wait: Waiting | None = None,
                 timeout: float | None = None) -> None:
        self.path = Path(store) / LOCKS / f"{name}.lock"
        self.on_wait = on_wait
        self.timeout = timeout
        self.fd: int | None = None

    def __enter__(self) -> "StoreLock":
        store = self.path.parent.parent
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise BodyxError(f"--datasets '{store}': cannot create the lock file {self.path} "
                             f"({exc.strerror or exc})") from None
        start = time.monotonic()
        try:
            while True:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except OSError as exc:
                    if not isinstance(exc, BlockingIOError):   # no flock here: two sweeps could not share it
                        raise BodyxError(f"--datasets '{store}': its filesystem cannot lock {self.path} "
                                         f"({exc.strerror or exc}); a shared store needs flock") from None
                    waited = time.monotonic() - start
                    holder = os.pread(fd, 200, 0).decode(errors="replace").strip() or "another process"
                    if self.timeout is not None and waited >= self.timeout:
                        raise BodyxError(f"'{self.path.name[:-5]}' in store '{store}' is still "
                                         f"held by {holder} after {waited:.0f} s") from None
                    if self.on_wait is not None:
                        self.on_wait(waited, holder)
                    time.sleep(POLL_SECONDS)
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()}\n".encode(), 0)
        except BaseException:
            os.close(fd)
            raise
        self.fd = fd
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self.fd is not None:
            os.close(self.fd)   # releases the lock; the file stays (see the module docstring)
            self.fd = None


def written_by_live_run(dataset: Path) -> bool:
    """Whether a live generator holds the dataset's own lock (`generate.lifecycle.DatasetLock`):
    a `bodyx-generate --out` pointed into the store by hand takes no StoreLock, so a
    sweep holding one checks this too before it clears or resumes the directory."""
    try:
        fd = os.open(dataset / LOCK, os.O_RDONLY)
    except OSError:
        return False   # no lock file (a finished dataset keeps none): no live generator
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        return False
    except BlockingIOError:
        return True
    finally:
        os.close(fd)   # also releases the shared lock just taken


def manifest_config(dataset: Path) -> GeneratorConfig:
    """The config a finished dataset was made with, resolved through today's config, with
    `renderer` pinned to the renderer that actually drew it."""
    try:
        manifest = json.loads((dataset / MANIFEST).read_text())
        values = flatten(dict(manifest["config"]))
        renderer = manifest["pybullet"]["renderer"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise BodyxError(f"--adopt '{dataset}': not a finished bodyx dataset ({exc})") from None
    preset = values.pop("preset", "paper")
    values["renderer"] = renderer
    try:
        return build_config(preset, overrides=values)
    except ConfigError as exc:
        raise BodyxError(f"--adopt '{dataset}': its config does not resolve today ({exc})") from None


def adopt(dataset: Path, store: Path) -> Path:
    """Link a finished dataset into the store under its address; return the store path.
    An address that is already taken is left alone (its dataset is the same data)."""
    cfg = manifest_config(dataset)
    target = dataset_path(store, cfg)
    if target.exists():
        return target
    store.mkdir(parents=True, exist_ok=True)
    with StoreLock(store, target.name):   # a sweep rendering this address finishes first
        if not target.exists():
            tmp = target.with_name(target.name + ".link.tmp")
            tmp.unlink(missing_ok=True)
            tmp.symlink_to(os.path.relpath(dataset.resolve(), store.resolve()), target_is_directory=True)
            os.replace(tmp, target)
    return target
