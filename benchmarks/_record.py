"""Where every benchmark's numbers go: one JSON file per benchmark under reports/bench/.

The README quotes only numbers that a committed file holds, so each record says how it was
made (the command line, when, on how many CPUs) beside what it measured, and is written
atomically (bodyx.files.atomic_path): a benchmark killed while writing leaves the
previous record, never half of one.
"""
from __future__ import annotations

import datetime
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from bodyx.files import atomic_path  # noqa: E402

BENCH = ROOT / "reports" / "bench"


def default_out(script: str) -> Path:
    """reports/bench/<the script's name>.json: one file per benchmark."""
    return BENCH / f"{Path(script).stem}.json"


def nproc() -> int:
    """The CPUs this process may run on (what `nproc` prints), not the machine's count."""
    return len(os.sched_getaffinity(0))


def relative(path: Path | str) -> str:
    """A path as the README cites it: relative to the repository when it is inside."""
    path = Path(path).resolve()
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def code_version() -> dict[str, Any]:
    """The commit measured, and whether tracked files differed from it (then the numbers are
    not that commit's alone)."""
    def git(*args: str) -> str:
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    return {"commit": git("rev-parse", "HEAD"), "clean": not git("status", "--porcelain", "--untracked-files=no")}


def write_record(out: Path, results: dict[str, Any]) -> Path:
    """Write `results` with the code's commit, the command line, a UTC timestamp and nproc to
    `out`, atomically."""
    record = {
        **code_version(),
        **results,
        "command": " ".join(["python", relative(sys.argv[0]), *sys.argv[1:]]),
        "utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "nproc": nproc(),
    }
    with atomic_path(out) as tmp:
        tmp.write_text(json.dumps(record, indent=2) + "\n")
    print(f"  wrote {relative(out)}")
    return out
