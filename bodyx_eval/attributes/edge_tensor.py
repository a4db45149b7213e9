"""Beyond the paper: the coherence-weighted (structure-tensor) edge direction, kept for comparison."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from bodyx_eval.attributes import register
from bodyx_eval.attributes.base import Attribute, CentreRegion, PatchGrid, frame_grey, grey


@register
class EdgeTensor(Attribute):
    """Edge direction, coherence-weighted: the structure-tensor edge orientation of the patch as a doubled-angle vector scaled by its coherence (M = 2).

    This is the variant `edge` used before it followed the paper's definition; it is
    kept unchanged so that the two can be compared. Orientations are periodic in pi, so
    the direction is embedded as a doubled angle: from the structure tensor of the 3x3
    Sobel gradients over the patch, J = sum [gx^2, gx gy; gx gy, gy^2], the edge
    direction phi (perpendicular to the dominant gradient) is returned as

        e = c * (cos 2 phi, sin 2 phi),   c = (l1 - l2) / (l1 + l2) in [0, 1]

    (l1 >= l2 the eigenvalues of J; c is the coherence). This is the gradient-energy
    weighted mean of the per-pixel doubled-angle vectors. A patch without any gradient
    (uniform) returns (0, 0). Image axes: x right, y down; phi is measured from +x
    towards +y.

    How it differs from `edge` (bodyx_eval.attributes.edge): `edge` averages UNIT
    per-pixel orientation vectors and returns the unit vector of the mean orientation,
    as the paper "averages the direction of edges over the centre region". Here the
    length of the vector is the coherence, so a patch with no dominant structure (fine
    noise, a plain floor with sensor noise) gets a near-zero vector on every visit and
    hence a LOW observing variance, as if its direction were stable: this variant
    measures partly the absence of structure rather than the stability of a direction.
    With `edge` the same patch gets a random orientation per visit (variance near 1,
    world-like); a stable edge has variance near 0 under both.
    """

    name = "edge_tensor"
    columns = ("left_rgb",)
    period = np.pi
    fixed_dim = 2

    def measure(self, frame: dict[str, Any], region: CentreRegion) -> np.ndarray:
        g = grey(region.crop(frame["left_rgb"], pad=1))
        gx = cv2.Sobel(g, cv2.CV_64F, 1, 0, ksize=3)[1:-1, 1:-1]
        gy = cv2.Sobel(g, cv2.CV_64F, 0, 1, ksize=3)[1:-1, 1:-1]
        jxx, jyy, jxy = (gx * gx).sum(), (gy * gy).sum(), (gx * gy).sum()
        energy = jxx + jyy
        if energy <= 1e-9 * gx.size:
            return np.zeros(2)
        # Gradient doubled angle is (jxx - jyy, 2 jxy); the edge is perpendicular (+pi/2),
        # which flips the sign of the doubled-angle vector.
        return np.array([jyy - jxx, -2.0 * jxy]) / energy

    def measure_grid(self, frame: dict[str, Any], grid: PatchGrid) -> tuple[np.ndarray, np.ndarray]:
        """The structure tensor of every patch from one Sobel of the whole image (reflected
        at the image border, where `measure` has no room for its 1 px margin)."""
        g = frame_grey(frame)
        gx = cv2.Sobel(g, cv2.CV_64F, 1, 0, ksize=3)
        gy = cv2.Sobel(g, cv2.CV_64F, 0, 1, ksize=3)
        jxx, jyy, jxy = (grid.windows(v).sum(axis=(1, 2)) for v in (gx * gx, gy * gy, gx * gy))
        energy = jxx + jyy
        flat = energy <= 1e-9 * grid.size * grid.size
        vectors = np.stack([jyy - jxx, -2.0 * jxy], axis=1) / np.where(flat, 1.0, energy)[:, None]
        return np.where(flat[:, None], 0.0, vectors), np.zeros(grid.n, dtype=bool)

    @staticmethod
    def angle(vector: np.ndarray) -> np.ndarray:
        """Edge orientation phi in [0, pi) from doubled-angle vectors (..., 2)."""
        return np.mod(0.5 * np.arctan2(vector[..., 1], vector[..., 0]), np.pi)
