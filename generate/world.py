"""What changes between episodes: the base pose, the objects, the light, the exposure.

Sampling is pure numpy (seeded); `scene.py` turns a sampled `EpisodeWorld` into PyBullet
bodies. With `world.static` every episode gets the same world (drawn from the dataset's
world seed), so only gaze jitter and sensor noise vary: the method should fail there.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from generate.config import GeneratorConfig

KEEP_CLEAR = 0.75  # m around the base centre: the robot and its arm live here


@dataclass
class WorldObject:
    kind: str  # "box" (textured), "sphere", "cylinder" (plain colour)
    size: tuple[float, float, float]  # box extents, or (radius, radius, height)
    position: tuple[float, float, float]
    yaw: float
    rgba: tuple[float, float, float, float]
    texture: int  # index into EpisodeWorld.textures for boxes, -1 otherwise


@dataclass
class Light:
    direction: tuple[float, float, float]
    colour: tuple[float, float, float]
    ambient: float
    diffuse: float
    specular: float


@dataclass
class EpisodeWorld:
    base_pose: tuple[float, float, float]  # x, y, yaw
    objects: list[WorldObject]
    light: Light
    exposure_gain: float
    texture_seeds: list[int] = field(default_factory=list)  # one per object texture


def sample_world(cfg: GeneratorConfig, rng: np.random.Generator) -> EpisodeWorld:
    """Draw one episode's world: where the robot stands, what surrounds it, how it is lit."""
    w = cfg.world
    yaw = float(rng.uniform(-np.pi, np.pi))
    if w.static:
        bx = by = 0.0
    else:
        r = w.base_travel * np.sqrt(rng.random())
        a = rng.uniform(-np.pi, np.pi)
        bx, by = float(r * np.cos(a)), float(r * np.sin(a))
    half_x, half_y = w.room_size[0] / 2, w.room_size[1] / 2
    objects: list[WorldObject] = []
    seeds: list[int] = []
    tries = 0
    while len(objects) < w.n_objects and tries < 50 * max(1, w.n_objects):
        tries += 1
        d = rng.uniform(*w.object_distance)
        a = rng.uniform(-np.pi, np.pi)
        x, y = bx + d * np.cos(a), by + d * np.sin(a)
        extent = rng.uniform(*w.object_size)
        if np.hypot(x - bx, y - by) < KEEP_CLEAR + extent / 2:
            continue
        if abs(x) > half_x - extent / 2 - 0.05 or abs(y) > half_y - extent / 2 - 0.05:
            continue
        kind = str(rng.choice(["box", "box", "box", "sphere", "cylinder"]))
        if kind == "box":
            size = tuple(float(extent * s) for s in rng.uniform(0.3, 1.0, 3))
            size = (size[0], size[1], float(extent * rng.uniform(0.3, 1.6)))
            height = size[2]
        elif kind == "sphere":
            size = (extent / 2, extent / 2, extent)
            height = extent
        else:
            size = (extent / 2 * rng.uniform(0.3, 1.0),) * 2 + (float(extent * rng.uniform(0.5, 2.0)),)
            height = size[2]
        floating = rng.random() < 0.5
        z = float(rng.uniform(0.3, w.room_height - 0.4)) if floating else height / 2
        rgba = tuple(float(c) for c in rng.uniform(0.1, 1.0, 3)) + (1.0,)
        tex = -1
        if kind == "box":
            tex = len(seeds)
            seeds.append(int(rng.integers(0, 2**31)))
        objects.append(WorldObject(kind, size, (float(x), float(y), z), float(rng.uniform(-np.pi, np.pi)), rgba, tex))
    if w.light_change and not w.static:
        el = rng.uniform(0.3, 1.4)
        az = rng.uniform(-np.pi, np.pi)
        light = Light(
            direction=(float(np.cos(az) * np.cos(el)), float(np.sin(az) * np.cos(el)), float(np.sin(el))),
            colour=tuple(float(c) for c in rng.uniform(0.75, 1.0, 3)),
            ambient=float(rng.uniform(0.35, 0.7)),
            diffuse=float(rng.uniform(0.3, 0.7)),
            specular=float(rng.uniform(0.0, 0.3)),
        )
    else:
        light = Light((0.3, 0.2, 1.0), (1.0, 1.0, 1.0), 0.55, 0.5, 0.1)
    gain = 1.0 if w.static else float(np.exp(rng.normal(0.0, cfg.noise.exposure_sigma)))
    return EpisodeWorld((bx, by, yaw), objects, light, gain, seeds)
