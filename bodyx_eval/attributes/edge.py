"""The paper's direction of edges, as a vector on which variance means something."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from bodyx_eval.attributes import register
from bodyx_eval.attributes.base import Attribute, CentreRegion, grey


@register
class EdgeDirection(Attribute):
    """Direction of edges: the dominant edge orientation of the patch as a doubled-angle vector (M = 2).

    Orientations are periodic in pi (an edge at phi and at phi + pi is the same edge), so
    averaging angles or taking their variance directly is meaningless near 0/pi. The
    standard remedy is the doubled angle: from the structure tensor of the 3x3 Sobel
    gradients over the patch, J = sum [gx^2, gx gy; gx gy, gy^2], the edge direction phi
    (perpendicular to the dominant gradient) is returned as

        e = c * (cos 2 phi, sin 2 phi),   c = (l1 - l2) / (l1 + l2) in [0, 1]

    (l1 >= l2 the eigenvalues of J; c is the coherence). This is the gradient-energy
    weighted mean of the per-pixel doubled-angle vectors, i.e. the paper's "averaged
    direction of edges" done on the circle. Its variance is 0 for a constant direction
    and grows to ~1 for a random one. A patch without any gradient (uniform) returns
    (0, 0): no direction, not a spurious one. Image axes: x right, y down; phi is
    measured from +x towards +y.
    """

    name = "edge"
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

    @staticmethod
    def angle(vector: np.ndarray) -> np.ndarray:
        """Edge orientation phi in [0, pi) from doubled-angle vectors (..., 2)."""
        return np.mod(0.5 * np.arctan2(vector[..., 1], vector[..., 0]), np.pi)
