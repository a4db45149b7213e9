"""Generate one episode: build its world, visit random head postures, write its shards."""
from __future__ import annotations

from collections import deque
import multiprocessing as mp
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from bodyx.lifecycle import children_ignore_interrupts, die_with_parent
from generate import seeds
from generate.config import GeneratorConfig
from generate.encode import encode_frame
from generate.postures import head_posture
from generate.robot import ARM_JOINTS, arm_limits, link_parents
from generate.scene import Scene
from generate.world import sample_world
from generate.writers import writers
from generate.writers.base import ShardContext, ShardInfo

CENTRE = 8  # px: the paper's centre region, used for the body-at-centre statistic
PIPELINE = 4  # frames rendered ahead of the encoder


def encoder() -> ProcessPoolExecutor:
    """An encoder process for one episode, forked (and warmed up) before this episode's
    PyBullet client exists, so the child inherits no live renderer. It is forked with
    Ctrl-C blocked, so that Ctrl-C stays the run's to handle also when the episode renders
    in the command's own process (generate.run, one worker)."""
    pool = ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("fork"), initializer=_encoder_init,
                               initargs=(os.getpid(),))   # its parent: this worker
    with children_ignore_interrupts():   # the fork happens in submit
        warm = pool.submit(int)
    warm.result()
    return pool


ENCODER_NICENESS = 19


def _encoder_init(parent_pid: int) -> None:
    """The encoder dies with its worker, and yields the cores to the renderer: llvmpipe
    splits each frame over a thread per core and the frame ends with its slowest thread,
    so an encoder preempting one stalls the whole render. At the lowest priority it runs in
    the renderer's gaps; it cannot starve, since the renderer waits for it once
    `PIPELINE` frames are pending."""
    die_with_parent(parent_pid)
    os.nice(ENCODER_NICENESS)


@dataclass
class EpisodeResult:
    episode: int
    shards: list[ShardInfo]
    frames: int
    body_at_centre: int  # frames whose centre region is mostly robot


def body_at_centre(mask: np.ndarray, size: int = CENTRE) -> bool:
    """Is the centre `size` x `size` region of a mask mostly robot?"""
    h, w = mask.shape
    r = mask[h // 2 - size // 2: h // 2 + size // 2, w // 2 - size // 2: w // 2 + size // 2]
    return bool((r > 0).mean() > 0.5)


def generate_episode(cfg: GeneratorConfig, root: Path, episode: int, renderer: str,
                     manifest_header: dict, on_frame: Callable[[], None] = lambda: None) -> EpisodeResult:
    """Render and write episode `episode`; shards appear under their final names only when complete."""
    ep_rng = np.random.default_rng(seeds.episode_seed(cfg.seed, episode))
    world_rng = np.random.default_rng(seeds.world_seed(cfg.seed)) if cfg.world.static else ep_rng
    world = sample_world(cfg, world_rng)
    noise_seed = int(ep_rng.integers(0, 2**63))
    room_seed = int(np.random.default_rng(seeds.world_seed(cfg.seed)).integers(0, 2**63))
    pool = encoder()
    scene = Scene(cfg, root, renderer)
    active = []
    try:
        scene.build_world(world, room_seed)
        context = ShardContext(episode=episode, manifest_header=manifest_header,
                               urdf_text=(root / "robot.urdf").read_text(), joint_names=scene.joint_names,
                               link_parents=link_parents())
        registry = writers()
        active = [registry[f](root, context) for f in cfg.formats]
        r = cfg.robot
        arm_lims = arm_limits(cfg)
        base_pose = np.asarray(world.base_pose, np.float32)
        scene.set_joints(dict(zip(ARM_JOINTS, r.arm_posture)))
        hits = 0
        pending: deque = deque()

        def drain(keep: int) -> None:
            while len(pending) > keep:
                ef = pending.popleft().result()
                for wr in active:
                    wr.write(ef)
                on_frame()

        for i in range(cfg.frames_per_episode):
            posture = head_posture(cfg, ep_rng)
            if r.arm_moves:
                posture.update({n: ep_rng.uniform(*lim) for n, lim in zip(ARM_JOINTS, arm_lims)})
            scene.set_joints(posture)
            joints = np.array([posture.get(n, r.arm_posture[ARM_JOINTS.index(n)] if n in ARM_JOINTS else 0.0)
                               for n in scene.joint_names])
            sf = scene.render_stereo()
            hits += body_at_centre(sf.left_mask)
            pending.append(pool.submit(
                encode_frame, sf, episode=episode, frame=i, t_ns=i * cfg.frame_period_ns, joints=joints,
                base_pose=base_pose, gain=world.exposure_gain, sigma=cfg.noise.sensor_sigma,
                noise_seed=noise_seed, image_codec=cfg.image_codec))
            drain(keep=PIPELINE)
        drain(keep=0)
        shards = [wr.close() for wr in active]
        active = []
        return EpisodeResult(episode, shards, cfg.frames_per_episode, hits)
    finally:
        for wr in active:
            wr.abort()
        scene.close()
        pool.shutdown(cancel_futures=True)
