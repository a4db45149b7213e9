"""Ground truth per posture cell, from the left segmentation mask at the centre region.

The classifiers never see this; the metrics score against it. The paper had a human
mark the body cells on the mean-patch mosaic; the simulator's masks make it exact:

- a **visit** shows the robot when more than `visit_threshold` (default 1/2) of the
  centre region's pixels carry a robot part (mask value k > 0): "mostly robot";
- a cell's `body_share` is the share of its visits that show the robot;
- a cell **is body** when body_share > `cell_threshold` (default 1/2): most of the
  times the robot took that posture, it saw itself;
- its `dominant_part` is the robot part with the most centre-region pixels summed
  over all its visits (0 for cells that are not body), for per-part recall (fine vs
  coarse texture).

The centre region is the same one the attributes measure (CentreRegion), so the truth
refers to exactly the pixels the robot judged.
"""

from __future__ import annotations

import numpy as np

from bodyx_eval.attributes.base import CentreRegion
from bodyx_eval.errors import BodyxError

VISIT_THRESHOLD = 0.5
CELL_THRESHOLD = 0.5


class GroundTruthAccumulator:
    """Streams left masks into per-cell robot-visit counts and per-part pixel counts."""

    def __init__(self, n_cells: int, parts: dict[int, dict], visit_threshold: float = VISIT_THRESHOLD) -> None:
        self.n_values = max(parts, default=0) + 1  # mask values 0 (world) .. max part id
        self.known = np.zeros(self.n_values, dtype=bool)
        self.known[0] = True
        self.known[list(parts)] = True
        self.visit_threshold = visit_threshold
        self.visits = np.zeros(n_cells, dtype=np.int64)
        self.robot_visits = np.zeros(n_cells, dtype=np.int64)
        self.part_pixels = np.zeros((n_cells, self.n_values), dtype=np.int64)

    def update(self, cell: int, mask: np.ndarray, region: CentreRegion, where: str = "") -> None:
        patch = region.crop(mask).ravel()
        self.add(np.array([cell]), np.bincount(patch, minlength=self.n_values)[None], where)

    def add(self, cells: np.ndarray, counts: np.ndarray, where: str = "") -> None:
        """One visit to each of `cells` (distinct), whose regions hold `counts` (r, values)
        pixels of each mask value (0 = world, k = part k): the centre region's single
        cell, or every patch key of a frame in the dense table."""
        if counts.shape[1] != self.n_values or not self.known[np.flatnonzero(counts.sum(axis=0))].all():
            raise BodyxError(f"{where}: left_mask has part value(s) the manifest's robot.parts does not list")
        self.visits[cells] += 1
        self.part_pixels[cells] += counts
        robot_share = 1.0 - counts[:, 0] / counts.sum(axis=1)
        self.robot_visits[cells] += robot_share > self.visit_threshold

    def body_share(self) -> np.ndarray:
        """(q,) share of visits whose centre region is mostly robot."""
        return self.robot_visits / np.maximum(self.visits, 1)

    def is_body(self, cell_threshold: float = CELL_THRESHOLD) -> np.ndarray:
        return self.body_share() > cell_threshold

    def dominant_part(self, cell_threshold: float = CELL_THRESHOLD) -> np.ndarray:
        """(q,) the robot part seen most at the centre of a body cell; 0 for world cells."""
        if self.n_values == 1:
            return np.zeros(len(self.visits), dtype=np.int64)
        robot = self.part_pixels[:, 1:]
        dominant = np.argmax(robot, axis=1) + 1
        return np.where(self.is_body(cell_threshold), dominant, 0).astype(np.int64)

    def part_share(self) -> np.ndarray:
        """(q, max part + 1) share of centre-region pixels of each mask value over the visits."""
        return self.part_pixels / np.maximum(self.part_pixels.sum(axis=1, keepdims=True), 1)


PURE_BODY = 0.9
PURE_WORLD = 0.1
"""A cell is *pure* when its body share is >= PURE_BODY or <= PURE_WORLD: (almost) every
visit saw the same class. The rest are boundary cells, where gaze jitter inside the cell
moves the centre region across the body's outline: their observing variance is
world-like by construction (half the visits see the body, half the world), so no
invariance cue can call them body, and scores are also reported on pure cells alone."""


def pure_cells(body_share: np.ndarray) -> np.ndarray:
    """(q,) True where the cell is pure (see PURE_BODY, PURE_WORLD)."""
    share = np.asarray(body_share, dtype=np.float64)
    return (share >= PURE_BODY) | (share <= PURE_WORLD)
