"""The ablation's worker pool under faults (real runs of `bodyx-eval ablate`): Ctrl-C
stops it with exit 130, its message and no traceback; a SIGKILLed parent leaves no
worker behind (none blocked in futex_wait on a queue whose reader is gone); plugins
registered at run time reach the workers (an explicit start method)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from bodyx.registry import Registry
from bodyx_eval import pool
from bodyx_eval.errors import BodyxError
from conftest import ROOT, interruptible

pytestmark = pytest.mark.integration   # Ctrl-C of the evaluator's pool, in subprocesses

GRID = '{"name": "grid", "bins": [4, 3]}'


def start(datasets: list[Path], out: Path) -> subprocess.Popen:
    # every classifier, policy and normalization: long enough to be caught mid-run
    cmd = [sys.executable, "-m", "bodyx_eval.cli", "ablate", *map(str, datasets), "--out", str(out),
           "--quantizer", GRID, "--workers", "2", "--figures", "none", "--rebuild"]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=interruptible)


def wait_workers(proc: subprocess.Popen, n: int = 2) -> list[psutil.Process]:
    deadline = time.time() + 120
    while time.time() < deadline:
        assert proc.poll() is None, proc.communicate()
        children = psutil.Process(proc.pid).children(recursive=True)
        if len(children) >= n:
            time.sleep(1.0)   # the workers are past their start-up
            return psutil.Process(proc.pid).children(recursive=True)
        time.sleep(0.05)
    pytest.fail("ablate did not start its workers in time")


@pytest.mark.parametrize("to", ["group", "parent"])
def test_ctrl_c_stops_ablate_with_130_and_no_traceback(two_links, tmp_path, to):
    """SIGINT to the process group (a terminal's Ctrl-C) or to the parent alone (`kill -INT`,
    a supervisor): either way the run exits 130 and leaves no worker."""
    proc = start(two_links, tmp_path / "r")
    workers = wait_workers(proc)
    if to == "group":
        os.killpg(proc.pid, signal.SIGINT)
    else:
        os.kill(proc.pid, signal.SIGINT)
    started = time.time()
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130 and time.time() - started < 10
    assert "Traceback" not in err and "interrupted" in err.lower()
    _, alive = psutil.wait_procs(workers, timeout=5)
    assert not [p for p in alive if p.status() != psutil.STATUS_ZOMBIE]


def test_a_killed_ablate_leaves_no_worker(two_links, tmp_path):
    proc = start(two_links, tmp_path / "r")
    workers = wait_workers(proc)
    os.kill(proc.pid, signal.SIGKILL)    # the parent alone
    proc.wait()                          # not communicate(): an orphan would hold the pipes open
    _, alive = psutil.wait_procs(workers, timeout=15)
    left = [p for p in alive if p.status() != psutil.STATUS_ZOMBIE]
    assert not left, [(p.pid, p.cmdline()) for p in left]


def _report_frames(plan, on_frames):
    on_frames(plan)
    return (plan, os.getpid(), "late-plugin" in _RUNTIME_REGISTRY)


# a registry of its own (the real ones are bodyx.registry.Registry too), so that the
# plugin this test registers leaves the attributes other tests iterate over untouched
_RUNTIME_REGISTRY: Registry[type] = Registry("attribute", BodyxError, group="bodyx.test-pool")


def test_workers_see_what_was_registered_at_run_time_and_report_frames():
    @_RUNTIME_REGISTRY.register   # registered after import, before the pool starts
    class LatePlugin:
        name = "late-plugin"

    results = pool.map_datasets(_report_frames, [3, 4, 5], ["a", "b", "c"], [pool.Count("frames", "t", "frame", 12)],
                                workers=2, progress=False)
    assert [r[0] for r in results] == [3, 4, 5] and all(r[2] for r in results)
    assert {r[1] for r in results} - {os.getpid()}   # ran in worker processes
    assert pool.START_METHOD == "fork"
