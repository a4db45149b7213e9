"""Pinhole maths shared by rendering and the manifest: PyBullet's GL camera <-> OpenCV.

PyBullet's conventions, checked on these machines: fy = H / (2 tan(fov_y/2)), fx = fy, principal point
(W/2 - 0.5, H/2 - 0.5); metric depth from the z-buffer is far*near / (far - (far-near) z).
"""
from __future__ import annotations

import math

import numpy as np

from generate.config import CameraConfig

# OpenCV camera axes expressed in the camera link's axes (link: x forward, y left, z up).
# Columns: x_cv = -y_link (right), y_cv = -z_link (down), z_cv = x_link (forward).
LINK_FROM_CV = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def intrinsics(cam: CameraConfig) -> np.ndarray:
    fy = cam.height / (2.0 * math.tan(math.radians(cam.fov_y_deg) / 2.0))
    return np.array([[fy, 0.0, cam.width / 2.0 - 0.5], [0.0, fy, cam.height / 2.0 - 0.5], [0.0, 0.0, 1.0]])


def gl_view_matrix(T_world_cv: np.ndarray) -> list[float]:
    """PyBullet's column-major view matrix (world -> GL camera) for an OpenCV camera pose."""
    world_to_cv = np.linalg.inv(T_world_cv)
    world_to_gl = np.diag([1.0, -1.0, -1.0, 1.0]) @ world_to_cv
    return world_to_gl.T.reshape(-1).tolist()


def depth_from_zbuffer(z: np.ndarray, near: float, far: float) -> np.ndarray:
    """Metric depth along the optical axis (m) from the GL z-buffer."""
    return far * near / (far - (far - near) * z)


def depth_mm(z: np.ndarray, near: float, far: float) -> np.ndarray:
    """16-bit depth image in millimetres; 0 where nothing lies within `far`."""
    d = depth_from_zbuffer(np.asarray(z, np.float64), near, far)
    out = np.round(d * 1000.0)
    out[(z >= 1.0) | (d >= far * 0.999)] = 0
    return np.clip(out, 0, 65535).astype(np.uint16)
