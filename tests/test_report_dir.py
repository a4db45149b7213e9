"""A report directory that cannot be one is refused in one line, exit 2, before any
frame is read (`bodyx-eval ablate` and `bodyx-eval dense`); one that fills up mid-run
loses nothing that was finished."""
from __future__ import annotations

import resource
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from bodyx_eval.cli import main

REPO = Path(__file__).resolve().parents[1]


def _fails(command: str, args: list[str], capsys) -> str:
    assert main([command, *args]) == 2
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith(f"bodyx-eval {command}: error: ")]
    assert len(errors) == 1 and not any("%|" in ln for ln in lines), lines   # no progress bar: nothing read
    return errors[0]


@pytest.mark.parametrize("command", ["ablate", "dense"])
def test_out_is_a_file(command, tiny_dataset, tmp_path, capsys):
    target = tmp_path / "a-file"
    target.write_text("keep me")
    line = _fails(command, [str(tiny_dataset), "--out", str(target)], capsys)
    assert "exists and is not a directory" in line and target.read_text() == "keep me"


@pytest.mark.parametrize("command", ["ablate", "dense"])
def test_out_is_a_dataset_directory(command, tiny_dataset, capsys):
    before = sorted(p.name for p in tiny_dataset.iterdir())
    line = _fails(command, [str(tiny_dataset), "--out", str(tiny_dataset)], capsys)
    assert "is a dataset directory" in line
    assert sorted(p.name for p in tiny_dataset.iterdir()) == before


@pytest.mark.parametrize("command", ["ablate", "dense"])
def test_out_cannot_be_written(command, tiny_dataset, tmp_path, capsys):
    blocker = tmp_path / "blocker"
    blocker.write_text("")
    line = _fails(command, [str(tiny_dataset), "--out", str(blocker / "report")], capsys)   # under a file
    assert "cannot write there" in line


@pytest.mark.integration   # a full disk
def test_a_full_disk_is_one_line_keeps_finished_caches_and_resumes(tiny_dataset, tmp_path):
    """A real write failure in the middle of `ablate` (RLIMIT_FSIZE: a file over 200 kB
    fails with EFBIG, as a full disk fails with ENOSPC; the cell table is ~20 kB, the CSV
    ~1 MB): exit 1 with one error line and no traceback, no half-written report under its
    final name, the finished cell table kept; the rerun uses it and completes."""
    def limit_file_size() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)   # EFBIG from write() instead of a signal
        resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, 200_000))

    out = tmp_path / "report"
    cmd = [sys.executable, "-m", "bodyx_eval.cli", "ablate", str(tiny_dataset), "--out", str(out), "--workers", "1",
           "--quantizer", '{"name": "grid", "bins": [4, 3]}', "--figures", "none"]
    failed = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, preexec_fn=limit_file_size, timeout=600)
    errors = [ln for ln in failed.stderr.splitlines() if "error" in ln.lower() or "Traceback" in ln]
    assert failed.returncode == 1 and len(errors) == 1, failed.stderr
    assert errors[0].startswith("bodyx-eval ablate: error: ") and "File too large" in errors[0]
    assert not (out / "ablation.csv").exists() and not list(out.rglob("*.tmp*"))
    tables = list((out / "cache").glob("*.npz"))
    assert len(tables) == 1
    built = tables[0].stat().st_mtime_ns
    rerun = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert rerun.returncode == 0, rerun.stderr
    assert tables[0].stat().st_mtime_ns == built and (out / "ablation.csv").stat().st_size > 200_000
