"""Build one recording: the dataset's frames, optionally an evaluation report, and a layout.

Everything is checked before the first byte is sent (the dataset must open and pass its
checksums; the results folder must hold what a recording shows). A recording goes either
to a file (`build_recording`) or, as rerun's example scripts do, wherever rerun's script
options say (`stream_recording`: a spawned viewer, `--connect`, `--serve`, `--stdout`).
A file goes to a temporary name that replaces `out` only once rerun has flushed it, so a
failed or interrupted run never leaves a file that looks like a finished recording.
"""
from __future__ import annotations

import argparse
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import rerun as rr
import rerun.blueprint as rrb

from bodyx.files import atomic_path
from bodyx_eval.dataset import Dataset
from bodyx_eval.errors import BodyxError
from bodyx_eval.view import blueprint, dense, evaluation, frames, posture
from bodyx_eval.view.dense import DenseTrack, DenseView
from bodyx_eval.view.evaluation import Report
from bodyx_eval.view.posture import PostureGrid, PostureTrack

APPLICATION_ID = "bodyx_view"


@dataclass
class Source:
    """What one recording shows, checked and ready to send."""

    dataset: Dataset
    report: Report | None
    episodes: list[int] | None
    max_frames: int | None
    grid: PostureGrid | None
    dense: DenseView | None = None

    def blueprint(self) -> rrb.Blueprint:
        return blueprint.layout(self.report, self.grid, len(frames.mask_classes(self.dataset.parts)), self.dense)


def open_source(
    dataset_dir: str | Path,
    results: str | Path | None = None,
    max_frames: int | None = None,
    episodes: Iterable[int] | None = None,
) -> Source:
    """Open and check everything a recording needs; raises `BodyxError` for bad input."""
    if max_frames is not None and max_frames < 1:
        raise BodyxError(f"--max-frames {max_frames}: expected a positive number of frames")
    dataset = Dataset.open(dataset_dir)
    episodes = None if episodes is None else sorted(set(int(e) for e in episodes))
    if episodes is not None:
        unknown = sorted(set(episodes) - set(dataset.episodes))
        if unknown:
            raise BodyxError(f"{dataset.root}: no episode(s) {unknown}; the dataset has {dataset.episodes}")
    report, dense_view = _results(Path(results), dataset) if results is not None else (None, None)
    return Source(dataset, report, episodes, max_frames, posture.posture_grid(dataset, report), dense_view)


def _results(results: Path, dataset: Dataset) -> tuple[Report | None, DenseView | None]:
    """An ablation report (run.json) and/or a dense report (dense.json, here or in
    dense/): a report directory holds either or both; one is needed."""
    record = dense.find_record(results) if results.is_dir() else None
    if record is not None and not (results / "run.json").is_file():
        return None, dense.load_dense_view(record, dataset)
    report = evaluation.load_report(results, dataset)
    return report, None if record is None else dense.load_dense_view(record, dataset)


def log_source(rec: rr.RecordingStream, source: Source, voxel_m: float = 0.05, progress: bool = True) -> dict[str, int]:
    """Send everything `source` shows to `rec`; returns counts for the caller to print:
    frames sent and evaluation entities logged."""
    rec.send_recording_name(source.dataset.name)
    frames.log_static(rec, source.dataset)
    track = None
    if source.grid is not None:
        posture.log_static(rec, source.grid)
        track = PostureTrack(source.grid)
    logged = dense.log_static(rec, source.dense) if source.dense is not None else 0
    sent = frames.log_frames(rec, source.dataset, episodes=source.episodes, max_frames=source.max_frames,
                             voxel_m=voxel_m, progress=progress, posture=track,
                             dense=None if source.dense is None else DenseTrack(source.dense))  # fmt: skip
    logged += evaluation.log_report(rec, source.report) if source.report is not None else 0
    return {"frames": sent, "evaluation_entities": logged}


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
    if out.suffix != ".rrd":
        raise BodyxError(f"{out}: expected an output path ending in .rrd")
    if out.is_dir():
        raise BodyxError(f"{out}: is a directory; expected a recording file to write")
    try:   # the destination first: a recording that cannot be written is not worth reading a dataset for
        out.parent.mkdir(parents=True, exist_ok=True)
        probe = out.with_name(f".{out.name}.write-test-{os.getpid()}")
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise BodyxError(f"{out}: cannot write there ({exc.strerror})") from None
    source = open_source(dataset_dir, results=results, max_frames=max_frames, episodes=episodes)
    rec = rr.RecordingStream(APPLICATION_ID)
    with atomic_path(out) as tmp:
        try:
            rec.save(tmp, default_blueprint=source.blueprint())
            counts = log_source(rec, source, voxel_m=voxel_m, progress=progress)
            rec.flush()
        finally:
            rec.disconnect()
    return counts


def stream_recording(
    args: argparse.Namespace, source: Source, voxel_m: float = 0.05, progress: bool = True
) -> dict[str, int]:
    """Send `source` where rerun's script options in `args` say (`rr.script_add_args`),
    exactly as rerun's examples do; with `--serve` this keeps serving until Ctrl-C."""
    rec = rr.script_setup(args, APPLICATION_ID, default_blueprint=source.blueprint())
    counts = log_source(rec, source, voxel_m=voxel_m, progress=progress)
    rec.flush()
    rr.script_teardown(args)
    return counts
