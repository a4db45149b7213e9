"""Atomic writes (`bodyx.files.atomic_path`): a failed write leaves the old file and no
temporary; two processes never share a temporary name."""
from __future__ import annotations

import multiprocessing as mp
from pathlib import Path

import pytest

from bodyx.files import atomic_path


def test_a_finished_block_replaces_the_file(tmp_path):
    target = tmp_path / "sub" / "report.md"
    with atomic_path(target) as tmp:
        assert tmp.parent == target.parent and not target.exists()
        tmp.write_text("new")
    assert target.read_text() == "new" and list(target.parent.iterdir()) == [target]


def test_a_failed_block_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "report.md"
    target.write_text("old")
    with pytest.raises(OSError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise OSError(28, "No space left on device")
    assert target.read_text() == "old" and list(tmp_path.iterdir()) == [target]


def _temporary_name(target: Path, queue) -> None:
    with atomic_path(target) as tmp:
        queue.put(tmp.name)
        tmp.write_text("x")


def test_two_processes_get_different_temporary_names(tmp_path):
    ctx = mp.get_context("fork")
    queue = ctx.Queue()
    workers = [ctx.Process(target=_temporary_name, args=(tmp_path / "table.npz", queue)) for _ in range(2)]
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    names = {queue.get(timeout=10), queue.get(timeout=10)}
    assert len(names) == 2 and all(n.endswith(".tmp") for n in names)
