"""Build one recording: the dataset's frames, optionally an evaluation report, and a layout.

Everything is checked before the first byte is sent (the dataset must open and pass its
checksums; the results folder must hold what a recording shows). A report's rows are the
viewed dataset's by identity (bodyx_eval.view.match), and one line on stderr says which
were used. A dense report whose tables are not on disk (they sit in its git-ignored
cache, so a fresh clone lacks them) leaves the dense tab out, in one line, rather than
stopping the recording: the ablation report's tables are committed, the dense ones are
not, and the evaluation tab needs nothing else. A recording goes either
to a file (`build_recording`) or, as rerun's example scripts do, wherever rerun's script
options say (`stream_recording`: a spawned viewer, `--connect`, `--serve`, `--stdout`).
A file is written by this process, not by rerun: rerun's file sink writes into a pipe,
and a thread copies the pipe into a temporary file that replaces `out` only once rerun
has closed the sink and the bytes are on disk. A failed write (disk full, a file-size
limit: Python ignores SIGXFSZ, so it is an `OSError`) stops the recording at the next
logging call, is one line and exit 1, and leaves no file. Written directly, rerun's
writer thread would log the error, stop reading its bounded queue, and block the logging
thread for good.
"""
from __future__ import annotations

import argparse
import errno
import io
import os
import sys
import threading
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import rerun as rr
import rerun.blueprint as rrb

from bodyx.files import atomic_path
from bodyx_eval.dataset import Dataset
from bodyx_eval.errors import BodyxError
from bodyx_eval.view import blueprint, dense, evaluation, frames, posture
from bodyx_eval.view.dense import DenseDataMissing, DenseTrack, DenseView
from bodyx_eval.view.match import record_match
from bodyx_eval.view.evaluation import Report
from bodyx_eval.view.posture import PostureGrid, PostureTrack

APPLICATION_ID = "bodyx_view"
TABS = {"dataset": blueprint.DATASET_TAB, "evaluation": blueprint.EVALUATION_TAB, "dense": blueprint.DENSE_TAB}
"""--tab's choices -> the blueprint's tab names."""


def _stderr(line: str) -> None:
    print(line, file=sys.stderr)


@dataclass
class Source:
    """What one recording shows, checked and ready to send."""

    dataset: Dataset
    report: Report | None
    episodes: list[int] | None
    max_frames: int | None
    grid: PostureGrid | None
    dense: DenseView | None = None
    stride: int = 1
    tab: str = "dataset"          # a key of TABS: the tab the viewer opens on
    depth_range_m: tuple[float, float] = (0.0, 1.0)
    notes: list[str] = field(default_factory=list)   # said on stderr: which results, what was left out

    def blueprint(self) -> rrb.Blueprint:
        return blueprint.layout(self.report, self.grid, len(frames.mask_classes(self.dataset.parts)), self.dense,
                                active=TABS[self.tab], depth_range_m=self.depth_range_m)


def open_source(
    dataset_dir: str | Path,
    results: str | Path | None = None,
    max_frames: int | None = None,
    episodes: Iterable[int] | None = None,
    stride: int = 1,
    tab: str = "dataset",
    say: Callable[[str], None] = _stderr,
) -> Source:
    """Open and check everything a recording needs; raises `BodyxError` for bad input.
    `say` gets the lines about the results (which rows, what was left out)."""
    if max_frames is not None and max_frames < 1:
        raise BodyxError(f"--max-frames {max_frames}: expected a positive number of frames")
    if stride < 1:
        raise BodyxError(f"--stride {stride}: expected a positive number of frames")
    if tab not in TABS:
        raise BodyxError(f"--tab {tab}: expected one of {', '.join(TABS)}")
    if tab != "dataset" and results is None:
        raise BodyxError(f"--tab {tab}: the {TABS[tab]} tab shows a report; add --results REPORT_DIR")
    dataset = Dataset.open(dataset_dir)
    episodes = None if episodes is None else sorted(set(int(e) for e in episodes))
    if episodes is not None:
        unknown = sorted(set(episodes) - set(dataset.episodes))
        if unknown:
            raise BodyxError(f"{dataset.root}: no episode(s) {unknown}; the dataset has {dataset.episodes}")
    notes: list[str] = []
    report, dense_view = _results(Path(results), dataset, notes) if results is not None else (None, None)
    if tab == "evaluation" and report is None:
        raise BodyxError(f"--tab evaluation: {results} holds no ablation report (run.json of `bodyx-eval ablate`)")
    if tab == "dense" and dense_view is None:
        left_out = [n for n in notes if n.startswith("dense tab left out")]
        why = left_out[0].removeprefix("dense tab left out: ") if left_out \
            else f"{results} holds no dense report (dense.json)"
        raise BodyxError(f"--tab dense: {why}")
    for line in notes:
        say(line)
    return Source(dataset, report, episodes, max_frames, posture.posture_grid(dataset, report), dense_view,
                  stride=stride, tab=tab, depth_range_m=frames.depth_range_m(dataset, episodes), notes=notes)


def _results(results: Path, dataset: Dataset, notes: list[str]) -> tuple[Report | None, DenseView | None]:
    """An ablation report (run.json) and/or a dense report (dense.json, here or in
    dense/): a report directory holds either or both; one is needed. A dense report
    without its tables is left out, with a line in `notes` (also when it is all there
    is: the dataset tab is still worth recording)."""
    record = dense.find_record(results) if results.is_dir() else None
    report = None
    if record is None or (results / "run.json").is_file():
        report = evaluation.load_report(results, dataset)
        notes.append(record_match(results / "run.json", dataset).line(results))
    if record is None:
        return report, None
    try:
        view = dense.load_dense_view(record, dataset)
    except DenseDataMissing as exc:
        notes.append(f"dense tab left out: {exc}")
        return report, None
    if view.match is not None:
        notes.append(f"dense {view.match.line(record.parent)}")
    return report, view


def log_source(rec: rr.RecordingStream, source: Source, voxel_m: float = 0.05, progress: bool = True,
               encoded: bool = True) -> dict[str, int]:
    """Send everything `source` shows to `rec`; returns counts for the caller to print:
    frames sent and evaluation entities logged. `encoded` False logs the colour images
    decoded (rr.Image) instead of as the dataset's PNG bytes: only to measure what the
    encoding saves."""
    rec.send_recording_name(source.dataset.name)
    frames.log_static(rec, source.dataset, encoded=encoded, depth_range=source.depth_range_m)
    track = None
    if source.grid is not None:
        posture.log_static(rec, source.grid)
        track = PostureTrack(source.grid)
    logged = dense.log_static(rec, source.dense) if source.dense is not None else 0
    sent = frames.log_frames(rec, source.dataset, episodes=source.episodes, max_frames=source.max_frames,
                             voxel_m=voxel_m, progress=progress, posture=track,
                             dense=None if source.dense is None else DenseTrack(source.dense),
                             stride=source.stride, encoded=encoded)  # fmt: skip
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
    stride: int = 1,
    tab: str = "dataset",
    encoded: bool = True,
    say: Callable[[str], None] = _stderr,
) -> dict[str, int]:
    """Write a rerun recording of `dataset_dir` (and of the report in `results`) to `out`.

    Returns counts for the caller to print: frames sent and evaluation entities logged.
    Raises `BodyxError` for bad input, before anything is written. `stride` K keeps
    every K-th frame; `tab` is the tab the viewer opens on (a key of TABS).
    """
    out = Path(out)
    _check_destination(out)   # a recording that cannot be written is not worth reading a dataset for
    source = open_source(dataset_dir, results=results, max_frames=max_frames, episodes=episodes, stride=stride,
                         tab=tab, say=say)
    rec = rr.RecordingStream(APPLICATION_ID)
    # unbuffered: the copy writes whole chunks, and closing the file has nothing left to fail on
    with atomic_path(out) as tmp, open(tmp, "wb", buffering=0) as file:
        sink = PipedFile(rec, file, out)
        try:
            sink.start(source.blueprint())
            counts = log_source(sink, source, voxel_m=voxel_m, progress=progress,  # type: ignore[arg-type]
                                encoded=encoded)
        finally:
            sink.close()   # on every path: rerun's sink closed and the copy done before the file is
    return counts


def _check_destination(out: Path) -> None:
    """Refuse, before the dataset is read, a recording path nothing can be written to:
    not .rrd, a directory, or under a file or an unwritable directory. Creates nothing
    (a missing parent is made when the recording is written, as `ablate --out` does)."""
    if out.suffix != ".rrd":
        raise BodyxError(f"{out}: expected an output path ending in .rrd")
    if out.is_dir():
        raise BodyxError(f"{out}: is a directory; expected a recording file to write")
    existing = next(parent for parent in out.absolute().parents if parent.exists())
    if not existing.is_dir():
        raise BodyxError(f"{out}: cannot write there ({existing} is not a directory)")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise BodyxError(f"{out}: cannot write there (permission denied in {existing})")


class PipedFile:
    """rerun's file sink pointed at a pipe whose bytes this process copies into `file`.

    It offers what `log_source` calls (`log`, `send_columns`, `send_recording_name`) and
    raises, after the call in which the copy failed, an `OSError` naming `out`. After a
    failed write the copy goes on reading and dropping the bytes, so that rerun's writer
    never blocks on a full pipe and `close` returns.
    """

    def __init__(self, rec: rr.RecordingStream, file: io.RawIOBase, out: Path) -> None:
        self._rec, self._file, self._out = rec, file, out
        self._error: OSError | None = None
        read_end, self._write_end = os.pipe()
        self._copy = threading.Thread(target=self._copy_pipe, args=(read_end,), name="rrd-copy", daemon=True)
        self._copy.start()

    def start(self, layout: rrb.Blueprint) -> None:
        """Open rerun's sink on the pipe, with `layout` as the recording's default."""
        try:   # rerun opens its own descriptor of the write end (/dev/fd: Linux and macOS) before save returns
            self._rec.save(f"/dev/fd/{self._write_end}", default_blueprint=layout)
        finally:   # rerun's is then the only write end: its close is the copy's end of file
            os.close(self._write_end)

    def log(self, *args: Any, **kwargs: Any) -> None:
        self._rec.log(*args, **kwargs)
        self._check()

    def send_columns(self, *args: Any, **kwargs: Any) -> None:
        self._rec.send_columns(*args, **kwargs)
        self._check()

    def send_recording_name(self, name: str) -> None:
        self._rec.send_recording_name(name)
        self._check()

    def close(self) -> None:
        """Close rerun's sink (it sends its last batches and the footer), wait for the copy,
        and put the file on disk; raises the copy's `OSError`, if any."""
        self._rec.disconnect()
        self._copy.join()
        self._check()
        try:
            self._file.flush()
            os.fsync(self._file.fileno())
        except OSError as exc:
            raise self._failed(exc) from None

    def _copy_pipe(self, read_end: int) -> None:
        with open(read_end, "rb", buffering=0) as pipe:
            while chunk := pipe.read(1 << 20):
                if self._error is None:
                    try:
                        self._write_all(chunk)
                    except OSError as exc:
                        self._error = exc

    def _write_all(self, chunk: bytes) -> None:
        """An unbuffered write may be short (the last bytes under a size limit): the rest is
        written again, which then raises the limit's OSError."""
        view = memoryview(chunk)
        while view:
            written = self._file.write(view)
            if not written:   # a regular file blocks, never returns None; 0 would loop for ever
                raise OSError(errno.EIO, "the file took no bytes")
            view = view[written:]

    def _check(self) -> None:
        if self._error is not None:
            raise self._failed(self._error) from None

    def _failed(self, exc: OSError) -> OSError:
        return OSError(exc.errno, f"{self._out}: cannot write the recording ({exc.strerror}); no file was left")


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
