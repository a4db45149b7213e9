"""Shared fixtures: small datasets generated for real with the bodyx-generate CLI."""
from __future__ import annotations

import fcntl
import json
import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def interruptible() -> None:
    """In the child, before exec: Ctrl-C back to its default. A shell starts background jobs
    with SIGINT ignored, and Python keeps an ignored SIGINT ignored: run that way (`cmd &`,
    nohup) the run under test would never see the Ctrl-C this test sends."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def ctrl_c(proc: subprocess.Popen, timeout: float, what: str) -> tuple[str, str]:
    """A terminal's Ctrl-C (SIGINT to the whole process group `proc` leads), then its output;
    the group SIGKILLed and the test failed if it has not stopped within `timeout` s."""
    os.killpg(proc.pid, signal.SIGINT)
    try:
        return proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        pytest.fail(f"Ctrl-C did not stop {what} within {timeout:g} s")


def run_generate(*args: str, check: bool = True, **kw) -> subprocess.CompletedProcess:
    """Run the generator CLI as a user would (a subprocess of this interpreter)."""
    cmd = [sys.executable, "-m", "generate.cli", "--quiet", *args]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env={**os.environ}, **kw)
    if check and proc.returncode != 0:
        raise AssertionError(f"bodyx-generate failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    return proc


def generate_dataset(*args: str) -> Path:
    """Generate in this process (`bodyx-generate`'s own `main`, one worker, so no pool: the
    same bytes as the command, without a fresh interpreter's start-up), for tests that need
    a dataset, not the process boundary; returns the `--out` path."""
    from generate.cli import main
    code = main(["--quiet", *args])
    if code != 0:
        raise AssertionError(f"bodyx-generate {' '.join(args)} exited {code}")
    return Path(args[list(args).index("--out") + 1])


def run_root(tmp_path_factory) -> Path:
    """A directory every process of this test run shares: pytest's base temporary directory,
    or with pytest-xdist (`make test` runs `-n`) the parent of the workers' own ones."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


def built_once(tmp_path_factory, name: str, build: Callable[[Path], object]) -> Path:
    """`build(path)` once per test run, whichever xdist worker asks first: the others wait on
    a lock, then read the same files, so what is built must be read-only to its tests (and a
    module fixture imported by several test files is built once, not once a file). A `.done`
    marker says it is whole, so what a worker left half-built is built again."""
    root = run_root(tmp_path_factory) / "built-once"
    root.mkdir(exist_ok=True)
    out, done = root / name, root / f"{name}.done"
    with open(root / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.exists():
            if out.is_dir():
                shutil.rmtree(out)
            out.unlink(missing_ok=True)
            build(out)
            done.touch()
    return out


def shared_dataset(tmp_path_factory, name: str, *args: str) -> Path:
    """`generate_dataset(*args)` into a directory `name`, once per test run (`built_once`)."""
    return built_once(tmp_path_factory, name, lambda out: generate_dataset(*args, "--out", str(out)))


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory) -> Path:
    """The `tiny` preset, seed 0: 3 episodes x 40 frames of 96x72 stereo (read-only: don't modify)."""
    return shared_dataset(tmp_path_factory, "tiny", "--preset", "tiny", "--seed", "0")


@pytest.fixture
def copy(tiny_dataset, tmp_path) -> Path:
    """A private copy of the tiny dataset, to break."""
    return Path(shutil.copytree(tiny_dataset, tmp_path / "copy"))


@pytest.fixture
def two_links(tiny_dataset, tmp_path) -> list[Path]:
    """Two names (symlinks) for the tiny dataset: the evaluator's pool runs one worker per
    dataset, so two of them start a pool of two without rendering a second dataset."""
    links = []
    for name in ("a", "b"):
        link = tmp_path / name
        link.symlink_to(tiny_dataset, target_is_directory=True)
        links.append(link)
    return links


def edit_manifest(root: Path, change) -> None:
    path = root / "manifest.json"
    manifest = json.loads(path.read_text())
    change(manifest)
    path.write_text(json.dumps(manifest))
