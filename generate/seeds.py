"""Every random choice flows from the master seed through numpy's SeedSequence.

    root = SeedSequence(seed)
    robot textures  = root.spawn key (0,)
    room textures / the static world = key (1,)
    episode i       = key (2, i)

A child's stream depends only on (seed, key), never on how many episodes or workers a
run has, so any episode can be regenerated alone.
"""
from __future__ import annotations

import numpy as np


def robot_seed(seed: int) -> np.random.SeedSequence:
    return np.random.SeedSequence(seed, spawn_key=(0,))


def world_seed(seed: int) -> np.random.SeedSequence:
    return np.random.SeedSequence(seed, spawn_key=(1,))


def episode_seed(seed: int, episode: int) -> np.random.SeedSequence:
    return np.random.SeedSequence(seed, spawn_key=(2, episode))
