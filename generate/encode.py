"""Camera effects and image encoding (PNG, or raw-zstd: `--image-codec`) of one rendered stereo frame.

Runs in a separate encoder process beside the renderer, so encoding overlaps rendering
instead of following it (a thread would not do: PyBullet holds the GIL while it renders,
measured with a spinning thread that got 14 % of its idle rate during getCameraImage). Sensor noise is cut from a per-episode
bank of Gaussian noise at offsets drawn from a generator seeded by (episode noise seed,
frame): the bytes do not depend on thread timing, and a frame costs an addition instead
of half a million fresh normal draws (which took as long as the PNG encoding).
"""
from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

from bodyx import raw_zstd
from bodyx.contract import IMAGE_CODECS
from generate.scene import StereoFrame
from generate.writers.base import EncodedFrame


class NoiseBank:
    """Gaussian sensor noise (grey levels, rounded to integers) for one episode's frames."""

    def __init__(self, seed: int, n_pixels: int, sigma: float, size_factor: int = 4) -> None:
        self.n = n_pixels
        rng = np.random.default_rng(seed)
        self.bank = np.round(rng.standard_normal(n_pixels * size_factor) * sigma).astype(np.int16)

    def draw(self, rng: np.random.Generator) -> np.ndarray:
        start = int(rng.integers(0, len(self.bank) - self.n))
        return self.bank[start:start + self.n]


def apply_camera(rgb: np.ndarray, gain: float, noise: np.ndarray | None) -> np.ndarray:
    """Exposure gain and sensor noise, as a real camera would add them."""
    if gain == 1.0 and noise is None:
        return rgb
    out = rgb.astype(np.int16)
    if gain != 1.0:
        out = np.round(out * gain).astype(np.int16)
    if noise is not None:
        out += noise.reshape(rgb.shape)
    return np.clip(out, 0, 255).astype(np.uint8)


# PNG settings measured on rendered frames (benchmarks/generate_overhead.py has the
# context): noisy RGB compresses as well with Huffman-only coding after the SUB filter as
# with deflate, at a third of the time; depth and masks have long runs, so fast deflate.
PNG_RGB = [cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY,
           cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_SUB]
PNG_GREY16 = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_SUB]


def png(img: np.ndarray) -> bytes:
    """PNG bytes; RGB input is stored as RGB (cv2 wants BGR order)."""
    if img.ndim == 3:
        img, params = img[:, :, ::-1], PNG_RGB
    else:
        params = PNG_GREY16
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(img), params)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


# Encoders by codec name (bodyx.contract.IMAGE_CODECS); raw-zstd keeps RGB in R,G,B order.
ENCODERS: dict[str, Callable[[np.ndarray], bytes]] = {"png": png, "raw-zstd": raw_zstd.encode}
assert tuple(ENCODERS) == IMAGE_CODECS


_BANK: tuple[tuple, NoiseBank] | None = None  # the encoder process's bank for its current episode


def _noise_bank(seed: int, n_pixels: int, sigma: float) -> NoiseBank | None:
    global _BANK
    if sigma <= 0:
        return None
    key = (seed, n_pixels, sigma)
    if _BANK is None or _BANK[0] != key:
        _BANK = (key, NoiseBank(seed, n_pixels, sigma))
    return _BANK[1]


def encode_frame(sf: StereoFrame, *, episode: int, frame: int, t_ns: int, joints: np.ndarray,
                 base_pose: np.ndarray, gain: float, sigma: float, noise_seed: int,
                 image_codec: str = "png") -> EncodedFrame:
    """Camera effects + encoding of one frame in `image_codec` (run in the encoder process)."""
    encode = ENCODERS[image_codec]
    noise = _noise_bank(noise_seed, sf.left_rgb.size, sigma)
    rng = np.random.default_rng([noise_seed, frame])
    left = apply_camera(sf.left_rgb, gain, noise.draw(rng) if noise else None)
    right = apply_camera(sf.right_rgb, gain, noise.draw(rng) if noise else None)
    return EncodedFrame(
        episode=episode, frame=frame, t_ns=t_ns,
        joints=joints.astype(np.float32), base_pose=base_pose.astype(np.float32),
        left_rgb=encode(left), right_rgb=encode(right),
        left_depth=encode(sf.left_depth_mm),
        left_mask=encode(sf.left_mask), right_mask=encode(sf.right_mask),
        T_world_left=sf.T_world_left.reshape(-1).astype(np.float64),
        link_poses=sf.link_poses,
    )
