"""Camera effects and PNG encoding of one rendered stereo frame.

Runs in a thread pool beside the renderer (cv2 releases the GIL while encoding), so
encoding overlaps rendering instead of following it. Sensor noise is drawn from a
generator seeded by (episode noise seed, frame): the bytes do not depend on thread timing.
"""
from __future__ import annotations

import cv2
import numpy as np

from generate.scene import StereoFrame
from generate.writers.base import EncodedFrame


def apply_camera(rgb: np.ndarray, gain: float, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """Exposure gain and Gaussian sensor noise, as a real camera would add them."""
    if gain == 1.0 and sigma == 0.0:
        return rgb
    out = rgb.astype(np.float32) * np.float32(gain)
    if sigma > 0:
        out += rng.standard_normal(out.shape, dtype=np.float32) * np.float32(sigma)
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)


def png(img: np.ndarray, level: int) -> bytes:
    """PNG bytes; RGB input is stored as RGB (cv2 wants BGR order)."""
    if img.ndim == 3:
        img = img[:, :, ::-1]
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(img), [cv2.IMWRITE_PNG_COMPRESSION, level])
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def encode_frame(sf: StereoFrame, *, episode: int, frame: int, t_ns: int, joints: np.ndarray,
                 base_pose: np.ndarray, gain: float, sigma: float, noise_seed: int, level: int) -> EncodedFrame:
    rng = np.random.default_rng([noise_seed, frame])
    left = apply_camera(sf.left_rgb, gain, sigma, rng)
    right = apply_camera(sf.right_rgb, gain, sigma, rng)
    return EncodedFrame(
        episode=episode, frame=frame, t_ns=t_ns,
        joints=joints.astype(np.float32), base_pose=base_pose.astype(np.float32),
        left_rgb=png(left, level), right_rgb=png(right, level),
        left_depth=png(sf.left_depth_mm, level),
        left_mask=png(sf.left_mask, level), right_mask=png(sf.right_mask, level),
        T_world_left=sf.T_world_left.reshape(-1).astype(np.float64),
        link_poses=sf.link_poses,
    )
