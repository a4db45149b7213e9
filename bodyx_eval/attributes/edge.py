"""The paper's direction of edges, as a vector on which variance means something."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from bodyx_eval.attributes import register
from bodyx_eval.attributes.base import Attribute, CentreRegion, PatchGrid, frame_grey, grey

# A gradient magnitude (Sobel units) at or below this has no orientation.
_NO_GRADIENT = 1e-9


@register
class EdgeDirection(Attribute):
    """Direction of edges: the mean edge orientation over the centre patch as a unit doubled-angle vector (M = 2).

    The paper "averages the direction of edges over the centre region". Per pixel of the
    patch: the 3x3 Sobel gradient (gx, gy); its edge orientation phi, perpendicular to
    the gradient, is periodic in pi (an edge at phi and at phi + pi is the same edge),
    so averaging angles directly is meaningless near 0/pi. Each pixel's orientation is
    therefore embedded as the UNIT doubled-angle vector (cos 2 phi, sin 2 phi) -- not
    weighted by gradient magnitude or coherence -- and pixels whose gradient magnitude
    is numerically zero (<= 1e-9) have no orientation and are skipped. The attribute is
    the mean orientation phi_bar, the angle of the mean of those unit vectors, returned
    as the unit vector (cos 2 phi_bar, sin 2 phi_bar). Its observing variance (mean
    squared distance to the mean over visits) is 0 for a constant orientation and near
    1 for a random one.

    A patch where no pixel has a gradient (uniform), or whose unit vectors cancel
    exactly (mean vector numerically zero), has no mean orientation and returns (0, 0),
    which is at distance 1 from every orientation.

    Why unit vectors: the previous version (kept as `edge_tensor`) weighted by
    coherence, so a patch with no structure (fine noise, a plain floor) got a near-zero
    vector on every visit and hence LOW variance: it measured the absence of structure,
    not a stable direction. With unit vectors a patch of pure noise gets a random mean
    orientation on each visit (variance near 1, world-like), while a stable edge gets
    variance near 0, at any contrast.

    Image axes: x right, y down; phi is measured from +x towards +y.
    """

    name = "edge"
    columns = ("left_rgb",)
    period = np.pi
    fixed_dim = 2

    def measure(self, frame: dict[str, Any], region: CentreRegion) -> np.ndarray:
        vectors, has = _pixel_orientations(grey(region.crop(frame["left_rgb"], pad=1)))
        vectors, has = vectors[1:-1, 1:-1].reshape(-1, 2), has[1:-1, 1:-1].ravel()
        return _mean_orientation(vectors.sum(axis=0)[None], has.sum()[None])[0]

    def measure_grid(self, frame: dict[str, Any], grid: PatchGrid) -> tuple[np.ndarray, np.ndarray]:
        """The same per-pixel Sobel over the whole image (reflected at the image border,
        where `measure` would have no room for its 1 px margin), summed per patch."""
        g = frame_grey(frame)
        gx = cv2.Sobel(g, cv2.CV_64F, 1, 0, ksize=3)
        gy = cv2.Sobel(g, cv2.CV_64F, 0, 1, ksize=3)
        # `_pixel_orientations`' unit vectors with fewer image-sized temporaries (each one
        # costs its page faults on every frame): 1 / |g|^2 once, 0 where there is no gradient
        gxy = gx * gy
        gx *= gx
        gy *= gy
        mag2 = gx + gy
        has = mag2 > _NO_GRADIENT**2
        inv = np.divide(1.0, mag2, out=np.zeros_like(mag2), where=has)
        gy -= gx
        gy *= inv
        gxy *= inv
        sums = np.stack([grid.sums(gy), -2.0 * grid.sums(gxy)], axis=1)
        return _mean_orientation(sums, grid.sums(has)), np.zeros(grid.n, dtype=bool)

    @staticmethod
    def angle(vector: np.ndarray) -> np.ndarray:
        """Edge orientation phi in [0, pi) from doubled-angle vectors (..., 2)."""
        return np.mod(0.5 * np.arctan2(vector[..., 1], vector[..., 0]), np.pi)


def _pixel_orientations(g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 2) each pixel's edge orientation as a unit doubled-angle vector (0 where the
    gradient is numerically zero) and (H, W) whether it has one. The gradient's unit
    doubled-angle vector is (gx^2 - gy^2, 2 gx gy) / |g|^2; the edge is perpendicular
    (+pi/2), which flips its sign."""
    gx = cv2.Sobel(g, cv2.CV_64F, 1, 0, ksize=3)
    gy = cv2.Sobel(g, cv2.CV_64F, 0, 1, ksize=3)
    mag2 = gx * gx + gy * gy
    has = mag2 > _NO_GRADIENT**2
    safe = np.where(has, mag2, 1.0)
    vectors = np.stack([(gy * gy - gx * gx) / safe, -2.0 * gx * gy / safe], axis=-1)
    return np.where(has[..., None], vectors, 0.0), has


def _mean_orientation(sums: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """(N, 2) unit vector of the mean orientation from per-patch sums of unit vectors and
    counts of pixels with an orientation; (0, 0) where there is none or they cancel."""
    mean = sums / np.maximum(counts, 1)[:, None]
    norm = np.hypot(mean[:, 0], mean[:, 1])
    ok = (counts > 0) & (norm > 1e-9)
    return np.where(ok[:, None], mean / np.where(ok, norm, 1.0)[:, None], 0.0)
