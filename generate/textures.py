"""Procedural, seeded textures for the robot and the world.

The robot's two textures are the experimental variable of the paper's claims C1/C2:
a *fine* texture (random dots a stereo matcher can lock on to, so small that the 8x8
centre patch changes when the gaze shifts slightly) and a *coarse* one (large uniform
blocks, larger than the centre region and the stereo matching window, so matching
fails inside a block but the luminance pattern stays put). Element sizes are given in
texels here; `robot.py` converts the configured image-pixel sizes into texels.
"""
from __future__ import annotations

import colorsys

import cv2
import numpy as np


def _random_colours(rng: np.random.Generator, n: int, saturation: float) -> np.ndarray:
    """n RGB colours (uint8) with random hue and value, saturation scaled by `saturation`."""
    hue = rng.random(n)
    sat = saturation * rng.uniform(0.4, 1.0, n)
    val = rng.uniform(0.15, 0.95, n)
    rgb = np.array([colorsys.hsv_to_rgb(h, s, v) for h, s, v in zip(hue, sat, val)])
    return (rgb * 255).round().astype(np.uint8)


def fine_texture(rng: np.random.Generator, size: int, element_texels: int, saturation: float) -> np.ndarray:
    """Random dots of `element_texels` texels: high-frequency detail everywhere."""
    n = max(1, size // element_texels)
    palette = _random_colours(rng, 64, saturation)
    grid = palette[rng.integers(0, len(palette), (n, n))]
    return cv2.resize(grid, (size, size), interpolation=cv2.INTER_NEAREST)


def coarse_texture(rng: np.random.Generator, size: int, block_texels: int, saturation: float) -> np.ndarray:
    """Large uniform blocks of `block_texels` texels with clearly different colours."""
    n = max(1, round(size / block_texels))
    colours = _random_colours(rng, n * n, saturation)
    grid = colours.reshape(n, n, 3)
    return cv2.resize(grid, (size, size), interpolation=cv2.INTER_NEAREST)


def world_texture(rng: np.random.Generator, size: int) -> np.ndarray:
    """A texture for walls, floor and objects: one of several families, random scale and colours."""
    kind = rng.integers(0, 5)
    colours = _random_colours(rng, 8, rng.uniform(0.2, 1.0))
    if kind == 0:  # checkerboard
        n = int(rng.integers(2, 16))
        idx = (np.add.outer(np.arange(size) * n // size, np.arange(size) * n // size) % 2)
        img = colours[idx]
    elif kind == 1:  # stripes at a random angle
        period = rng.uniform(size / 24, size / 3)
        angle = rng.uniform(0, np.pi)
        y, x = np.mgrid[0:size, 0:size]
        phase = (x * np.cos(angle) + y * np.sin(angle)) / period
        img = colours[(np.floor(phase).astype(int) % 3)]
    elif kind == 2:  # smooth noise (marble-like)
        n = int(rng.integers(4, 32))
        base = rng.random((n, n, 3)).astype(np.float32)
        img = cv2.resize(base, (size, size), interpolation=cv2.INTER_CUBIC)
        lo, hi = colours[0].astype(np.float32), colours[1].astype(np.float32)
        img = np.clip(lo + (hi - lo) * img, 0, 255).astype(np.uint8)
    elif kind == 3:  # random rectangles (posters, books)
        img = np.full((size, size, 3), colours[0], np.uint8)
        for _ in range(int(rng.integers(10, 60))):
            x0, y0 = rng.integers(0, size, 2)
            w, h = rng.integers(size // 32, size // 4, 2)
            cv2.rectangle(img, (int(x0), int(y0)), (int(x0 + w), int(y0 + h)),
                          tuple(int(c) for c in colours[rng.integers(1, 8)]), -1)
    else:  # speckle
        n = int(rng.integers(16, 128))
        img = colours[rng.integers(0, 8, (n, n))]
        img = cv2.resize(img, (size, size), interpolation=cv2.INTER_NEAREST)
    return np.ascontiguousarray(img, dtype=np.uint8)


def write_png(path: str, rgb: np.ndarray) -> None:
    """Save an RGB texture (PyBullet's loadTexture reads files)."""
    if not cv2.imwrite(path, rgb[:, :, ::-1]):
        raise OSError(f"cannot write texture {path}")
