"""No orphan, ever: a parent SIGKILLed while its pool is starting up leaves no process
behind (real runs of the CLIs, real SIGKILLs), and a directory it leaves resumes.

The window under test is the pool's start-up: a spawned generator worker spends seconds
importing before its initializer arms the parent-death signal, and a worker (or encoder)
whose parent died in that time has already been re-parented, so it must learn of the
death from the pid its parent passed in (bodyx.lifecycle.die_with_parent). Kills at
random later moments are benchmarks/kill_resume.py's (40 of each).

Every process a run starts is in the run's own session (`start_new_session=True`); a
process is counted as left behind if it is alive, and not a zombie, in that session
after the bounded wait, or if it was seen as a descendant of the run before the kill and
is still alive.
"""
from __future__ import annotations

import errno
import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import psutil
import pytest

from conftest import ROOT, run_generate

pytestmark = pytest.mark.integration   # kills: no process outlives its parent

# The brief's case: short enough to resume in a test, long enough (40 frames an episode,
# two episodes a worker) that no run finishes before a kill 1.5 s after its first worker.
START_UP = ("--preset", "tiny", "--seed", "0", "--episodes", "4", "--workers", "2")
SETTLE_S = 30.0   # how long the killed run's processes get to die (a bound, not a timing)


def session_members(sid: int) -> list[psutil.Process]:
    """Every live, non-zombie process in session `sid` (a run started in its own session)."""
    members = []
    for proc in psutil.process_iter():
        try:
            if os.getsid(proc.pid) == sid and proc.status() != psutil.STATUS_ZOMBIE:
                members.append(proc)
        except (ProcessLookupError, psutil.NoSuchProcess, PermissionError):
            continue
    return members


def descendants(pid: int) -> list[psutil.Process]:
    try:
        return psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []


def is_spawned(proc: psutil.Process) -> bool:
    """A multiprocessing `spawn` child (a generator worker), by its command line."""
    try:
        return "spawn_main" in " ".join(proc.cmdline())
    except psutil.Error:
        return False


def wait_for_children(proc: subprocess.Popen, want, timeout: float = 120.0) -> set[psutil.Process]:
    """Poll until some descendant of `proc` satisfies `want`; every descendant seen so far."""
    seen: set[psutil.Process] = set()
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            pytest.fail(f"the run ended (exit {proc.returncode}) before its pool started")
        children = descendants(proc.pid)
        seen.update(children)
        if any(want(c) for c in children):
            return seen
        time.sleep(0.01)
    pytest.fail("the run's pool did not start in time")


def kill_and_watch(proc: subprocess.Popen, seen: set[psutil.Process], delay: float,
                   before_kill: Callable[[], object] = lambda: None,
                   cut_short: Callable[[], bool] = lambda: False) -> dict:
    """Keep collecting `proc`'s descendants for `delay` seconds (or until `cut_short()`
    says the moment to kill has come), SIGKILL `proc` alone (as an OOM killer or `kill -9`
    would), then wait up to SETTLE_S for every process of the run to die. Returns what was
    seen (`before_kill`: what that callable said just before the kill, for the benchmark's
    record); `left` lists the survivors (then killed, so that one failing trial does not
    disturb the next)."""
    end = time.monotonic() + delay
    while time.monotonic() < end and not cut_short():
        seen.update(descendants(proc.pid))
        time.sleep(0.01)
    seen.update(descendants(proc.pid))
    state = before_kill()
    running = proc.poll() is None
    if running:
        os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + SETTLE_S
    while True:
        left = {p for p in seen if _alive(p)} | set(session_members(proc.pid))
        if not left or time.monotonic() > deadline:
            break
        time.sleep(0.1)
    report = {"running_at_kill": running, "before_kill": state, "seen": len(seen),
              "left": [(p.pid, _cmdline(p)) for p in left]}
    for p in left:
        try:
            p.kill()
        except psutil.NoSuchProcess:
            pass
    return report


def _alive(proc: psutil.Process) -> bool:
    try:
        return proc.is_running() and proc.status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def _cmdline(proc: psutil.Process) -> str:
    try:
        return " ".join(proc.cmdline())
    except psutil.Error:
        return "?"


def start_generate(out: Path, *extra: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "generate.cli", "--quiet", *START_UP, "--out", str(out), *extra]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)


def test_a_kill_in_the_generators_pool_start_up_leaves_no_process_and_resumes(tmp_path):
    """Four kills at seeded random moments 0-1.5 s after the first spawned worker appears
    (with die_with_parent reading getppid() itself, as at a0534e4, this test failed: one
    of the four kills left a worker rendering on); then the last run's directory resumes to the
    uninterrupted run's shards, with no `.tmp` left, and passes `verify`."""
    rng = random.Random(1338)
    reports = []
    for i in range(4):
        out = tmp_path / f"killed{i}"
        proc = start_generate(out)
        seen = wait_for_children(proc, is_spawned)
        reports.append(kill_and_watch(proc, seen, rng.uniform(0.0, 1.5)))
    assert all(r["running_at_kill"] for r in reports), reports   # every kill hit a live run
    assert not [r["left"] for r in reports if r["left"]], reports

    resumed = run_generate(*START_UP, "--out", str(out), "--resume", check=False, timeout=600)
    assert resumed.returncode == 0, resumed.stderr
    assert not list(out.rglob("*.tmp"))
    reference = tmp_path / "reference"
    run_generate(*START_UP, "--out", str(reference), timeout=600)
    assert _shards(out) == _shards(reference)
    verify = subprocess.run([sys.executable, "-m", "bodyx_eval.cli", "verify", str(out)], cwd=ROOT,
                            capture_output=True, text=True, timeout=300)
    assert verify.returncode == 0, verify.stdout + verify.stderr


def _shards(root: Path) -> dict[str, bytes]:
    return {str(f.relative_to(root)): f.read_bytes() for f in sorted((root / "frames").iterdir())}


def test_a_kill_in_the_evaluators_pool_start_up_leaves_no_process(two_links, tmp_path):
    """The evaluator's pool forks, so its start-up window is the moment between fork and
    the initializer: kills at seeded random moments 0-0.5 s after the first worker."""
    rng = random.Random(7)
    for i in range(3):
        cmd = [sys.executable, "-m", "bodyx_eval.cli", "ablate", *map(str, two_links),
               "--out", str(tmp_path / f"report{i}"), "--quantizer", '{"name": "grid", "bins": [4, 3]}',
               "--workers", "2", "--figures", "none", "--rebuild"]
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True)
        seen = wait_for_children(proc, lambda c: True)
        report = kill_and_watch(proc, seen, rng.uniform(0.0, 0.5))
        assert report["running_at_kill"] and not report["left"], report


def test_a_worker_whose_parent_is_gone_exits_at_its_start(tmp_path):
    """The check itself, with a real dead parent: a child whose parent has exited (so it
    is re-parented and getppid() names someone else) calls die_with_parent with the dead
    parent's pid, as a pool's late-starting worker does, and exits instead of carrying
    on (reading getppid() itself, it would have carried on)."""
    pid_file, marker = tmp_path / "pid", tmp_path / "carried-on"
    code = f"""
import os, time
from bodyx.lifecycle import die_with_parent
parent = os.getpid()         # what a pool passes its workers: its creator's pid
if os.fork():
    os._exit(0)              # the parent dies while its child is starting
open({str(pid_file)!r}, "w").write(str(os.getpid()))
while os.getppid() == parent:
    time.sleep(0.01)         # until re-parented
die_with_parent(parent)
open({str(marker)!r}, "w").close()
"""
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, timeout=60, check=True)
    deadline = time.monotonic() + 60
    while not pid_file.exists() or not pid_file.read_text():
        assert time.monotonic() < deadline, "the child never started"
        time.sleep(0.01)
    child = int(pid_file.read_text())
    while psutil.pid_exists(child) and psutil.Process(child).status() != psutil.STATUS_ZOMBIE:
        assert time.monotonic() < deadline, "the orphaned child neither exited nor went on"
        time.sleep(0.01)
    assert not marker.exists(), "a worker whose parent had died went on"


def test_a_directory_without_flock_is_refused_in_one_line(tmp_path):
    """No filesystem here lacks flock (ext4, tmpfs), so this is the one place flock is
    replaced: the real CLI runs in a subprocess whose fcntl.flock fails as an NFS mount
    without its lock daemon does (ENOLCK). One line naming the directory and why, exit 2
    (like an unwritable --out: another --out fixes it), no traceback, no frame written."""
    out = tmp_path / "nolock"
    code = f"""
import errno, fcntl, sys
def flock(fd, op):
    raise OSError(errno.ENOLCK, "No locks available")
fcntl.flock = flock
from generate.cli import main
sys.exit(main(["--quiet", "--preset", "tiny", "--out", {str(out)!r}]))
"""
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert str(out) in lines[0] and "does not support file locks" in lines[0], lines[0]
    assert os.strerror(errno.ENOLCK) in lines[0]
    assert not (out / "frames").exists() and not (out / ".lock").exists()


def _sigint_blocked() -> bool:
    import signal

    return signal.SIGINT in signal.pthread_sigmask(signal.SIG_BLOCK, [])


def test_workers_spawned_inside_the_block_start_with_ctrl_c_blocked_and_the_parent_loses_none():
    """A spawned worker imports for seconds before its initializer runs: started inside
    `children_ignore_interrupts` it has SIGINT blocked from its first instruction; outside
    it has not (the difference the block makes). A SIGINT sent to the parent inside the
    block is not lost: it arrives as KeyboardInterrupt when the block ends."""
    import multiprocessing
    import signal
    import threading
    from concurrent.futures import ProcessPoolExecutor

    from bodyx.lifecycle import children_ignore_interrupts

    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(1, mp_context=ctx) as pool:
        with children_ignore_interrupts():
            inside = pool.submit(_sigint_blocked)
        inside = inside.result(timeout=120)
    with ProcessPoolExecutor(1, mp_context=ctx) as pool:
        outside = pool.submit(_sigint_blocked).result(timeout=120)
    assert inside and not outside
    reached = []
    # Python's own handler, whatever this process inherited (a background job of a
    # non-interactive shell starts with SIGINT ignored)
    inherited = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            with children_ignore_interrupts():
                signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)   # to this thread, which blocks it
                reached.append("the block ran on")   # held back: nothing is raised inside the block
    finally:
        signal.signal(signal.SIGINT, inherited)
    assert reached and not _sigint_blocked()
