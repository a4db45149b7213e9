"""Head postures: where the robot looks in each frame.

`uniform` (the paper's "random head postures", the `paper` preset's default) draws pan
and tilt uniformly over their ranges. `lattice` visits the centres of a pan x tilt
lattice of `robot.lattice` cells tiling those ranges, each frame a cell drawn at random,
plus a gaze offset drawn uniformly from a box `robot.gaze_jitter_px` image pixels wide
(converted to radians by the focal length). The jitter is what makes one posture cell's
visits see slightly different things, the paper's mechanism for the fine texture's
luminance varying ("with slight changes of posture"); the lattice sets it exactly:

- jitter 0: every visit to a cell has the identical head posture, every cell is pure;
- jitter >= the cell width (per axis, capped there): the offsets tile the cell and the
  samples are uniform over the range, i.e. `uniform` sampling in distribution.

An evaluator grid with the lattice's bins puts every lattice box into one posture cell
(its bins span the observed range, which the boxes reach symmetrically).
"""
from __future__ import annotations

import numpy as np

from generate.camera import intrinsics
from generate.config import GeneratorConfig
from generate.robot import HEAD_JOINTS


def cell_width_px(cfg: GeneratorConfig) -> tuple[float, float]:
    """Width of one lattice cell in image pixels at the image centre (pan, tilt)."""
    r, f = cfg.robot, float(intrinsics(cfg.camera)[1, 1])
    return ((r.pan_range[1] - r.pan_range[0]) / r.lattice[0] * f,
            (r.tilt_range[1] - r.tilt_range[0]) / r.lattice[1] * f)


def head_posture(cfg: GeneratorConfig, rng: np.random.Generator) -> dict[str, float]:
    """One frame's head joint angles. `uniform` draws exactly what it always drew (pan,
    then tilt, from the episode's stream), so datasets made before lattices existed are
    unchanged."""
    r = cfg.robot
    if r.postures == "uniform":
        return {HEAD_JOINTS[0]: rng.uniform(*r.pan_range), HEAD_JOINTS[1]: rng.uniform(*r.tilt_range)}
    f = float(intrinsics(cfg.camera)[1, 1])
    posture = {}
    for joint, (lo, hi), n in zip(HEAD_JOINTS, (r.pan_range, r.tilt_range), r.lattice):
        width = (hi - lo) / n
        centre = lo + (rng.integers(n) + 0.5) * width
        half = min(r.gaze_jitter_px / f, width) / 2
        posture[joint] = float(centre + rng.uniform(-half, half))
    return posture
