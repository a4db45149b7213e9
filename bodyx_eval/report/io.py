"""Atomic writes for the report: a reader (or an interrupted run) never sees half a file."""
from __future__ import annotations

import os
from pathlib import Path

import pandas as pd
from matplotlib.figure import Figure

from bodyx.files import atomic_path
from bodyx_eval.errors import BodyxError


def check_report_dir(out: Path, option: str = "--out") -> Path:
    """Refuse, before any frame is read, a report directory that cannot be one: a file, a
    dataset directory (its manifest.json beside a report's files), or a place this
    process cannot write. Creates the directory; one BodyxError line otherwise."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise BodyxError(f"{option} {out}: exists and is not a directory; expected a report directory")
    if (out / "manifest.json").is_file():
        raise BodyxError(f"{option} {out}: is a dataset directory (it has manifest.json); "
                         f"write the report elsewhere, e.g. reports/NAME")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise BodyxError(f"{option} {out}: cannot write there ({exc.strerror})") from None
    return out


def write_text(path: Path, text: str) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return path


def write_csv(path: Path, frame: pd.DataFrame) -> Path:
    with atomic_path(path) as tmp:
        frame.to_csv(tmp, index=False)
    return path


def save_figure(fig: Figure, path: Path, dpi: int = 110) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi, bbox_inches="tight")
    return path
