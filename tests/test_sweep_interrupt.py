"""Ctrl-C of a real `bodyx-sweep` on a LocalCluster, sent as a terminal sends it (SIGINT
to the whole process group): exit 130 with the resume line, no traceback from the
driver, a nanny, a worker or a render process, and no process of the sweep left.
How fast it exits is measured by benchmarks/sweep_interrupt.py, not asserted here."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from bodyx_sweep.store import episodes_rendered
from generate.manifest import PROGRESS
from tests.conftest import ROOT, interruptible

pytestmark = pytest.mark.integration   # Ctrl-C of a sweep and its cluster, in subprocesses

SPEC = (ROOT / "tests/data/tiny-lattice-sweep.toml").read_text()


def rendering(store: Path) -> bool:
    """The generator has written its first progress record: its render pool is starting."""
    return any(store.glob(f"*/{PROGRESS}"))


def one_episode_done(store: Path) -> bool:
    """An episode is finished and the render pool is busy with the next."""
    return any(episodes_rendered(d) >= 1 for d in store.glob("tiny-*"))


def in_session(sid: int) -> list[psutil.Process]:
    """Live (not zombie) processes of session `sid`: the sweep and all it started."""
    found = []
    for process in psutil.process_iter():
        try:
            if os.getsid(process.pid) == sid and process.status() != psutil.STATUS_ZOMBIE:
                found.append(process)
        except (ProcessLookupError, PermissionError, psutil.Error):
            continue
    return found


@pytest.mark.parametrize("moment", [rendering, one_episode_done], ids=["render-pool-starting", "mid-render"])
def test_ctrl_c_exits_130_without_a_traceback_and_leaves_no_process(tmp_path, moment):
    spec, store = tmp_path / "spec.toml", tmp_path / "store"
    spec.write_text(SPEC)
    proc = subprocess.Popen([sys.executable, "-m", "bodyx_sweep.cli", str(spec), "--out", str(tmp_path / "out"),
                             "--datasets", str(store), "--workers", "1"], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, start_new_session=True, preexec_fn=interruptible)
    try:
        deadline = time.monotonic() + 300
        while not moment(store) and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert proc.poll() is None and moment(store), "the sweep never reached the moment to interrupt"
        started = [p for p in psutil.Process(proc.pid).children(recursive=True)]
        assert started, "a LocalCluster sweep runs its tasks in worker processes"
        os.killpg(proc.pid, signal.SIGINT)   # what the terminal does on Ctrl-C
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err[-3000:]
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err[-3000:]
    assert err.rstrip().splitlines()[-1].startswith("bodyx-sweep: interrupted"), err[-3000:]
    deadline = time.monotonic() + 30   # killed processes are gone once their parents or init reap them
    while (left := in_session(proc.pid)) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not left, [p.cmdline() for p in left]
    assert not [p for p in started if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]


def test_a_tasks_bad_input_error_on_the_cluster_is_one_line_and_leaves_no_process(tmp_path):
    """A task that finds its input unusable only once the data exists (here: free postures
    visit no lattice cell often enough, known only after rendering) fails on a worker;
    the driver says so in one line, exit 2, with no worker log or traceback, and the
    workers are stopped. The dashboard line shows the error came from a task on the
    cluster, not from the spec's checks before any task."""
    spec = tmp_path / "free-postures.toml"
    spec.write_text('preset = "tiny"\nseeds = 1\n[set]\nframes_per_episode = 40\n[evaluate]\nclassifiers = ["paper"]\n')
    proc = subprocess.Popen([sys.executable, "-m", "bodyx_sweep.cli", "--quiet", str(spec), "--out",
                             str(tmp_path / "out"), "--datasets", str(tmp_path / "store"), "--workers", "1"],
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=interruptible)
    try:
        _, err = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    lines = err.strip().splitlines()
    assert proc.returncode == 2, err[-3000:]
    assert "Dask dashboard" in err and "Traceback" not in err, err[-3000:]
    assert lines[-1].startswith("bodyx-sweep: error: ") and "min_visits" in lines[-1], lines
    assert [line for line in lines if not line.startswith("bodyx-sweep: ")] == [], lines
    deadline = time.monotonic() + 30
    while (left := in_session(proc.pid)) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not left, [p.cmdline() for p in left]
