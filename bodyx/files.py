"""Files written so that no reader, and no interrupted run, ever sees half of one."""
from __future__ import annotations

import hashlib
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_path(path: Path, suffix: str = ".tmp") -> Iterator[Path]:
    """A temporary name beside `path` for the block to write; renamed over `path` when the
    block ends, removed when it raises (a full disk leaves nothing behind).

    The name carries this process's id, so two processes writing the same file (two runs
    sharing a cache) never write into one temporary file; it ends in `suffix` (libraries
    such as numpy's `savez` append their own extension otherwise).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}{suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def sha256_file(path: Path) -> str:
    """The file's sha256 (hex), read in chunks: shards are hundreds of MB."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()
