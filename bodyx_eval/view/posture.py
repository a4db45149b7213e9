"""The robot's posture as a point on the posture-cell grid, frame by frame.

A time series of randomly drawn postures is a solid band; what a reader wants to know
is which posture cell the robot is in now, and how that relates to the cells the
evaluation judges. So the posture is drawn where the evaluator puts it: on the
quantizer's grid over the first two varying joints, in the coordinates of the
evaluation maps (one unit per cell; the first varying joint left to right, the second
top to bottom), so the view lines up with `evaluation/truth` and the variance maps.

    posture/grid       LineStrips2D, static: the cell borders
    posture/axes       Points2D, static: axis captions (joint names from the manifest)
    posture/key        Points2D, static: one line on what the two kinds of points are
    posture/current    Points2D per frame: the current posture
    posture/recent     Points2D per frame: the episode's previous few postures, fading

The grid is the report's own when the recording includes one (its table's quantizer),
else a default `grid` quantizer fitted on the whole dataset's joints, as `bodyx-eval
ablate` would fit it. The robot is never told which joints are pan and tilt and neither
is this module: it takes the varying joints the quantizer found; only the captions use
the manifest's joint names.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
import rerun as rr

from bodyx_eval.dataset import Dataset
from bodyx_eval.errors import BodyxError
from bodyx_eval.quantizer import GridQuantizer
from bodyx_eval.view import legend
from bodyx_eval.view.evaluation import Report

ROOT = "posture"
GRID, AXES, CURRENT, RECENT = f"{ROOT}/grid", f"{ROOT}/axes", f"{ROOT}/current", f"{ROOT}/recent"
KEY = f"{ROOT}/key"
RECENT_FRAMES = 6  # how many earlier postures of the episode stay visible
CURRENT_COLOUR = (0, 0, 0)  # black: no part's or judgement's colour, and it stands out on the grey grid
FADED_COLOUR = (120, 120, 120)  # what the recent postures fade towards
GRID_COLOUR = (110, 110, 110)
# Cells of room for the captions: rerun draws a label just below its anchor. Above the grid:
# the key (at the top) and the second joint's caption; below it: the first joint's.
ABOVE, BELOW = 3.4, 1.9
KEY_ANCHOR, AXIS_ANCHOR = 0.3 - ABOVE, -1.9


@dataclass(frozen=True)
class PostureGrid:
    """A grid over one or two joints: bin edges from `lower` to `upper`, `shape` bins each."""

    joints: tuple[int, ...]  # indices into the joint vector
    names: tuple[str, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    shape: tuple[int, ...]

    @property
    def columns(self) -> int:
        return self.shape[0]

    @property
    def rows(self) -> int:
        return self.shape[1] if len(self.shape) > 1 else 1

    def positions(self, joints: np.ndarray) -> np.ndarray:
        """(n, 2) grid coordinates of joint vectors: cell (c, r) spans [c, c+1] x [r, r+1]."""
        joints = np.asarray(joints, dtype=np.float64).reshape(len(joints), -1)
        xy = np.full((len(joints), 2), 0.5)
        for axis, joint in enumerate(self.joints):
            lo, hi, n = self.lower[axis], self.upper[axis], self.shape[axis]
            span = hi - lo if hi > lo else 1.0
            xy[:, axis] = np.clip((joints[:, joint] - lo) / span * n, 0.0, n)
        return xy

    def bounds(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """(x range, y range) that shows the grid and its captions."""
        return (-0.5, self.columns + 0.5), (-ABOVE, self.rows + BELOW)


def posture_grid(dataset: Dataset, report: Report | None) -> PostureGrid | None:
    """The grid the evaluation uses (see the module docstring); None if no joint varies."""
    config = report.table.quantizer if report is not None else {}
    if not (config.get("name") == "grid" and config.get("lower") is not None and config.get("grid_shape")):
        quantizer = GridQuantizer()
        try:
            quantizer.fit(dataset.joints())
        except BodyxError:
            return None  # nothing moves: there is no posture to show
        config = quantizer.config()
    joints = [int(j) for j in config["varying_joints"][:2]]
    names = dataset.joint_names
    return PostureGrid(
        joints=tuple(joints),
        names=tuple(names[j] if j < len(names) else f"joint {j}" for j in joints),
        lower=tuple(float(v) for v in config["lower"][:2]),
        upper=tuple(float(v) for v in config["upper"][:2]),
        shape=tuple(int(v) for v in config["grid_shape"][:2]),
    )


def log_static(rec: rr.RecordingStream, grid: PostureGrid) -> None:
    """The cell borders and the axis captions, once."""
    columns, rows = grid.columns, grid.rows
    strips = [[(x, 0.0), (x, float(rows))] for x in range(columns + 1)]
    strips += [[(0.0, y), (float(columns), y)] for y in range(rows + 1)]
    rec.log(GRID, rr.LineStrips2D(strips, colors=[GRID_COLOUR], radii=rr.Radius.ui_points(0.75), draw_order=10.0),
            static=True)
    captions = [_caption(grid, 0)] + ([_caption(grid, 1)] if len(grid.joints) > 1 else [])
    anchors = [(columns / 2, rows + 0.3), (columns / 2, AXIS_ANCHOR)][: len(captions)]
    rec.log(AXES, rr.Points2D(anchors, labels=captions, radii=rr.Radius.ui_points(0.1), colors=[GRID_COLOUR],
                              show_labels=True), static=True)  # fmt: skip
    legend.log_captions(rec, KEY, [(columns / 2, KEY_ANCHOR)], [key_text()])
    rec.log(CURRENT, rr.Points2D.from_fields(colors=[CURRENT_COLOUR], radii=rr.Radius.ui_points(8.0), draw_order=30.0),
            static=True)
    rec.log(RECENT, rr.Points2D.from_fields(radii=rr.Radius.ui_points(4.0), draw_order=25.0), static=True)


def _caption(grid: PostureGrid, axis: int) -> str:
    return legend.axis_caption(grid.names[axis], grid.lower[axis], grid.upper[axis], grid.shape[axis], axis)


def key_text() -> str:
    """The one line that says what the points are."""
    return f"black: the posture now · fading: its last {RECENT_FRAMES} in the episode"


class PostureTrack:
    """Sends the current and recent postures batch by batch, carrying the recent ones over."""

    def __init__(self, grid: PostureGrid) -> None:
        self.grid = grid
        self.recent: deque[np.ndarray] = deque(maxlen=RECENT_FRAMES)
        self.episode: int | None = None

    def send(
        self, rec: rr.RecordingStream, times: list[rr.TimeColumn], joints: np.ndarray, episodes: np.ndarray
    ) -> None:
        """The batch's postures (`joints`: (n, N) joint vectors, `episodes`: (n,) episode ids)."""
        positions = self.grid.positions(joints)
        rec.send_columns(CURRENT, times, rr.Points2D.columns(positions=positions))
        trails = []
        for position, episode in zip(positions, episodes):
            if episode != self.episode:
                self.recent.clear()
                self.episode = int(episode)
            trails.append(np.array(self.recent, dtype=np.float64).reshape(-1, 2))
            self.recent.append(position)
        counts = [len(t) for t in trails]
        rec.send_columns(RECENT, times, rr.Points2D.columns(
            positions=np.concatenate(trails), colors=np.concatenate([_fading(n) for n in counts]),
        ).partition(counts))  # fmt: skip


def _fading(n: int) -> np.ndarray:
    """(n, 3) colours from faded (oldest) to almost the current posture's (newest)."""
    weight = np.linspace(0.25, 0.75, n)[:, np.newaxis]
    return (np.array(FADED_COLOUR) * (1 - weight) + np.array(CURRENT_COLOUR) * weight).astype(np.uint8)
