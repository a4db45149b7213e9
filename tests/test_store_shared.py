"""Two sweeps sharing one dataset store at once, as real `bodyx-sweep` processes on the
`tiny` preset: a dataset one run holds is never deleted or rendered twice; the other
waits for it and reads what the first made (bodyx_sweep.store.StoreLock)."""
from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pandas as pd
import pytest

from bodyx.errors import InputError
from bodyx_sweep.runner import plan_sweep
from bodyx_sweep.spec import load_spec
from bodyx_sweep.store import LOCKS, StoreLock, dataset_path, is_complete
from generate.lifecycle import LOCK, DatasetLock
from generate.manifest import MANIFEST, PROGRESS
from generate.run import OutputError, resolve_renderer
from tests.conftest import ROOT

pytestmark = pytest.mark.integration   # concurrent sweeps sharing a store, in subprocesses

# One point, one seed: the two sweeps below share its one dataset and its one cell table.
# ([evaluate] is the file's last table: the two lines below extend it)
SPEC = (ROOT / "tests/data/tiny-lattice-sweep.toml").read_text() + """subsets = [["disparity"], ["luminance"]]
failure_policy = ["zero"]
"""
WAITING = "is being rendered by"   # the line a sweep prints while another run holds its dataset


def start(spec: Path, out: Path, store: Path, *extra: str) -> subprocess.Popen:
    """`bodyx-sweep` as a user starts it, in its own process (and session, so a failed
    test can kill its whole group)."""
    return subprocess.Popen([sys.executable, "-m", "bodyx_sweep.cli", "--quiet", str(spec), "--out", str(out),
                             "--datasets", str(store), *extra], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def finish(proc: subprocess.Popen, timeout: float = 600) -> str:
    """Wait for a started sweep; its stderr. It must have exited 0."""
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, 9)
        raise
    assert proc.returncode == 0, err[-3000:]
    return err


@pytest.fixture
def spec(tmp_path) -> Path:
    path = tmp_path / "shared.toml"
    path.write_text(SPEC)
    return path


def the_dataset(spec: Path, store: Path) -> Path:
    plan = plan_sweep(load_spec(spec), store, resolve_renderer("auto"))
    (gen, seed), = plan.datasets
    return dataset_path(store, gen.config(seed, plan.renderer))


def files(dataset: Path) -> dict[str, tuple[int, int]]:
    """(inode, mtime) of each file of the dataset but the generator's lock, which it removes
    after writing the manifest: a listing may fall between the two."""
    out = {}
    for path in dataset.iterdir():
        if path.name != LOCK:
            try:
                out[path.name] = (path.stat().st_ino, path.stat().st_mtime_ns)
            except FileNotFoundError:   # a temporary file renamed away while listing
                continue
    return out


def test_two_sweeps_started_together_render_the_shared_dataset_once(spec, tmp_path):
    """Both finish with exit 0 and equal rows; the dataset is rendered once: its manifest
    (and every file beside it) is the very file, same inode and mtime, from the moment it
    first appears to the end, and exactly one sweep said it waited for the other."""
    store = tmp_path / "store"
    dataset = the_dataset(spec, store)
    serial = start(spec, tmp_path / "a", store, "--serial")
    cluster = start(spec, tmp_path / "b", store, "--workers", "1")
    first: dict[str, tuple[int, int]] | None = None
    while serial.poll() is None or cluster.poll() is None:
        if first is None and is_complete(dataset):
            first = files(dataset)
        time.sleep(0.02)
    errors = [finish(serial), finish(cluster)]
    assert first is not None and MANIFEST in first
    assert files(dataset) == first
    assert sum(WAITING in e for e in errors) == 1, errors
    assert not any("Traceback" in e for e in errors), errors
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "a" / "sweep.csv"), pd.read_csv(tmp_path / "b" / "sweep.csv"))
    assert len(list((store / "cache").glob("*.npz"))) == 1   # one shared cell table, no stray temporary file
    assert not list((store / "cache").glob(".*"))


@pytest.mark.parametrize("holder", ["sweep", "bodyx-generate"])
def test_a_directory_another_run_holds_is_never_deleted(spec, tmp_path, holder):
    """The probe's race: a dataset directory in the window before the generator's first
    progress record (here: assets only) looks like a dead run's leftovers. While another
    live run holds it (a sweep: the dataset's StoreLock; a `bodyx-generate --out` into
    the store: only the directory's own DatasetLock), a sweep waits, saying so, and leaves
    it alone; once the holder lets go without finishing, the sweep clears it and renders."""
    store = tmp_path / "store"
    dataset = the_dataset(spec, store)
    dataset.mkdir(parents=True)
    (dataset / "robot.urdf").write_text("<robot/>")   # what a live run writes before its progress record
    lines: list[str] = []
    lock = StoreLock(store, dataset.name) if holder == "sweep" else DatasetLock(dataset, OutputError)
    named = f"pid {os.getpid()}" if holder == "sweep" else "a bodyx-generate run outside this sweep"
    with lock:
        proc = start(spec, tmp_path / "out", store, "--serial")
        reader = threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True)
        reader.start()
        deadline = time.monotonic() + 120
        while not any(WAITING in line for line in lines) and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert any(WAITING in line and named in line for line in lines), lines
        assert (dataset / "robot.urdf").read_text() == "<robot/>" and not (dataset / PROGRESS).exists()
    assert proc.wait(timeout=600) == 0, "".join(lines)[-3000:]
    reader.join(timeout=10)
    assert is_complete(dataset) and (dataset / "robot.urdf").read_text() != "<robot/>"
    assert (store / LOCKS / f"{dataset.name}.lock").is_file()   # the lock lives beside the directory


def test_a_held_lock_is_one_line_naming_its_holder_after_a_timeout(tmp_path):
    """Another process's StoreLock is respected (flock across processes), and a bounded
    wait ends in one line naming the holder's pid."""
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time\n"
                               "from bodyx_sweep.store import StoreLock\n"
                               f"with StoreLock({str(tmp_path)!r}, 'entry'):\n"
                               "    print('held', flush=True); sys.stdin.read()"],
                              cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        waits: list[float] = []
        with pytest.raises(InputError, match=f"held by pid {holder.pid} on "):
            with StoreLock(tmp_path, "entry", on_wait=lambda s, who: waits.append(s), timeout=0.5):
                pass
        assert waits and waits == sorted(waits)
    finally:
        holder.stdin.close()
        holder.wait(timeout=30)
    with StoreLock(tmp_path, "entry", timeout=0):   # released with its holder
        pass
