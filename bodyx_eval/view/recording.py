"""Build one .rrd: the dataset's frames, optionally an evaluation report, and a layout.

Everything is checked before the first byte is written (the dataset must open and pass
its checksums; the results folder must hold what a recording shows), and the recording
goes to a temporary name that replaces `out` only once rerun has flushed it, so a failed
or interrupted run never leaves a file that looks like a finished recording.
"""
from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

import rerun as rr

from bodyx_eval.dataset import Dataset
from bodyx_eval.errors import BodyxError
from bodyx_eval.view import blueprint, evaluation, frames

APPLICATION_ID = "bodyx"


def build_recording(
    dataset_dir: str | Path,
    out: str | Path,
    results: str | Path | None = None,
    max_frames: int | None = None,
    episodes: Iterable[int] | None = None,
    voxel_m: float = 0.05,
    progress: bool = True,
) -> dict[str, int]:
    """Write a rerun recording of `dataset_dir` (and of the report in `results`) to `out`.

    Returns counts for the caller to print: frames sent and evaluation entities logged.
    Raises `BodyxError` for bad input, before anything is written.
    """
    out = Path(out)
    if max_frames is not None and max_frames < 1:
        raise BodyxError(f"--max-frames {max_frames}: expected a positive number of frames")
    if out.suffix != ".rrd":
        raise BodyxError(f"{out}: expected an output path ending in .rrd")
    dataset = Dataset.open(dataset_dir)
    episodes = None if episodes is None else sorted(set(int(e) for e in episodes))
    if episodes is not None:
        unknown = sorted(set(episodes) - set(dataset.episodes))
        if unknown:
            raise BodyxError(f"{dataset.root}: no episode(s) {unknown}; the dataset has {dataset.episodes}")
    report = evaluation.load_report(Path(results), dataset) if results is not None else None

    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    rec = rr.RecordingStream(APPLICATION_ID)
    try:
        rec.save(tmp, default_blueprint=blueprint.layout(report))
        rec.send_recording_name(dataset.name)
        frames.log_static(rec, dataset)
        sent = frames.log_frames(rec, dataset, episodes=episodes, max_frames=max_frames, voxel_m=voxel_m, progress=progress)
        logged = evaluation.log_report(rec, report) if report is not None else 0
        rec.flush()
        rec.disconnect()
        os.replace(tmp, out)
    except BaseException:
        rec.disconnect()
        tmp.unlink(missing_ok=True)
        raise
    return {"frames": sent, "evaluation_entities": logged}
