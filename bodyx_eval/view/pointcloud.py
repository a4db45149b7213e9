"""The left camera's depth as a coloured point cloud in the world frame (open3d).

Depth is the simulator's ground truth, shown only so a person can see the scene in 3D;
the evaluator's disparity attribute never uses it. The cloud is voxel-downsampled so a
recording of thousands of frames stays small enough to scrub through.
"""
from __future__ import annotations

import numpy as np


def depth_cloud(
    depth_mm: np.ndarray,
    rgb: np.ndarray,
    K: np.ndarray,
    T_world_camera: np.ndarray,
    far_m: float,
    voxel_m: float,
    stride: int = 2,
) -> tuple[np.ndarray, np.ndarray]:
    """(positions (n, 3) float32 in the world, colours (n, 3) uint8) of the valid depth pixels.

    Depth 0 means nothing within `far`; pixels at or beyond `far_m` are dropped too.
    Every `stride`-th pixel is kept before the voxel grid: the voxel step dominates the
    cost and a 5 cm voxel keeps about as many points either way.
    """
    import open3d as o3d   # here: a slow import that only the 3-D view needs

    depth_mm = np.ascontiguousarray(depth_mm[::stride, ::stride])
    rgb = np.ascontiguousarray(rgb[::stride, ::stride])
    height, width = depth_mm.shape
    # Pixel u' of the strided image is pixel stride*u' of the full one: scale f and c alike.
    fx, fy, cx, cy = K[0, 0] / stride, K[1, 1] / stride, K[0, 2] / stride, K[1, 2] / stride
    intrinsic = o3d.camera.PinholeCameraIntrinsic(width, height, fx, fy, cx, cy)
    rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
        o3d.geometry.Image(rgb),
        o3d.geometry.Image(depth_mm),
        depth_scale=1000.0,
        depth_trunc=far_m,
        convert_rgb_to_intensity=False,
    )
    # open3d takes the extrinsic as world -> camera.
    cloud = o3d.geometry.PointCloud.create_from_rgbd_image(rgbd, intrinsic, np.linalg.inv(T_world_camera))
    if voxel_m > 0:
        cloud = cloud.voxel_down_sample(voxel_m)
    positions = np.asarray(cloud.points, dtype=np.float32)
    colours = np.clip(np.asarray(cloud.colors) * 255.0 + 0.5, 0, 255).astype(np.uint8)
    return positions, colours
