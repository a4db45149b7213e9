"""The generator's processes under faults (real runs of the CLI): a killed parent leaves
no worker behind, Ctrl-C stops it at once with exit 130 and no traceback, and a second
live run on the same directory is refused while a dead run's directory is resumable."""
from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from conftest import ROOT, ctrl_c, interruptible, run_generate

pytestmark = pytest.mark.integration   # kills and full disks of the generator, in subprocesses

# Long enough that a run which ignored the signal could not finish before the checks'
# deadlines (tiny frames render at roughly 100-200 per second here).
LONG = ("--preset", "tiny", "--seed", "0", "--set", "frames_per_episode=3000", "--workers", "2")


def start(out: Path, *extra: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "generate.cli", "--quiet", *LONG, "--out", str(out), *extra]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=interruptible)


def wait_rendering(proc: subprocess.Popen, out: Path, workers: int = 2) -> list[psutil.Process]:
    """Wait until the run writes shards with its workers up; its processes, parent first."""
    deadline = time.time() + 120
    while time.time() < deadline:
        assert proc.poll() is None, proc.stderr.read()
        family = [psutil.Process(proc.pid), *psutil.Process(proc.pid).children(recursive=True)]
        if list(out.glob("frames/*.tmp")) and len(family) >= 1 + 2 * workers:   # workers + their encoders
            return family
        time.sleep(0.05)
    pytest.fail("the generator did not start rendering in time")


def gone(processes: list[psutil.Process], timeout: float = 15.0) -> list[psutil.Process]:
    """The processes still alive after `timeout` seconds (zombies count as gone)."""
    _, alive = psutil.wait_procs(processes, timeout=timeout)
    return [p for p in alive if p.status() != psutil.STATUS_ZOMBIE]


def test_a_killed_parent_leaves_no_worker_and_its_directory_resumes(tmp_path):
    """(Resuming to byte-identical shards: test_generate_cli.test_resume_after_kill_mid_episode.)"""
    out = tmp_path / "killed"
    proc = start(out)
    family = wait_rendering(proc, out)
    os.kill(proc.pid, signal.SIGKILL)   # the parent alone, as an OOM killer or `kill -9` would
    proc.wait()
    left = gone(family[1:])
    assert not left, f"orphaned: {[(p.pid, p.cmdline()) for p in left]}"
    assert not (out / "manifest.json").exists()
    # The dead run's lock and .tmp leftovers do not stand in a new run's way (resuming this
    # long run to its end would take minutes: it is stopped once it renders again).
    proc = start(out, "--resume")
    try:
        wait_rendering(proc, out)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def test_ctrl_c_stops_the_run_with_130_and_no_traceback(tmp_path):
    out = tmp_path / "interrupted"
    proc = start(out)
    family = wait_rendering(proc, out)
    _, stderr = ctrl_c(proc, 20, "the generator")
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr
    assert "interrupted; run again with --resume" in stderr
    assert not gone(family[1:], timeout=5.0)
    assert not (out / "manifest.json").exists()


def test_a_second_live_run_is_refused_in_one_line(tmp_path):
    out = tmp_path / "busy"
    proc = start(out)
    try:
        wait_rendering(proc, out)
        second = run_generate(*LONG, "--out", str(out), "--resume", check=False)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert second.returncode == 2, second.stderr
    lines = [ln for ln in second.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and f"another live run (pid {proc.pid})" in lines[0], second.stderr
    assert list(out.glob("frames/*.tmp")), "the refused run must not touch the live run's files"


def test_a_write_failure_is_one_line_loses_nothing_and_resumes(tiny_dataset, tmp_path):
    """A real write failure (RLIMIT_FSIZE: every shard larger than 400 kB fails with EFBIG,
    as a full disk fails with ENOSPC): exit 1 with one line, no traceback, no shard under
    its final name that the resume record does not list; then --resume finishes the run
    to the same bytes as an uninterrupted one."""
    def limit_file_size() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)   # EFBIG from write() instead of a signal
        resource.setrlimit(resource.RLIMIT_FSIZE, (400_000, 400_000))

    out = tmp_path / "full"
    cmd = [sys.executable, "-m", "generate.cli", "--quiet", "--preset", "tiny", "--seed", "0", "--out", str(out)]
    failed = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, preexec_fn=limit_file_size, timeout=300)
    lines = [ln for ln in failed.stderr.splitlines() if ln.strip()]
    assert failed.returncode == 1 and len(lines) == 1, failed.stderr
    assert "File too large" in lines[0] and "--resume" in lines[0]
    record = json.loads((out / ".progress.json").read_text())
    listed = {s["path"] for e in record["episodes"].values() for s in e["shards"]}
    assert {str(p.relative_to(out)) for p in out.glob("frames/*.parquet")} <= listed
    run_generate("--preset", "tiny", "--seed", "0", "--out", str(out), "--resume")
    mine = json.loads((out / "manifest.json").read_text())["shards"]
    reference = json.loads((tiny_dataset / "manifest.json").read_text())["shards"]
    assert [s["sha256"] for s in mine] == [s["sha256"] for s in reference]
